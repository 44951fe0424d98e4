# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Gain tuning from the paper's gains: CMA-ES and Adam side by side
#
# The 5 ms zero-order-hold bench (scenarios `bench-a`, `bench-b`, 20 mA saturation) cannot
# use the paper's pressure-loop gain C3 = 2000 1/s: with the hold, the pressure error
# z3 is multiplied each period by about 1 - C3 (1 - exp(-b0 T)) / b0 = 1 - 2000 * 3.73e-3
# = -6.5, so the loop diverges and nearly every rollout leaves the envelope. From there a
# gradient has little to work with (the run-away rollouts' gradients are dropped), while
# CMA-ES only needs to rank candidates. Both tune C1, C2, C3 of the backstepping law on
# log-gains, on the same training plants, pick their best step on the same validation
# plants, and are compared on held-out plants. Sizes come from environment variables so
# that the tests can run this file quickly (`EHAARM_NB_T1`, `EHAARM_NB_BATCH`,
# `EHAARM_NB_STEPS`, `EHAARM_NB_HELDOUT`; `EHAARM_NB_CONTROLLER` = tbc (default), annc or
# pid).

# %%
import os

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402
import numpy as np  # noqa: E402

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402

import ehaarm  # noqa: E402
import ehaarm.tune as T  # noqa: E402
from ehaarm import get_scenario  # noqa: E402

T1 = float(os.environ.get("EHAARM_NB_T1", "20"))
BATCH = int(os.environ.get("EHAARM_NB_BATCH", "8"))
STEPS = int(os.environ.get("EHAARM_NB_STEPS", "10"))
HELDOUT = int(os.environ.get("EHAARM_NB_HELDOUT", "64"))
OUT = os.environ.get("EHAARM_NB_OUT", ".")
CONTROLLER = os.environ.get("EHAARM_NB_CONTROLLER", "tbc")

# %% [markdown]
# ## The problem: scenario, starting gains, cost
# The cost is a time average in deg^2: squared tracking error, plus 1e-3 deg^2/mA^2 times
# u^2, plus 1 deg^2/mA^2 times the squared excess of the commanded current over 20 mA, plus
# a barrier that grows once the error comes within 20 % of the PPC envelope's half-width.

# %%
scenario = get_scenario("bench-b")
NAMES = ["C1", "C2", "C3"] if CONTROLLER != "pid" else ["kp", "ki", "kd"]
ctrl = {"pid": ehaarm.PID, "tbc": ehaarm.tbc, "annc": ehaarm.load_annc}[CONTROLLER]()
if CONTROLLER == "annc":  # the 2 ms velocity filter is unstable under a 5 ms forward-Euler update
    import equinox as eqx

    ctrl = eqx.tree_at(lambda c: c.model.accel_tau, ctrl, jnp.asarray(scenario.sample_period))
problem = T.make_problem(scenario, t1=T1)  # the fixed engine: the sweep's fixed-step loop
print(
    scenario.name,
    scenario.demand_text(),
    f"umax {scenario.umax} mA, T = {scenario.sample_period} s; start:",
    {k: v for k, v in ehaarm.get_gains(ctrl).items() if k in NAMES},
)

# %% [markdown]
# ## Tune: CMA-ES and Adam from the same start

# %%
results = {}
for method in ("cmaes", "adam"):
    results[method] = T.tune(
        ctrl, problem, NAMES, batch=BATCH, steps=STEPS, seed=1, method=method,
        learning_rate=0.05,
    )
    r = results[method]
    print(
        f"{method}: validation objective {r.loss_before:.3f} -> {r.loss_after:.3f} deg^2 "
        f"(best step {r.best_step}); gains {r.gains}"
    )
ehaarm.save_figure(
    T.plot_history(results["cmaes"].history, title=f"{scenario.name} / {CONTROLLER}, CMA-ES"),
    os.path.join(OUT, "gain_tuning_loss.png"),
)

# %% [markdown]
# ## Before and after, on held-out plants (seed 0; the training plants used seed 1)

# %%
tuned = {
    m: ctrl if r.best_step == 0 else ehaarm.set_gains(ctrl, r.gains) for m, r in results.items()
}
rows = {"paper": T.summarise(T.evaluate(ctrl, problem, n=HELDOUT, seed=0))}
rows.update({m: T.summarise(T.evaluate(c, problem, n=HELDOUT, seed=0)) for m, c in tuned.items()})
print(T.format_table(rows))

# %% [markdown]
# ## One nominal run, before and after

# %%
from ehaarm import signals, simulate  # noqa: E402

fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True, constrained_layout=True)
for label, c in (("paper's gains", ctrl), ("CMA-ES", tuned["cmaes"])):
    plant = scenario.plant()
    r = simulate(
        plant,
        c,
        problem.demand,
        problem.q0,
        t1=T1,
        umax=problem.umax,
        sample_period=problem.sample_period,
        save_dt=problem.save_dt,
    )
    s = signals(r, plant, c, problem.demand, problem.umax)
    for j in range(2):
        axes[0, j].plot(r.ts, np.degrees(np.asarray(s.e[:, j])), label=label)
        axes[1, j].plot(r.ts, np.asarray(s.u[:, j]), label=label)
for j in range(2):
    axes[0, j].plot(r.ts, np.degrees(np.asarray(s.bound_hi[:, j])), "k:", lw=0.8, label="envelope")
    axes[0, j].plot(r.ts, np.degrees(np.asarray(s.bound_lo[:, j])), "k:", lw=0.8)
    axes[0, j].set_ylim(-10, 10)
    axes[0, j].set_ylabel(f"e{j + 1} [deg]")
    axes[1, j].set_ylabel(f"u{j + 1} [mA]")
    axes[1, j].set_xlabel("t [s]")
    axes[0, j].legend(fontsize=8)
ehaarm.save_figure(fig, os.path.join(OUT, "gain_tuning_before_after.png"))
print(
    "peak |u| with the CMA-ES gains:",
    np.max(np.abs(np.asarray(s.u)), axis=0),
    "mA;",
    "u_max",
    float(jnp.asarray(problem.umax)),
)
