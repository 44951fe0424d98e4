# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Robustness sweep: how often does each controller keep the PPC envelope?
#
# A probabilistic robustness analysis in five steps: a Monte Carlo sweep with an exact
# confidence interval on every rate, a robustness degradation curve (the probability that
# the envelope holds against the size of the uncertainty) with its margin, a failure map,
# Sobol sensitivity indices, and a replay of the worst sample on the adaptive solver.
#
# A Monte Carlo sweep over the arm's uncertain parameters (each of m1, m2, mf, I1, I2, L1,
# L2, mu scaled by a factor drawn in [0.5, 1.5]) on the IV-C demands with 20 mA saturation.
# Sample 0 is the paper's IV-C case. Small settings come from environment variables so that
# the tests can execute this notebook quickly:
# `EHAARM_NB_SAMPLES`, `EHAARM_NB_T1`, `EHAARM_NB_CONTROLLERS`, `EHAARM_NB_OUT`,
# `EHAARM_NB_RADII`, `EHAARM_NB_SOBOL_N`.

# %%
import os
import tempfile

import jax

jax.config.update("jax_enable_x64", True)
# one JAX device per CPU core (before JAX starts): the sweep runs a block on each
from ehaarm.sweep import set_cpu_devices

set_cpu_devices("auto")
import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import numpy as np

from ehaarm.sweep import (
    SweepConfig,
    VarySpec,
    format_summary,
    load_results,
    plot_degradation,
    plot_distributions,
    plot_drivers,
    replay_sample,
    run_degradation,
    run_sweep,
)

samples = int(os.environ.get("EHAARM_NB_SAMPLES", "256"))
t1 = float(os.environ.get("EHAARM_NB_T1", "20"))
controllers = tuple(os.environ.get("EHAARM_NB_CONTROLLERS", "pid,tbc,annc").split(","))
out = os.environ.get("EHAARM_NB_OUT") or tempfile.mkdtemp(prefix="ehaarm_sweep_")
radii = tuple(float(r) for r in os.environ.get("EHAARM_NB_RADII", "0.1,0.2,0.3,0.4,0.5").split(","))
sobol_n = int(os.environ.get("EHAARM_NB_SOBOL_N", "256"))
cfg = SweepConfig(
    controllers=controllers,
    samples=samples,
    chunk=min(samples, 1024),
    block=min(samples, 128),
    t1=t1,
)
print(cfg.to_dict())
print(jax.local_devices())

# %% [markdown]
# Run the sweep (chunks are written to `out/chunks`; rerunning with `resume=True` skips
# finished ones).

# %%
summary = run_sweep(cfg, out, resume=True)
print(format_summary(summary))

# %% [markdown]
# Per-sample results: status counts, and the samples that failed (never averaged in).

# %%
results = load_results(out, cfg)
for name, r in results.items():
    counts = np.bincount(r["status"], minlength=4)
    print(
        f"{name}: ok {counts[0]}, solver {counts[1]}, non-finite {counts[2]}, envelope {counts[3]}"
    )
    print(
        "  sample 0 (paper IV-C case): factors",
        np.round(r["factors"][0], 3).tolist(),
        "status",
        int(r["status"][0]),
    )

# %%
fig = plot_distributions(results)

# %%
fig2 = plot_drivers(results, summary, cfg.vary.names)

# %% [markdown]
# ## Failure map
#
# The violation probability (the run did not reach t1 inside the envelope) in bins of each
# varied parameter, with exact intervals, and over the two parameters whose bins differ
# most (`failures.png` beside the summary).

# %%
import json

from ehaarm.sweep import plot_failure_maps, results_table

fm = json.loads(open(os.path.join(out, "failures.json")).read())
fig3 = plot_failure_maps(fm)
# the per-sample table, as pandas users expect it (also written as results.parquet)
print(results_table(results, cfg.vary.names).to_pandas().head())

# %% [markdown]
# ## Robustness degradation curve
#
# The same sample keys at every radius r (common random numbers): every factor is 1 + r w
# with the same w for a sample at every r, so neighbouring points differ by the radius
# only. The margin is the largest radius whose lower confidence bound (Bonferroni over the
# radii) still certifies 95 %.

# %%
deg = run_degradation(cfg, radii, os.path.join(out, "degradation"), resume=True, log=print)
fig4 = plot_degradation(deg)
for ctrl, per in deg["controllers"].items():
    print(ctrl, "margin:", per["envelope"]["margin"])

# %% [markdown]
# ## Sobol indices
#
# Saltelli's design through SALib: N base samples give N (D + 2) rollouts per controller,
# and the first-order (alone) and total-order (with interactions) shares of each output's
# variance, with bootstrap intervals.

# %%
vary = VarySpec(
    names=cfg.vary.names, lo=cfg.vary.lo, hi=cfg.vary.hi, paper_sample0=False,
    design="sobol", base_samples=sobol_n,
)
scfg = SweepConfig(
    controllers=controllers, samples=vary.design_samples, vary=vary, chunk=1024,
    block=min(128, vary.design_samples), t1=t1,
)
run_sweep(scfg, os.path.join(out, "sobol"), resume=True)
print(open(os.path.join(out, "sobol", "summary.txt")).read().split("Sobol indices")[1])

# %% [markdown]
# ## The worst sample, replayed
#
# The sample with the smallest envelope margin, on the sweep's own fixed-step engine (its
# metrics equal the sweep's) and on the adaptive solver: the worst samples are the ones
# most sensitive to the integrator, so this comparison is worth a look before trusting a
# rate near its requirement.

# %%
name = controllers[0]
worst = summary[name]["worst"][0]["sample"]
fixed = replay_sample(out, worst, name)
adaptive = replay_sample(out, worst, name, engine="adaptive")
print(f"sample {worst}: fixed-step metrics equal the sweep's: {fixed.equal()}")
for k, a, b in adaptive.comparison():
    print(f"  {k:14s} adaptive {np.round(np.asarray(a, float), 4)}  fixed {np.round(np.asarray(b, float), 4)}")
from ehaarm import plot_tracking  # noqa: E402

fig5 = plot_tracking(
    {"fixed step": fixed.arrays, "adaptive": adaptive.arrays},
    title=f"{cfg.scenario}: sample {worst}, {name.upper()}",
)
