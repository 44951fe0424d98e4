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
# A Monte Carlo sweep over the arm's uncertain parameters (each of m1, m2, mf, I1, I2, L1,
# L2, mu scaled by a factor drawn in [0.5, 1.5]) on the IV-C demands with 20 mA saturation.
# Sample 0 is the paper's IV-C case. Small settings come from environment variables so that
# the tests can execute this notebook quickly:
# `EHAARM_NB_SAMPLES`, `EHAARM_NB_T1`, `EHAARM_NB_CONTROLLERS`, `EHAARM_NB_OUT`.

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
    format_summary,
    load_results,
    plot_distributions,
    plot_drivers,
    run_sweep,
)

samples = int(os.environ.get("EHAARM_NB_SAMPLES", "256"))
t1 = float(os.environ.get("EHAARM_NB_T1", "20"))
controllers = tuple(os.environ.get("EHAARM_NB_CONTROLLERS", "pid,tbc,annc").split(","))
out = os.environ.get("EHAARM_NB_OUT") or tempfile.mkdtemp(prefix="ehaarm_sweep_")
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
