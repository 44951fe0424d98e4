# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Gain tuning through the differentiable closed loop
#
# The 5 ms zero-order-hold bench (scenarios `bench-a`, `bench-b`, 20 mA saturation) cannot
# use the paper's pressure-loop gain C3 = 2000 1/s: with the hold, the pressure error
# z3 is multiplied each period by about 1 - C3 (1 - exp(-b0 T)) / b0 = 1 - 2000 * 3.73e-3
# = -6.5, so the loop diverges. A hand-chosen C3 = 150 1/s gives a factor 0.44. Here we
# tune C1, C2, C3 of the backstepping law (shared by the TBC and the ANNC) with Adam on
# log-gains, averaged over perturbed plants, and compare before and after on held-out
# plants. Sizes come from environment variables so that the tests can run this file
# quickly (`EHAARM_NB_T1`, `EHAARM_NB_BATCH`, `EHAARM_NB_STEPS`, `EHAARM_NB_HELDOUT`;
# `EHAARM_NB_CONTROLLER` = tbc (default), annc or pid).

# %%
import os

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import matplotlib  # noqa: E402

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
# the hand-chosen bench set (data/bench_gains.json, "hand_chosen"); PID keeps the paper's
hand = {"C1": 1.0, "C2": 10.0, "C3": 150.0} if CONTROLLER != "pid" else {}
NAMES = ["C1", "C2", "C3"] if CONTROLLER != "pid" else ["kp", "ki", "kd"]
base = {"pid": ehaarm.PID, "tbc": ehaarm.tbc, "annc": ehaarm.load_annc}[CONTROLLER]()
ctrl = ehaarm.set_gains(base, hand)
if CONTROLLER == "annc":  # the 2 ms velocity filter is unstable under a 5 ms forward-Euler update
    import equinox as eqx

    ctrl = eqx.tree_at(lambda c: c.model.accel_tau, ctrl, jnp.asarray(scenario.sample_period))
problem = T.make_problem(scenario, t1=T1)
print(
    scenario.name,
    scenario.demand_text(),
    f"umax {scenario.umax} mA, T = {scenario.sample_period} s",
)

# %% [markdown]
# ## Tune

# %%
res = T.tune(
    ctrl, problem, NAMES, batch=BATCH, steps=STEPS, seed=1, learning_rate=0.05, progress=print
)
print("tuned:", res.gains, f"loss {res.loss_before:.3f} -> {res.loss_after:.3f} deg^2")
ehaarm.save_figure(
    T.plot_history(res.history, title=f"{scenario.name} / {CONTROLLER}"),
    os.path.join(OUT, "gain_tuning_loss.png"),
)

# %% [markdown]
# ## Before and after, on held-out plants (seed 0; the training plants used seed 1)

# %%
tuned = T.apply_theta(
    ctrl,
    T.make_param(ctrl, list(res.gains)),
    T.make_param(ctrl, list(res.gains)).from_gains(res.gains),
)
rows = {
    "hand-chosen": T.summarise(T.evaluate(ctrl, problem, n=HELDOUT, seed=0)),
    "tuned": T.summarise(T.evaluate(tuned, problem, n=HELDOUT, seed=0)),
}
print(T.format_table(rows))

# %% [markdown]
# ## One nominal run, before and after

# %%
from ehaarm import signals, simulate  # noqa: E402

fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True, constrained_layout=True)
for label, c in (("hand-chosen", ctrl), ("tuned", tuned)):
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
    "peak |u| tuned:",
    np.max(np.abs(np.asarray(s.u)), axis=0),
    "mA;",
    "u_max",
    float(jnp.asarray(problem.umax)),
)
