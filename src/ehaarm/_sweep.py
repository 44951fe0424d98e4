"""Monte Carlo robustness sweeps: sampled parametric uncertainty, one jitted and vmapped
fixed-step closed loop per chunk, sharded over devices and hosts, chunk files with resume,
a summary table and plots.

The closed loop is the core's: every sample integrates
:func:`ehaarm._closed_loop.closed_loop_rhs` (plant (8), controller (18)-(30), saturation)
with the core's :func:`~ehaarm._closed_loop.signals` and :func:`~ehaarm._metrics.metrics`
on the save grid. Only the integrator differs from :func:`~ehaarm._closed_loop.simulate`:

- **fixed steps** (classical RK4, ``dt`` = 2.5e-4 s by default). Under ``vmap`` an adaptive
  solver makes every sample take as many steps as the slowest one, and its error control,
  event and save machinery dominate a step. The loop's fastest modes are the pressure loop
  (C3 = 2000 1/s) and the friction tanh near zero speed (up to ~5e3 1/s for light, low-inertia
  samples); RK4's real stability limit is |lambda dt| < 2.79. ``scripts/bench_sweep.py``
  measures the accuracy against a tight-tolerance adaptive reference.
- **only metrics leave the device**: the state is integrated in a ``lax.scan`` that keeps
  the save-grid signals the metrics need (error, currents, envelope margin), never the
  controller state (the ANNC's 125 weights per saved time).
- **status** as in :func:`simulate`: a step that produces a non-finite state, or (for the
  backstepping controllers) an error on or outside the PPC envelope, stops the sample there
  (its state is frozen, later saved times are invalid). Fixed steps never give SOLVER.

Sampling. Sample ``i`` draws its factors from ``fold_in(PRNGKey(seed), i)`` alone, so the
results depend neither on the chunk size nor on the number of devices or hosts. Each varied
parameter p with range [lo, hi] gets a factor (multiplying the nominal value of Table I):

- ``uniform``: lo + (hi - lo) U;
- ``lognormal``: exp(N(m, s^2)) with median sqrt(lo hi), m = log sqrt(lo hi), and
  s = log(hi / lo) / (2 * 1.96), so that lo and hi are the 2.5 % and 97.5 % quantiles.

Sample 0 is the paper's IV-C case (m1, m2, mf x1.5; L1 x1.3; L2 x0.7; I1 x0.7; I2 x1.3;
mu x1.5) for every varied parameter whose IV-C factor (1 for those IV-C leaves alone) lies
in its range: with the default ranges it is exactly the paper's case.

The simulated plant is the *nominal* plant times the sample's factors (a scenario's own
``scales`` are not applied: the sweep's factors replace them). The scenario supplies the
demands, the initial state, the horizon and the saturation.

Scale-out.

- Local devices: each chunk is padded to a multiple of the local device count and laid out
  with ``NamedSharding(Mesh(jax.local_devices(), ("batch",)), P("batch"))``; XLA partitions
  the vmapped batch, one slice per device. To use both cores of a CPU host as two devices
  (often faster than one multi-threaded device), set before Python starts::

      XLA_FLAGS=--xla_force_host_platform_device_count=2 ehaarm sweep ...

- Several hosts (``jax.distributed``): every process runs the same command with its own
  ``--process-id``; process p owns the chunks k with k % P == p, computes them on its local
  devices and writes its own chunk files into the shared ``--out`` folder (no collectives are
  needed: samples are independent). Process 0 waits for every chunk file and writes the
  summary. E.g. two hosts::

      host0$ ehaarm sweep --samples 100000 --out /shared/run --coordinator host0:8476 \\
                 --num-processes 2 --process-id 0
      host1$ ehaarm sweep --samples 100000 --out /shared/run --coordinator host0:8476 \\
                 --num-processes 2 --process-id 1

  (``--coordinator`` is passed to ``jax.distributed.initialize``; on SLURM or TPU pods
  ``--coordinator auto`` lets JAX detect all three.) Without a shared folder, copy all
  chunk files into one folder and run the same command with ``--resume`` there: it finds
  every chunk done and only writes the summary.

Files in ``--out``: ``sweep.json`` (the settings; ``--resume`` refuses a folder whose
settings differ), ``chunks/<controller>_<k>.npz`` (chunk k: sample indices, factors, status
and metrics, written atomically), and at the end ``results_<controller>.npz`` (all samples,
in index order), ``summary.txt`` / ``summary.json`` and the plots ``dist.png`` and
``drivers.png``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._closed_loop import ENVELOPE, NONFINITE, OK, STATUS_NAMES, Rollout, Signals, closed_loop_rhs, signals
from ._errors import EhaarmError
from ._metrics import metrics
from ._plant import Plant, check_scale
from ._ppc import envelope_margin

# ----------------------------------------------------------------------------- sampling
DEFAULT_VARY = ("m1", "m2", "mf", "I1", "I2", "L1", "L2", "mu")
DEFAULT_RANGE = (0.5, 1.5)
# The paper's IV-C case (section IV-C, SPEC section 3): sample 0 of a default sweep.
PAPER_CASE = {"m1": 1.5, "m2": 1.5, "mf": 1.5, "L1": 1.3, "L2": 0.7, "I1": 0.7, "I2": 1.3, "mu": 1.5}
DISTRIBUTIONS = ("uniform", "lognormal")
# lo and hi are the 2.5 % and 97.5 % quantiles of the lognormal: z = 1.96.
_Z975 = 1.959963984540054
_ARM_FIELDS = ("m1", "m2", "mf", "I1", "I2", "Lc1", "Lc2", "L1", "L2", "g", "mu", "friction_speed")


@dataclasses.dataclass(frozen=True)
class VarySpec:
    """Which plant parameters vary, over which ranges of factors, by which distribution."""

    names: tuple[str, ...] = DEFAULT_VARY
    lo: tuple[float, ...] = tuple(DEFAULT_RANGE[0] for _ in DEFAULT_VARY)
    hi: tuple[float, ...] = tuple(DEFAULT_RANGE[1] for _ in DEFAULT_VARY)
    dist: str = "uniform"
    paper_sample0: bool = True

    def __post_init__(self):
        if not self.names:
            raise EhaarmError("vary at least one parameter")
        if len(set(self.names)) != len(self.names):
            raise EhaarmError(f"a parameter is varied twice: {list(self.names)}")
        if not (len(self.lo) == len(self.hi) == len(self.names)):
            raise EhaarmError("one range per varied parameter")
        if self.dist not in DISTRIBUTIONS:
            raise EhaarmError(f"unknown distribution {self.dist!r}; choose uniform or lognormal")
        for n, lo, hi in zip(self.names, self.lo, self.hi):
            if n not in _ARM_FIELDS:
                raise EhaarmError(
                    f"cannot vary {n!r}: the sweep varies the arm's uncertain parameters "
                    f"({', '.join(_ARM_FIELDS)})")
            check_scale(n, lo)
            check_scale(n, hi)
            if not lo <= hi:
                raise EhaarmError(f"range of {n} must have LO <= HI, got {lo}:{hi}")
            if self.dist == "lognormal" and lo <= 0:
                raise EhaarmError(f"lognormal range of {n} needs LO > 0, got {lo}")

    def to_dict(self) -> dict:
        return {"names": list(self.names), "lo": list(self.lo), "hi": list(self.hi),
                "dist": self.dist, "paper_sample0": self.paper_sample0}


def parse_vary(items) -> tuple[tuple[str, ...], tuple[float, ...], tuple[float, ...]]:
    """NAME=LO:HI items -> (names, lo, hi); raises EhaarmError with the offending item."""
    names, lo, hi = [], [], []
    for text in items:
        name, sep, rng = text.partition("=")
        a, sep2, b = rng.partition(":")
        try:
            if not (sep and sep2 and name):
                raise ValueError
            lo_v, hi_v = float(a), float(b)
        except ValueError:
            raise EhaarmError(f"--vary expects NAME=LO:HI (e.g. m1=0.5:1.5), got {text!r}") from None
        if not (math.isfinite(lo_v) and math.isfinite(hi_v)):
            raise EhaarmError(f"--vary {name}: LO and HI must be finite, got {text!r}")
        names.append(name)
        lo.append(lo_v)
        hi.append(hi_v)
    return tuple(names), tuple(lo), tuple(hi)


def sample_factors(spec: VarySpec, seed: int, indices) -> np.ndarray:
    """Factors (len(indices), len(spec.names)) [float64] of the given sample indices.

    Sample i uses the key fold_in(PRNGKey(seed), i) only. The random bits are drawn as
    uint32 and mapped to (0, 1) in NumPy float64, so the factors are the same with and
    without jax_enable_x64.
    """
    from scipy.special import ndtri

    idx = np.asarray(indices, dtype=np.int64)
    if idx.size == 0:
        return np.zeros((0, len(spec.names)))
    key = jax.random.PRNGKey(int(seed))
    bits = jax.vmap(lambda i: jax.random.bits(jax.random.fold_in(key, i), (len(spec.names),),
                                              jnp.uint32))(jnp.asarray(idx, dtype=jnp.uint32))
    u = (np.asarray(bits, dtype=np.float64) + 0.5) / 2.0**32
    lo, hi = np.asarray(spec.lo, float)[None, :], np.asarray(spec.hi, float)[None, :]
    if spec.dist == "uniform":
        f = lo + (hi - lo) * u
    else:
        sigma = np.log(hi / lo) / (2.0 * _Z975)
        f = np.sqrt(lo * hi) * np.exp(sigma * ndtri(u))
    if spec.paper_sample0 and np.any(idx == 0):
        for j, n in enumerate(spec.names):
            v = PAPER_CASE.get(n, 1.0)
            if spec.lo[j] <= v <= spec.hi[j]:
                f[idx == 0, j] = v
    return f


def perturbed_plant(names: tuple[str, ...], factors, nominal: Plant | None = None) -> Plant:
    """The nominal plant with arm parameter names[j] multiplied by factors[j] (traceable:
    factors may be a traced vector inside jit/vmap)."""
    nominal = Plant() if nominal is None else nominal
    arm = nominal.arm
    new = {n: getattr(arm, n) * factors[j] for j, n in enumerate(names)}
    return Plant(arm=dataclasses.replace(arm, **new), actuator=nominal.actuator)


# ----------------------------------------------------------------------------- fast loop
@dataclasses.dataclass(frozen=True)
class FastSolver:
    """Fixed-step integration of the sweep.

    dt: step [s]; save_dt: save grid [s] (a multiple of dt); dtype: "float64" or "float32"
    (float32 traces the whole loop with 64-bit types off)."""

    dt: float = 2.5e-4
    save_dt: float = 0.01
    dtype: str = "float64"

    def __post_init__(self):
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise EhaarmError(f"step dt must be a positive number of seconds, got {self.dt}")
        if not (self.save_dt > 0 and math.isfinite(self.save_dt)):
            raise EhaarmError(f"save step must be a positive number of seconds, got {self.save_dt}")
        r = self.save_dt / self.dt
        if abs(r - round(r)) > 1e-9 * r or round(r) < 1:
            raise EhaarmError(f"save step {self.save_dt} s must be a multiple of dt {self.dt} s")
        if self.dtype not in ("float64", "float32"):
            raise EhaarmError(f"dtype must be float64 or float32, got {self.dtype!r}")


def _tree_finite(tree):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))


def _axpy(a, x, y):
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def fast_rollout(plant, controller, demand, q0, umax, t1: float, solver: FastSolver,
                 stop: bool | None = None):
    """One closed-loop rollout by fixed-step RK4 on the core's ``closed_loop_rhs``, returning
    (Metrics, status, t_stop); jit/vmap-able. Same state layout, saturation, signals and
    metrics as :func:`ehaarm._closed_loop.simulate` + ``signals`` + ``metrics``."""
    dt = solver.dt
    n_save = int(round(t1 / solver.save_dt))
    if n_save < 1 or abs(n_save * solver.save_dt - t1) > 1e-9 * max(1.0, t1):
        raise EhaarmError(f"t1 = {t1} s must be a positive multiple of the save step {solver.save_dt} s")
    n_sub = int(round(solver.save_dt / dt))
    stop = controller.uses_ppc if stop is None else stop
    args = (plant, controller, demand, umax)
    dtype = q0.dtype
    zero = jnp.zeros_like(q0)
    # the solver's state of closed_loop_rhs: (q, qdot, p_L [MPa], controller state)
    y0 = (q0, zero, zero, controller.init_state(0.0, q0, zero, zero))
    p_scale = 1e6

    # The carry keeps every length-2 vector as two scalars: under vmap each becomes a
    # contiguous (batch,) array, where a (batch, 2) layout would leave XLA a minor
    # dimension of 2 to vectorise over and a strided slice for every q[0], q[1].
    def split(tree):
        return jax.tree_util.tree_map(lambda a: (a[0], a[1]) if a.shape == (2,) else a, tree)

    def merge(tree):
        return jax.tree_util.tree_map(lambda a: jnp.stack(a) if isinstance(a, tuple) else a, tree,
                                      is_leaf=lambda a: isinstance(a, tuple) and len(a) == 2
                                      and all(getattr(x, "shape", None) == () for x in a))

    def f(t, y):
        return split(closed_loop_rhs(t, merge(y), args))

    def rk4(t, y):
        h = jnp.asarray(dt, dtype)
        k1 = f(t, y)
        k2 = f(t + h / 2, _axpy(h / 2, k1, y))
        k3 = f(t + h / 2, _axpy(h / 2, k2, y))
        k4 = f(t + h, _axpy(h, k3, y))
        return jax.tree_util.tree_map(lambda y_, a, b, c, d: y_ + (h / 6) * (a + 2 * b + 2 * c + d),
                                      y, k1, k2, k3, k4)

    def step(carry, i):
        y, status, t_stop, t0 = carry
        t = t0 + i * jnp.asarray(dt, dtype)
        y_new = rk4(t, y)
        t_new = t + jnp.asarray(dt, dtype)
        bad = ~_tree_finite(y_new)
        new = jnp.where(bad, NONFINITE, OK)
        if stop:
            outside = envelope_margin(controller.ppc, t_new, jnp.stack(y_new[0]) - demand(t_new)) <= 0
            new = jnp.where(~bad & outside, ENVELOPE, new)
        running = status == OK
        new = jnp.where(running, new, status)
        advance = running & (new == OK)
        y = jax.tree_util.tree_map(lambda a, b: jnp.where(advance, b, a), y, y_new)
        t_stop = jnp.where(running & ~advance, t, t_stop)
        return (y, new.astype(jnp.int32), t_stop, t0), None

    def save(y, t):
        one = Rollout(ts=t[None], q=y[0][None], qdot=y[1][None], p_L=(y[2] * p_scale)[None],
                      ctrl=jax.tree_util.tree_map(lambda a: a[None], y[3]),
                      valid=jnp.ones((1,), bool), status=jnp.int32(0), t_stop=t, num_steps=jnp.int32(0))
        s = signals(one, plant, controller, demand, umax)
        return (y[0], y[1], y[2] * p_scale), jax.tree_util.tree_map(lambda a: a[0], s)

    def interval(carry, j):
        y, status, t_stop = carry
        t0 = j * jnp.asarray(solver.save_dt, dtype)
        (y, status, t_stop, _), _ = jax.lax.scan(step, (split(y), status, t_stop, t0),
                                                 jnp.arange(n_sub, dtype=dtype))
        y = merge(y)
        t_end = (j + 1) * jnp.asarray(solver.save_dt, dtype)
        return (y, status, t_stop), save(y, t_end)

    ts = jnp.arange(n_save + 1, dtype=dtype) * jnp.asarray(solver.save_dt, dtype)
    carry0 = (y0, jnp.int32(OK), jnp.asarray(t1, dtype))
    (yT, status, t_stop), (xs, sig) = jax.lax.scan(interval, carry0, jnp.arange(n_save, dtype=dtype))
    x0, s0 = save(y0, jnp.asarray(0.0, dtype))
    xs = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), x0, xs)
    sig = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), s0, sig)
    valid = ts <= t_stop
    roll = Rollout(ts=ts, q=xs[0], qdot=xs[1], p_L=xs[2], ctrl=jnp.zeros((n_save + 1, 0), dtype),
                   valid=valid, status=status, t_stop=t_stop,
                   num_steps=jnp.int32(n_save * n_sub))
    return metrics(roll, sig, umax), status, t_stop
