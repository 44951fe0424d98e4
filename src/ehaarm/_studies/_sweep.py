"""Monte Carlo robustness sweeps: sampled parametric uncertainty, one jitted and vmapped
fixed-step closed loop per chunk, sharded over devices and hosts, chunk files with resume,
a summary table and plots.

The closed loop is the core's: every sample integrates
:func:`ehaarm._simulate._closed_loop.closed_loop_rhs` (plant (8), controller (18)-(30), saturation)
with the core's :func:`~ehaarm._simulate._closed_loop.signals` and :func:`~ehaarm._simulate._metrics.metrics`
on the save grid. Only the integrator differs from :func:`~ehaarm._simulate._closed_loop.simulate`:

- **fixed steps**: by default Carpenter & Kennedy's five-stage, fourth-order low-storage
  Runge-Kutta method ("ck45") at ``dt`` = 1/1200 s (12 steps per 10 ms save step);
  classical RK4 ("rk4") is the alternative. Under ``vmap`` an adaptive solver makes every
  sample take as many steps as the slowest one, and its error control, event and save
  machinery dominate a step. The loop's fastest modes are the pressure loop (C3 = 2000
  1/s) and the friction tanh near zero speed (up to ~5e3 1/s for light, low-inertia
  samples), so the step is bounded by stability on the negative real axis: |lambda dt| <
  2.79 for RK4 and < 4.66 for ck45 (per evaluation of the vector field 0.70 against 0.93).
  Measured over 128 plants (``scripts/bench_sweep.py``; float32, worst change of the steady
  max |e| against float64 RK4 at 2.5e-4 s): RK4 at 5e-4 s 7.7e-3 deg (TBC), 1.8e-4 deg
  (ANNC); ck45 at 1/1200 s 2.1e-3 and 2.6e-3 deg, 1.7x and 1.4x faster; ck45 at 1e-3 s
  1.1e-2 deg (TBC). RK4 at 6.25e-4 s already moved the TBC's worst plant by 0.06 deg, and a
  second-order Rosenbrock-W method (ROS2, exact 6x6 Jacobian of the plant states) was no
  better (at 1e-3 s it disagreed on the status of half the plants).
- **only metrics leave the device**: the state is integrated in a ``lax.scan`` that keeps
  the save-grid signals the metrics need (error, currents, envelope margin), never the
  controller state (the ANNC's 125 weights per saved time).
- **status** as in :func:`simulate`: a step that produces a non-finite state, or (for the
  backstepping controllers) an error on or outside the PPC envelope, stops the sample there
  (its state is frozen, later saved times are invalid). Fixed steps never give SOLVER.

Sampling. Sample ``i`` draws its factors from ``fold_in(PRNGKey(seed), i)`` alone and is
computed in a vmapped block of exactly ``block`` samples (see :class:`BatchRunner`), so the
results depend neither on the chunk size nor on the number of devices or hosts: they are
bitwise identical (every block runs the same single-device program). Each varied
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

- Local devices: each chunk is cut into groups of block x (local device count) samples,
  laid out with ``NamedSharding(Mesh(jax.local_devices(), ("batch",)), P("batch"))``, and
  each device runs the block program on its own shard (see :class:`BatchRunner`). On a CPU
  host ``ehaarm sweep`` makes one JAX device per core (``--cpu-devices``, default: all
  cores; two devices ran the batch 2.2x faster than one multi-threaded device here).

- Local worker processes (the default on a CPU-only host with 2 or more cores,
  ``--cpu-workers``): one process per core, pinned to it, with one JAX device each (see
  :mod:`ehaarm._studies._workers`). Devices in one process share XLA's thread pool and ran at 0.7x
  of two pinned cores here; two workers ran the TBC 2.4x faster than two devices.

- Layout: under ``vmap`` the time loop runs batch-last (see :func:`batch_last`); on a CPU
  the block program is compiled without YNNPACK fusions and, with AVX-512, for 512-bit
  vectors (see :func:`_options`).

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

import contextlib
import dataclasses
import functools
import json
import math
import sys
import threading
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._simulate._closed_loop import (
    ENVELOPE,
    NONFINITE,
    OK,
    STATUS_NAMES,
    Rollout,
    Signals,
    _finite,
    closed_loop_rhs,
    law_signals,
)
from .._errors import EhaarmError
from .._io import FORMAT_VERSIONS
from .._simulate._metrics import metrics
from .._model._plant import Plant, check_scale, contact_torque, scale_plant
from .._control._ppc import envelope_margin
from .._simulate._scenarios import IV_C_FACTORS

# ----------------------------------------------------------------------------- sampling
DEFAULT_VARY = ("m1", "m2", "mf", "I1", "I2", "L1", "L2", "mu")
DEFAULT_RANGE = (0.5, 1.5)
# The paper's IV-C case (section IV-C): sample 0 of a default sweep.
PAPER_CASE = IV_C_FACTORS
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
                    f"({', '.join(_ARM_FIELDS)})"
                )
            check_scale(n, lo)
            check_scale(n, hi)
            if not lo <= hi:
                raise EhaarmError(f"range of {n} must have LO <= HI, got {lo}:{hi}")
            if self.dist == "lognormal" and lo <= 0:
                raise EhaarmError(f"lognormal range of {n} needs LO > 0, got {lo}")

    def to_dict(self) -> dict:
        return {
            "names": list(self.names),
            "lo": list(self.lo),
            "hi": list(self.hi),
            "dist": self.dist,
            "paper_sample0": self.paper_sample0,
        }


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
            raise EhaarmError(
                f"--vary expects NAME=LO:HI (e.g. m1=0.5:1.5), got {text!r}"
            ) from None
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
    bits = jax.vmap(
        lambda i: jax.random.bits(jax.random.fold_in(key, i), (len(spec.names),), jnp.uint32)
    )(jnp.asarray(idx, dtype=jnp.uint32))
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
    """The nominal plant with parameter names[j] multiplied by factors[j] (traceable:
    factors may be a traced vector inside jit/vmap)."""
    nominal = Plant() if nominal is None else nominal
    return scale_plant(nominal, {n: factors[j] for j, n in enumerate(names)})


# ----------------------------------------------------------------------------- fast loop
# Fixed-step methods of the sweep, one row per stage s:
# (c_s, b_s, a_s, time of the state the stage produces), all in units of the step h.
# - rk4: classical RK4 written as k_s = f(t + c_s h, Y_s), sum += b_s k_s, and the next
#   stage state Y_{s+1} = y + a_s h k_s; after the last stage y + h sum is the new state.
# - ck45: Carpenter & Kennedy's RK4(3)5[2N] (NASA TM-109112, 1994), five stages in the
#   low-storage form dY = a_s dY + h k_s, Y = Y + b_s dY. Its stability interval on the
#   negative real axis is 4.66 (RK4: 2.79), so for the stiff friction and pressure modes it
#   allows a 1.67x larger step for 1.25x the evaluations per step.
_CK_A = (
    0.0,
    -567301805773 / 1357537059087,
    -2404267990393 / 2016746695238,
    -3550918686646 / 2091501179385,
    -1275806237668 / 842570457699,
)
_CK_B = (
    1432997174477 / 9575080441755,
    5161836677717 / 13612068292357,
    1720146321549 / 2090206949498,
    3134564353537 / 4481467310338,
    2277821191437 / 14882151754819,
)
_CK_C = (
    0.0,
    1432997174477 / 9575080441755,
    2526269341429 / 6820363962896,
    2006345519317 / 3224310063776,
    2802321613138 / 2924317926251,
)
# - rk47: seven stages, fourth order, in the same form as rk4 (each stage state from the
#   previous stage only, Y_{s+1} = y + a_s h k_s, so c_{s+1} = a_s), derived for this loop:
#   its stability polynomial 1 + z + ... + z^4/24 + g5 z^5 + g6 z^6 + g7 z^7 maximizes the
#   interval on the negative real axis (14.55, against ck45's 4.66 and RK4's 2.79; 2.08 per
#   stage against 0.93), and the rows solve the eight fourth-order conditions with those
#   g5..g7 (least squares from random starts; residuals below 1e-12). On the imaginary
#   axis it is stable to 3.6 (RK4: 2.83). Not the default: at 1/600 s it kept the ANNC's
#   steady error within 4.3e-3 deg but moved the TBC's by 1.7e-2 deg.
_RK47_A = (
    0.0,
    0.04951329348053946,
    0.19921240768170492,
    0.2945883955355972,
    0.7889355476076375,
    0.7544933332830328,
    0.061322157852565104,
)
_RK47_B = (
    0.02729795148366213,
    -0.17153513001094964,
    0.622127411150194,
    -0.08717553402662394,
    0.4046391628786025,
    0.11318287732448999,
    0.09146326120062488,
)
_TABLEAUX = {
    "rk4": (
        (0.0, 1 / 6, 0.5, 0.5),
        (0.5, 1 / 3, 0.5, 0.5),
        (0.5, 1 / 3, 1.0, 1.0),
        (1.0, 1 / 6, 0.0, 1.0),
    ),
    "ck45": tuple((_CK_C[i], _CK_B[i], _CK_A[i], (_CK_C + (1.0,))[i + 1]) for i in range(5)),
    "rk47": tuple(
        (_RK47_A[i], _RK47_B[i], (_RK47_A + (0.0,))[i + 1], (_RK47_A + (1.0,))[i + 1])
        for i in range(7)
    ),
}


def rkc_rows(stages: int, damping: float = 2 / 13) -> tuple[tuple[float, ...], ...]:
    """Stage rows of the second-order Runge-Kutta-Chebyshev method (Sommeijer, Shampine &
    Verwer 1998) with ``stages`` stages and damping eps.

    Row j (stage j = 0 .. s-1) is (c_j, cy, cp, cpp, ck, cf0, c_{j+1}): the stage evaluates
    k_j = f(t + c_j h, Y_j) and forms Y_{j+1} = cy y + cp Y_j + cpp Y_{j-1} + h (ck k_j +
    cf0 k_0); Y_s is the new state. Its stability interval on the negative real axis grows
    as about 0.65 s^2 (for eps = 2/13), against 4.66 for ck45's five stages."""
    s, w0 = stages, 1.0 + damping / stages**2
    t, dt, d2t = [1.0, w0], [0.0, 1.0], [0.0, 0.0]
    for j in range(2, s + 1):
        t.append(2 * w0 * t[j - 1] - t[j - 2])
        dt.append(2 * t[j - 1] + 2 * w0 * dt[j - 1] - dt[j - 2])
        d2t.append(4 * dt[j - 1] + 2 * w0 * d2t[j - 1] - d2t[j - 2])
    w1 = dt[s] / d2t[s]
    b = [d2t[j] / dt[j] ** 2 if j >= 2 else 0.0 for j in range(s + 1)]
    b[0] = b[1] = b[2]
    a = [1.0 - b[j] * t[j] for j in range(s + 1)]
    c = [w1 * d2t[j] / dt[j] if j >= 2 else 0.0 for j in range(s + 1)]
    c[1] = c[2] / dt[2]
    rows = [(0.0, 1.0, 0.0, 0.0, b[1] * w1, 0.0, c[1])]
    for j in range(2, s + 1):
        mu, nu = 2 * b[j] * w0 / b[j - 1], -b[j] / b[j - 2]
        mut = 2 * b[j] * w1 / b[j - 1]
        rows.append((c[j - 1], 1.0 - mu - nu, mu, nu, mut, -a[j - 1] * mut, c[j]))
    return tuple(rows)


def _method_rows(method: str):
    if method in _TABLEAUX:
        return _TABLEAUX[method]
    if method.startswith("rkc") and method[3:].isdigit() and 2 <= int(method[3:]) <= 64:
        return rkc_rows(int(method[3:]))
    raise EhaarmError(
        f"method must be one of {', '.join(_TABLEAUX)} or rkcS (S = 2..64 stages), got {method!r}"
    )


@dataclasses.dataclass(frozen=True)
class FastSolver:
    """Fixed-step integration of the sweep.

    dt: step [s]; save_dt: save grid [s] (a multiple of dt); dtype: "float64" or "float32"
    (float32 traces the whole loop with 64-bit types off); method: "rk4" (classical),
    "ck45" (Carpenter-Kennedy's five-stage, fourth-order, low-storage method), "rk47"
    (seven stages, fourth order, a wide real stability interval; see ``_TABLEAUX``) or
    "rkcS" (S-stage second-order Runge-Kutta-Chebyshev, :func:`rkc_rows`)."""

    dt: float = 1 / 1200
    save_dt: float = 0.01
    dtype: str = "float32"
    method: str = "ck45"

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
        _method_rows(self.method)


_SHAPE_CHECKS = {"depth": 0, "saved": None}
_SHAPE_CHECKS_LOCK = threading.Lock()


@contextlib.contextmanager
def _per_sample_shapes_off():
    """Inside a batch-last region every array has a trailing batch axis, so the per-sample
    shapes in the library's signatures (checked at run time when jaxtyping's import hook is
    installed, as in the tests) do not hold there: those checks are paused (for every
    thread, while any thread is inside; compilation runs in threads)."""
    from jaxtyping import config

    with _SHAPE_CHECKS_LOCK:
        if _SHAPE_CHECKS["depth"] == 0:
            _SHAPE_CHECKS["saved"] = config.jaxtyping_disable
            config.update("jaxtyping_disable", True)
        _SHAPE_CHECKS["depth"] += 1
    try:
        yield
    finally:
        with _SHAPE_CHECKS_LOCK:
            _SHAPE_CHECKS["depth"] -= 1
            if _SHAPE_CHECKS["depth"] == 0:
                config.update("jaxtyping_disable", _SHAPE_CHECKS["saved"])


def batch_last(fn):
    """``fn(*args, batch=B)`` written for arrays whose trailing axis is the batch, made into
    a function of per-sample arguments that ``vmap`` batches by calling ``fn`` once.

    Under plain ``vmap`` a per-joint vector (2,) becomes (batch, 2): every ``stack`` of the
    two joints' expressions is a concatenation along the minor axis, and XLA's CPU backend
    emits the large fused loops of the closed loop with a branch per element, as scalar
    code. With the batch trailing, (2, batch), the joints are rows and each row is a
    contiguous, vectorizable loop over the batch. Under ``vmap`` the rule moves batched
    inputs' axis 0 to the end and gives unbatched ones a trailing axis of 1 (a (2,) gain
    becomes (2, 1) and broadcasts); called directly, every input gets a trailing axis of 1.
    The outputs' trailing axis is moved back to the front (or dropped). ``fn`` sees no
    ``vmap``: inside it, a per-sample scalar is a (batch,) array that broadcasts against
    (2, batch) and (k, batch) state, and the per-sample library functions it calls (plant,
    PPC, PID, TBC, ANNC) reduce over explicit leading axes, so they work on both layouts.
    """

    def call(batch, batched, args):
        def to_last(a, b):
            return jnp.moveaxis(a, 0, -1) if b else jnp.asarray(a)[..., None]

        args = jax.tree_util.tree_map(to_last, tuple(args), tuple(batched))
        with _per_sample_shapes_off(), jax.numpy_rank_promotion("allow"):
            out = fn(*args, batch=batch)
        return jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, -1, 0), out)

    @jax.custom_batching.custom_vmap
    def wrapped(*args):
        unbatched = jax.tree_util.tree_map(lambda _: False, args)
        return jax.tree_util.tree_map(lambda a: a[0], call(1, unbatched, args))

    @wrapped.def_vmap
    def _rule(axis_size, in_batched, *args):
        out = call(axis_size, in_batched, args)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return wrapped


def _axpy(a, x, y):
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def fast_rollout(
    plant, controller, demand, q0, umax, t1: float, solver: FastSolver, stop: bool | None = None
):
    """One closed-loop rollout by fixed steps (``solver.method``) on the core's
    ``closed_loop_rhs``, returning
    (Metrics, status, t_stop); jit/vmap-able. Same state layout, saturation, signals and
    metrics as :func:`ehaarm.simulate` + :func:`ehaarm.signals` + :func:`ehaarm.metrics`.
    Under ``vmap`` the whole time loop runs once on the batch, laid out batch-last (see
    :func:`batch_last`), for a controller that declares ``batch_last_safe`` (see
    :class:`ehaarm.AbstractController`); any other controller runs per sample under
    plain ``vmap``."""
    n_save = int(round(t1 / solver.save_dt))
    if n_save < 1 or abs(n_save * solver.save_dt - t1) > 1e-9 * max(1.0, t1):
        raise EhaarmError(
            f"t1 = {t1} s must be a positive multiple of the save step {solver.save_dt} s"
        )
    n_sub = int(round(solver.save_dt / solver.dt))
    n_st = len(_method_rows(solver.method))  # stages per step
    if n_st * n_sub * n_save >= 2**31:
        raise EhaarmError(f"t1 / dt = {n_sub * n_save} steps is too many; shorten t1 or raise dt")
    stop = controller.uses_ppc if stop is None else stop
    dtype = q0.dtype

    def loop(plant, controller, demand, q0, umax, *, batch):
        return _stage_loop(
            plant, controller, demand, q0, umax, batch, t1, n_save, n_sub, solver, stop, dtype
        )

    if type(controller).batch_last_safe:
        status, t_stop, xs, sig = batch_last(loop)(plant, controller, demand, q0, umax)
    else:  # per-sample layout: plain vmap batches it like any other function
        status, t_stop, xs, sig = loop(plant, controller, demand, q0, umax, batch=None)
    ts = jnp.arange(n_save + 1, dtype=dtype) * jnp.asarray(solver.save_dt, dtype)
    roll = Rollout(
        ts=ts,
        q=xs[0],
        qdot=xs[1],
        p_L=xs[2],
        ctrl=jnp.zeros((n_save + 1, 0), dtype),
        valid=ts <= t_stop,
        status=status,
        t_stop=t_stop,
        num_steps=jnp.int32(n_save * n_sub),
    )
    nan = jnp.full_like(sig["e"], jnp.nan)  # signals the metrics do not read: not computed
    sig = Signals(**sig, q_d=nan, bound_lo=nan, bound_hi=nan, F_hat=nan, F_true=nan)
    return metrics(roll, sig, umax), status, t_stop


# the save-grid signals that metrics() reads (besides tau_contact, from the plant)
_GRID_SIGNALS = ("e", "u_cmd", "u", "margin")


def _stage_loop(plant, controller, demand, q0, umax, batch, t1, n_save, n_sub, solver, stop, dtype):
    """The time loop of :func:`fast_rollout` on batch-last arrays (trailing axis: batch),
    or on per-sample arrays with ``batch=None``.

    Returns (status, t_stop, (q, qdot, p_L) on the save grid, the grid's signals)."""
    rows = _method_rows(solver.method)
    n_st = len(rows)
    n_stages = n_st * n_sub * n_save  # loop iterations: one stage each
    args = (plant, controller, demand, umax)

    def full(a):
        return a if batch is None else jnp.broadcast_to(a, a.shape[:-1] + (batch,))

    per_sample = () if batch is None else (batch,)

    q0 = full(q0)
    zero = jnp.zeros_like(q0)
    # the solver's state of closed_loop_rhs: (q, qdot, p_L [MPa], controller state)
    ctrl0 = jax.tree_util.tree_map(full, controller.init_state(0.0, q0, zero, zero))
    y0 = (q0, zero, zero, ctrl0)
    p_scale = 1e6
    h = jnp.asarray(solver.dt, dtype)

    # One stage per loop iteration, all steps in one flat loop (see _TABLEAUX). Measured on
    # one core (TBC, blocks of 128, per step against four evaluations of the vector field
    # in a plain loop): the four RK4 stages written out in one loop body cost 2.5x (1.7x
    # with the state split into per-joint scalars, the previous version), because XLA
    # fused the stages into each other (duplicated work, layout copies); this flat stage
    # loop costs 1.4x, and the same loop nested inside a loop over save intervals 1.9x.
    # The save grid is written from inside the flat loop by a lax.cond whose predicate
    # depends on the iteration number only.
    coef = jnp.asarray(rows, dtype)
    low_storage = solver.method == "ck45"
    chebyshev = solver.method.startswith("rkc")

    def outside(t, y):
        # NaN-safe: a non-finite q gives a NaN margin, which is not "outside"
        return envelope_margin(controller.ppc, t, y[0] - demand(t)) <= 0

    def save(y, t):
        p_L = y[2] * p_scale
        _, s = law_signals(controller, demand, umax, t, y[0], y[1], p_L, y[3])
        sig = {k: s[k] for k in _GRID_SIGNALS}
        sig["tau_contact"] = contact_torque(plant.stops, y[0], y[1])
        return (y[0], y[1], p_L), sig

    def stage(carry, j):
        y, ys, acc, status, t_stop, out, grid, f0 = carry
        s = j % n_st
        t = (j // n_st).astype(dtype) * h  # the step's start
        last = s == n_st - 1
        if chebyshev:
            c_s, t_next = coef[s, 0], coef[s, 6]
        else:
            c_s, b_s, a_s, t_next = coef[s, 0], coef[s, 1], coef[s, 2], coef[s, 3]
        k = closed_loop_rhs(t + c_s * h, ys, args)
        if chebyshev:  # acc is Y_{j-1}, f0 is k_0
            f0 = jax.tree_util.tree_map(lambda a, b: jnp.where(s == 0, b, a), f0, k)
            cy, cp, cpp, ck, cf0 = (coef[s, i] for i in range(1, 6))
            y_new = jax.tree_util.tree_map(
                lambda y0, yj, yp, kj, k0: cy * y0 + cp * yj + cpp * yp + h * (ck * kj + cf0 * k0),
                y,
                ys,
                acc,
                k,
                f0,
            )
            acc, ys = ys, y_new
        elif low_storage:  # acc is dY: dY = a_s dY + h k, Y = Y + b_s dY
            acc = jax.tree_util.tree_map(lambda d, kk: a_s * d + h * kk, acc, k)
            ys = _axpy(b_s, acc, ys)
            y_new = ys
        else:  # acc is the weighted sum of the k's
            acc = _axpy(b_s, k, acc)
            y_new = jax.tree_util.tree_map(lambda a, b: jnp.where(last, a + h * b, a), y, acc)
            ys = _axpy(a_s * h, k, y_new)  # the next stage state (y_new after the last)
        if stop:
            # A step whose stages leave the envelope is a violation even if it then
            # overflows: the law is undefined outside (in float32 the clamped transform
            # (12) reaches log(0) there), so the stage states are checked too.
            out = out | outside(t + t_next * h, ys)

        # The end of a step, as a branch (batch-last, so no vmap turns it into a select):
        # the other stages skip the finiteness check and the update of the committed state.
        def end_of_step(c):
            y, status, t_stop, out, acc = c
            finite = _finite(y_new, batch_last=batch is not None)
            new = jnp.where(out, ENVELOPE, jnp.where(finite, OK, NONFINITE))
            running = status == OK
            advance = running & (new == OK)
            y = jax.tree_util.tree_map(lambda a, b: jnp.where(advance, b, a), y, y_new)
            t_stop = jnp.where(running & ~advance, t, t_stop)
            status = jnp.where(running, new, status).astype(jnp.int32)
            if not (low_storage or chebyshev):  # (the low-storage form restarts by a_0 = 0)
                acc = jax.tree_util.tree_map(jnp.zeros_like, acc)
            return y, status, t_stop, jnp.zeros_like(out), acc

        y, status, t_stop, out, acc = jax.lax.cond(
            last, end_of_step, lambda c: c, (y, status, t_stop, out, acc)
        )

        # the end of a save interval: the (possibly frozen) state and its signals
        i_save = (j + 1) // (n_st * n_sub)

        def write(g):
            row = save(y, i_save.astype(dtype) * jnp.asarray(solver.save_dt, dtype))
            return jax.tree_util.tree_map(
                lambda buf, v: jax.lax.dynamic_update_index_in_dim(buf, v, i_save, 0), g, row
            )

        grid = jax.lax.cond((j + 1) % (n_st * n_sub) == 0, write, lambda g: g, grid)
        return (y, ys, acc, status, t_stop, out, grid, f0), None

    row0 = save(y0, jnp.asarray(0.0, dtype))
    grid0 = jax.tree_util.tree_map(
        lambda v: jnp.zeros((n_save + 1,) + v.shape, v.dtype).at[0].set(v), row0
    )
    carry0 = (
        y0,
        y0,
        jax.tree_util.tree_map(jnp.zeros_like, y0),
        jnp.full(per_sample, OK, jnp.int32),
        jnp.full(per_sample, t1, dtype),
        jnp.zeros(per_sample, bool),
        grid0,
        jax.tree_util.tree_map(jnp.zeros_like, y0) if chebyshev else None,
    )
    (_, _, _, status, t_stop, _, (xs, sig), _), _ = jax.lax.scan(
        stage, carry0, jnp.arange(n_stages, dtype=jnp.int32)
    )
    return status, t_stop, xs, sig


METRIC_FIELDS = (
    "steady_max_e",
    "rms_e",
    "peak_u",
    "peak_u_cmd",
    "sat_frac",
    "u2_int",
    "min_margin",
    "envelope_held",
    "t_violation",
    "t_contact",
)


def _cast(tree, dtype):
    return jax.tree_util.tree_map(
        lambda a: jnp.asarray(np.asarray(a), dtype) if eqx.is_inexact_array(a) else a, tree
    )


# ----------------------------------------------------------------------------- settings
@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Everything that determines a sweep's numbers (recorded in ``sweep.json``)."""

    scenario: str = "sim-uncertain"
    # names of built-in controllers, AbstractController instances, or (label, instance)
    controllers: tuple = ("pid", "tbc", "annc")
    samples: int = 1000
    seed: int = 0
    vary: VarySpec = VarySpec()
    umax: float | None = None  # [mA]; None: the scenario's
    chunk: int = 1024
    block: int = 128  # samples per vmapped block on a device (see BatchRunner)
    t1: float | None = None  # [s]; None: the scenario's
    solver: FastSolver = FastSolver()
    w0: str | None = None
    gains: dict | None = None  # named gains (a gains file's "gains"), for every controller
    end_stops: bool = True  # the joints' end stops in the simulated plant

    def __post_init__(self):
        from .._simulate._run import CONTROLLERS
        from .._simulate._scenarios import get_scenario

        sc = get_scenario(self.scenario)
        if sc.sample_period is not None:
            raise EhaarmError(
                f"scenario {self.scenario!r} uses a sampled controller; the sweep simulates "
                "continuous-time control (choose sim-pid, sim-tbc or sim-uncertain)"
            )
        if not self.controllers:
            raise EhaarmError("name at least one controller")
        for c in self.controllers:
            if isinstance(c, str) and c not in CONTROLLERS:
                raise EhaarmError(f"unknown controller {c!r}; choose from {', '.join(CONTROLLERS)}")
        labels = self.labels
        if len(set(labels)) != len(labels):
            raise EhaarmError(
                f"a controller is named twice: {','.join(labels)} (give instances of one class "
                "distinct labels as (label, controller) pairs)"
            )
        if not (isinstance(self.samples, int) and self.samples >= 1):
            raise EhaarmError(f"--samples must be a positive integer, got {self.samples}")
        if not (isinstance(self.chunk, int) and self.chunk >= 1):
            raise EhaarmError(f"--chunk must be a positive integer, got {self.chunk}")
        if not (isinstance(self.block, int) and self.block >= 1):
            raise EhaarmError(f"--block must be a positive integer, got {self.block}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**32):
            raise EhaarmError(f"--seed must be an integer in [0, 2^32), got {self.seed}")
        if self.umax is not None and (math.isnan(self.umax) or self.umax < 0):
            raise EhaarmError(f"--umax must be >= 0 mA or inf, got {self.umax}")
        if self.t1 is not None and not (self.t1 > 0 and math.isfinite(self.t1)):
            raise EhaarmError(f"--t1 must be a positive number of seconds, got {self.t1}")
        if self.w0 is not None and not Path(self.w0).is_file():
            raise EhaarmError(f"W(0) file {self.w0!r} does not exist")
        n = round(self.horizon / self.solver.save_dt)
        if n < 1 or abs(n * self.solver.save_dt - self.horizon) > 1e-9 * max(1.0, self.horizon):
            raise EhaarmError(
                f"t1 = {self.horizon} s must be a multiple of the save step {self.solver.save_dt} s"
            )

    @property
    def labels(self) -> tuple[str, ...]:
        """The controllers' names: a built-in's name, the label of a (label, controller)
        pair, or an instance's class name in lower case."""
        return tuple(_label(c) for c in self.controllers)

    def controller(self, label: str):
        """The controller of ``label``: a built-in one is built with this sweep's W(0) and
        gains; a user's instance is returned as given."""
        c = self.controllers[self.labels.index(label)]
        if isinstance(c, str):
            from .._simulate._run import make_controller

            return make_controller(c, w0=self.w0, gains=self.gains)
        return c[1] if isinstance(c, tuple) else c

    @property
    def scenario_obj(self):
        from .._simulate._scenarios import get_scenario

        return get_scenario(self.scenario)

    @property
    def horizon(self) -> float:
        return self.scenario_obj.t1 if self.t1 is None else float(self.t1)

    @property
    def saturation(self) -> float:
        return self.scenario_obj.umax if self.umax is None else float(self.umax)

    @property
    def n_chunks(self) -> int:
        return -(-self.samples // self.chunk)

    def chunk_indices(self, k: int) -> np.ndarray:
        return np.arange(k * self.chunk, min((k + 1) * self.chunk, self.samples))

    def to_dict(self) -> dict:
        return {
            "scenario": self.scenario,
            "controllers": [_controller_record(c) for c in self.controllers],
            "samples": self.samples,
            "seed": self.seed,
            "vary": self.vary.to_dict(),
            "umax_mA": self.saturation,
            "chunk": self.chunk,
            "block": self.block,
            "t1_s": self.horizon,
            "solver": dataclasses.asdict(self.solver),
            "w0": self.w0,
            "gains": self.gains,
            "end_stops": self.end_stops,
        }

    def nominal_plant(self) -> Plant:
        """The nominal plant the samples' factors multiply (with or without end stops)."""
        return Plant() if self.end_stops else Plant(stops=None)


def _label(c) -> str:
    from .._control._controller import AbstractController

    if isinstance(c, str):
        return c
    if isinstance(c, tuple) and len(c) == 2 and isinstance(c[0], str):
        label, c = c
    else:
        label = type(c).__name__.lower()
    if not isinstance(c, AbstractController):
        raise EhaarmError(
            f"a sweep's controller must be a name, an AbstractController or a (label, "
            f"controller) pair, got {type(c).__name__}"
        )
    if not label or "/" in label or label.startswith("."):
        raise EhaarmError(f"controller label {label!r} cannot name a file")
    return label


def controller_digest(controller) -> str:
    """A digest of a controller's structure (its classes and static fields) and of every
    array it holds: two controllers with equal digests compute the same rollouts."""
    import hashlib

    leaves, treedef = jax.tree_util.tree_flatten(controller)
    h = hashlib.sha256(str(treedef).encode())
    for x in leaves:
        if eqx.is_array_like(x):
            a = np.asarray(x)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
        else:
            h.update(repr(x).encode())
    return h.hexdigest()


def _controller_record(c):
    """How sweep.json records a controller: a built-in's name, or a user's instance by its
    label, class and digest."""
    if isinstance(c, str):
        return c
    ctrl = c[1] if isinstance(c, tuple) else c
    cls = type(ctrl)
    return {
        "label": _label(c),
        "type": f"{cls.__module__}.{cls.__qualname__}",
        "digest": controller_digest(ctrl),
    }


# ----------------------------------------------------------------------------- batches
def pad_rows(factors: np.ndarray, m: int) -> np.ndarray:
    """factors padded to m rows by repeating the last one (the padding's results are
    dropped)."""
    n = factors.shape[0]
    return np.concatenate([factors, np.repeat(factors[-1:], m - n, axis=0)]) if m > n else factors


def make_runner(cfg: "SweepConfig", name: str, devices=None, workers: int = 0):
    """The block runner of one controller, as a context manager: ``workers`` pinned worker
    processes (:class:`ehaarm._studies._workers.ProcessRunner`) or, with 0, :class:`BatchRunner` on
    ``devices`` in this process."""
    if workers > 0:
        from ._workers import ProcessRunner

        return ProcessRunner(cfg, name, workers)
    return BatchRunner(cfg, name, devices)


@functools.cache
def _host_has_avx512() -> bool:
    """Whether this host's CPU has AVX-512F (Linux: the flags in /proc/cpuinfo; elsewhere
    False)."""
    try:
        with open("/proc/cpuinfo") as f:
            return any(ln.startswith("flags") and " avx512f" in ln for ln in f)
    except OSError:
        return False


def _options(device) -> dict:
    """XLA options of the block program, on a CPU:

    - no YNNPACK library fusions: they took the RBF features' small products and reductions
      (68 x 8 by 8 x 128) out of XLA's own fused loops, and one core ran the ANNC's stage at
      849 ns per sample with them against 675 ns without;
    - on a CPU with AVX-512, LLVM's preferred vector width at 512 bits instead of XLA's
      default of 256 (kept low for CPUs that slow their clock on 512-bit code): one pinned
      core ran the stage per sample in 478 against 592 ns (ANNC, results bitwise
      unchanged) and 96 against 104 ns (TBC), measured on an AMD EPYC with AVX-512.
    """
    if device.platform != "cpu":
        return {}
    options = {"xla_cpu_experimental_ynn_fusion_type": ""}
    if _host_has_avx512():
        options["xla_cpu_prefer_vector_width"] = 512
    return options


class BatchRunner:
    """The jitted, vmapped, sharded closed loop of one controller: factors -> metrics.

    A chunk is cut into groups of block x devices samples (the last group padded by
    repeating its last row). Each group is laid out over the local devices with
    ``NamedSharding(Mesh(local devices, ("batch",)), P("batch"))``, one block of exactly
    ``cfg.block`` samples per device, and every device runs the same single-device program
    (a vmapped block, compiled once per device) on its own shard; dispatch is asynchronous,
    so the devices run side by side. Every sample is therefore computed by the same program
    whatever the chunk size or the number of devices, and the results are bitwise identical
    (a test checks both). A partitioned ``shard_map`` program was tried and gave float32
    reductions (RMS error, integral of u^2) that differed in the last bit from the
    one-device program: XLA optimises the partitioned module differently."""

    def __init__(self, cfg: SweepConfig, controller_name: str, devices=None):
        from .._simulate._scenarios import check_initial_state

        self.cfg = cfg
        self.name = controller_name
        self.devices = list(jax.local_devices() if devices is None else devices)
        self.dtype = jnp.dtype(cfg.solver.dtype)
        sc = cfg.scenario_obj
        ctrl = cfg.controller(controller_name)
        check_initial_state(ctrl.ppc, sc.demand(), sc.q0())
        self._x64 = cfg.solver.dtype == "float64"
        # The controller, demand, initial state and saturation are compile-time constants
        # of the block program, not arguments: XLA then folds the gains, the envelope and
        # the nominal model into the loop (TBC: 1.3x faster per step than with them as
        # arguments, measured on one core; ANNC: no change).
        with jax.enable_x64(self._x64):
            ctrl = _cast(ctrl, self.dtype)
            demand = _cast(sc.demand(), self.dtype)
            q0 = _cast(sc.q0(), self.dtype)
            umax = jnp.asarray(cfg.saturation, self.dtype)
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        self.mesh = Mesh(np.array(self.devices), ("batch",))
        self.sharding = NamedSharding(self.mesh, PartitionSpec("batch"))
        self._compiled = {}
        names, t1, solver, nominal = cfg.vary.names, cfg.horizon, cfg.solver, cfg.nominal_plant()

        def one(f):
            m, status, t_stop = fast_rollout(
                perturbed_plant(names, f, nominal), ctrl, demand, q0, umax, t1, solver
            )
            return {**{k: getattr(m, k) for k in METRIC_FIELDS}, "status": status, "t_stop": t_stop}

        self._block = jax.vmap(one)

    @property
    def where(self) -> str:
        return f"{len(self.devices)} device(s)"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    @property
    def group_size(self) -> int:
        """Samples per dispatch: block x local devices."""
        return len(self.devices) * self.cfg.block

    def padded(self, n: int) -> int:
        """Samples computed for a chunk of n (n rounded up to whole groups)."""
        g = self.group_size
        return -(-n // g) * g

    def compile(self) -> float:
        """Compile the block program for every device (in parallel threads); returns the
        wall time [s], 0 if already compiled. One program serves every chunk size."""
        if self._compiled:
            return 0.0
        from concurrent.futures import ThreadPoolExecutor

        t0 = time.perf_counter()

        def build(d):
            with jax.enable_x64(self._x64):
                spec = jax.ShapeDtypeStruct(
                    (self.cfg.block, len(self.cfg.vary.names)),
                    self.dtype,
                    sharding=jax.sharding.SingleDeviceSharding(d),
                )
                return jax.jit(self._block).lower(spec).compile(compiler_options=_options(d))

        with ThreadPoolExecutor(max_workers=len(self.devices)) as pool:
            self._compiled = dict(zip(self.devices, pool.map(build, self.devices)))
        return time.perf_counter() - t0

    def __call__(self, factors: np.ndarray) -> dict:
        n = factors.shape[0]
        m, g = self.padded(n), self.group_size
        self.compile()
        pad = pad_rows(factors, m)
        outs = []
        with jax.enable_x64(self._x64):
            for i in range(0, m, g):
                x = jax.device_put(np.asarray(pad[i : i + g], self.dtype), self.sharding)
                shards = sorted(x.addressable_shards, key=lambda s: s.index[0].start or 0)
                outs += [self._compiled[s.device](s.data) for s in shards]
            outs = jax.device_get(outs)
        return {k: np.concatenate([np.asarray(o[k]) for o in outs])[:n] for k in outs[0]}


# ----------------------------------------------------------------------------- files
def _chunk_path(out: Path, ctrl: str, k: int) -> Path:
    return out / "chunks" / f"{ctrl}_{k:06d}.npz"


def _read_chunk(path: Path, cfg: SweepConfig, k: int) -> dict | None:
    """A finished chunk's arrays, or None if the file is missing or not this chunk's."""
    from .._io import load_npz

    if not path.is_file():
        return None
    try:
        arrays, meta = load_npz(path, "sweep chunk")
    except EhaarmError:
        return None
    if meta.get("chunk") != k or not np.array_equal(arrays.get("index"), cfg.chunk_indices(k)):
        return None
    return arrays


class _Progress:
    """A progress bar over chunks on stderr, with rate and ETA (no dependency)."""

    def __init__(self, total_chunks: int, total_samples: int, label: str, stream=None):
        self.total, self.samples, self.label = total_chunks, total_samples, label
        self.stream = sys.stderr if stream is None else stream
        self.done = self.done_samples = 0
        self.t0 = time.perf_counter()
        self.tty = getattr(self.stream, "isatty", lambda: False)()

    def update(self, chunks: int, samples: int, skipped: bool = False):
        self.done += chunks
        if not skipped:
            self.done_samples += samples
        else:
            self.samples -= samples
        el = time.perf_counter() - self.t0
        rate = self.done_samples / el if el > 0 else 0.0
        left = max(self.samples - self.done_samples, 0)
        eta = left / rate if rate > 0 else float("nan")
        width = 24
        fill = int(width * self.done / max(self.total, 1))
        line = (
            f"{self.label} [{'#' * fill}{'-' * (width - fill)}] {self.done}/{self.total} chunks, "
            f"{rate:.1f} rollouts/s, ETA {_fmt_s(eta)}"
        )
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        if self.tty and self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "--"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def owned_chunks(n_chunks: int, process_index: int, process_count: int) -> list[int]:
    """Chunks of one process: k % process_count == process_index."""
    return [k for k in range(n_chunks) if k % process_count == process_index]


def run_sweep(
    cfg: SweepConfig,
    out,
    *,
    resume: bool = False,
    process_index: int = 0,
    process_count: int = 1,
    progress: bool = True,
    wait_s: float = 24 * 3600.0,
    devices=None,
    workers: int = 0,
    log=None,
) -> dict | None:
    """Run (or resume) a sweep into folder ``out``; returns the summary (process 0) or None.

    Each chunk of each controller is computed as one sharded batch and written atomically to
    its own file; with ``resume`` finished chunks are skipped. Memory is bounded by the chunk
    size: a chunk's metrics go to disk before the next chunk starts. With ``workers`` > 0
    the blocks run in that many pinned worker processes (see :mod:`ehaarm._studies._workers`)
    instead of on ``devices``."""
    from .._io import atomic_write_text

    log = (lambda msg: print(msg, file=sys.stderr)) if log is None else log
    out = Path(out)
    for name in cfg.labels:  # bad W(0) or gains: refuse before anything is written
        cfg.controller(name)
    settings = cfg.to_dict()
    spath = out / "sweep.json"
    if spath.is_file():
        try:
            old = json.loads(spath.read_text())
        except json.JSONDecodeError:
            old = None
        same = old is not None and old.get("settings") == json.loads(json.dumps(settings))
        # Processes > 0 of a multi-process sweep find the settings file that process 0 of
        # the same run has just written: same settings are expected there, not a refusal.
        if not resume and not (process_index > 0 and same):
            raise EhaarmError(
                f"{str(out)!r} already holds a sweep; pass --resume to continue it "
                "or choose another --out"
            )
        if old is not None and not same:
            raise EhaarmError(
                f"{'--resume: ' if resume else ''}the settings differ from those of the sweep "
                f"in {str(out)!r} (same scenario, controllers, samples, seed, ranges, chunk, "
                "t1, solver, end stops, W(0) and gains needed)"
            )
    elif process_index == 0:
        doc = {"schema_version": FORMAT_VERSIONS["sweep chunk"], "settings": settings}
        atomic_write_text(spath, json.dumps(doc, indent=2))
    mine = owned_chunks(cfg.n_chunks, process_index, process_count)
    for name in cfg.labels:
        _run_controller(cfg, name, out, mine, resume, progress, devices, workers, log)
    if process_index != 0:
        log(f"process {process_index}: my chunks are done; process 0 writes the summary")
        return None
    _wait_for_chunks(cfg, out, wait_s, log)
    results = load_results(out, cfg)
    summary = summarize(results, cfg.vary.names)
    write_outputs(out, cfg, results, summary)
    return summary


def _run_controller(cfg, name, out, mine, resume, progress, devices, workers, log):
    """The chunks ``mine`` of one controller; the runner is made at the first chunk to
    compute and closed at the end."""
    from .._io import save_npz

    bar = (
        _Progress(len(mine), sum(len(cfg.chunk_indices(k)) for k in mine), name)
        if progress
        else None
    )
    with contextlib.ExitStack() as stack:
        runner = None
        for k in mine:
            path = _chunk_path(out, name, k)
            idx = cfg.chunk_indices(k)
            if resume and _read_chunk(path, cfg, k) is not None:
                if bar:
                    bar.update(1, len(idx), skipped=True)
                continue
            if runner is None:
                runner = stack.enter_context(make_runner(cfg, name, devices, workers))
                tc = runner.compile()
                log(f"{name}: compiled in {tc:.1f} s on {runner.where}")
            factors = sample_factors(cfg.vary, cfg.seed, idx)
            res = runner(factors)
            save_npz(
                path,
                {"index": idx, "factors": factors, **res},
                {"chunk": k, "controller": name},
                "sweep chunk",
            )
            if bar:
                bar.update(1, len(idx))


def _wait_for_chunks(cfg: SweepConfig, out: Path, wait_s: float, log) -> None:
    t0 = time.perf_counter()
    told = False
    while True:
        missing = [
            (c, k)
            for c in cfg.labels
            for k in range(cfg.n_chunks)
            if _read_chunk(_chunk_path(out, c, k), cfg, k) is None
        ]
        if not missing:
            return
        if time.perf_counter() - t0 > wait_s:
            raise EhaarmError(
                f"{len(missing)} chunk files are missing in {str(out)!r} "
                f"(first: {missing[0][0]} chunk {missing[0][1]}); rerun with --resume"
            )
        if not told:
            log(f"waiting for {len(missing)} chunk files from the other processes")
            told = True
        time.sleep(2.0)


def load_results(out, cfg: SweepConfig) -> dict:
    """{controller: {field: array over all samples in index order}} from the chunk files;
    refuses gaps and duplicates."""
    out = Path(out)
    results = {}
    for name in cfg.labels:
        parts = []
        for k in range(cfg.n_chunks):
            a = _read_chunk(_chunk_path(out, name, k), cfg, k)
            if a is None:
                raise EhaarmError(
                    f"chunk {k} of {name} is missing or damaged in {str(out)!r}; rerun with --resume"
                )
            parts.append(a)
        merged = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        if not np.array_equal(merged["index"], np.arange(cfg.samples)):
            raise EhaarmError(f"{name}: sample indices are not exactly 0..{cfg.samples - 1}")
        results[name] = merged
    return results


# ----------------------------------------------------------------------------- summary
# (label, function of the results dict -> per-sample scalar, unit)
SUMMARY_METRICS = (
    ("steady |e1|", lambda r: r["steady_max_e"][:, 0], "deg"),
    ("steady |e2|", lambda r: r["steady_max_e"][:, 1], "deg"),
    ("rms e1", lambda r: r["rms_e"][:, 0], "deg"),
    ("rms e2", lambda r: r["rms_e"][:, 1], "deg"),
    ("peak |u1|", lambda r: r["peak_u"][:, 0], "mA"),
    ("peak |u2|", lambda r: r["peak_u"][:, 1], "mA"),
    ("sat frac", lambda r: r["sat_frac"], "-"),
    ("int u1^2", lambda r: r["u2_int"][:, 0], "mA^2 s"),
    ("int u2^2", lambda r: r["u2_int"][:, 1], "mA^2 s"),
    ("min margin", lambda r: r["min_margin"], "-"),
    ("on stop 1", lambda r: r["t_contact"][:, 0], "s"),
    ("on stop 2", lambda r: r["t_contact"][:, 1], "s"),
)


def summarize(results: dict, names) -> dict:
    """Per controller: status counts; median and 95th percentile of each metric over the
    samples that ran to the end (status ok) only; envelope-held rate and saturation rate over
    the samples that did not fail (ok or envelope violated); and, per metric, the varied
    parameter with the largest |Spearman rank correlation|."""
    from scipy.stats import spearmanr

    summary = {}
    for ctrl, r in results.items():
        st = r["status"]
        ok = st == OK
        failed = (st != OK) & (st != ENVELOPE)
        judged = ~failed
        held = ok & r["envelope_held"].astype(bool)
        # a run that left the envelope (usually on the rail) still counts as saturated
        sat = judged & (r["sat_frac"] > 0)
        entry = {
            "samples": int(st.size),
            "status": {STATUS_NAMES[c]: int(np.sum(st == c)) for c in STATUS_NAMES},
            "failures": int(np.sum(failed)),
            "envelope_held_rate": float(np.sum(held) / max(np.sum(judged), 1)),
            "saturation_rate": float(np.sum(sat) / max(np.sum(judged), 1)),
            "metrics": {},
        }
        for label, fn, unit in SUMMARY_METRICS:
            v = np.asarray(fn(r), float)[ok]
            v = v[np.isfinite(v)]
            d = {
                "unit": unit,
                "n": int(v.size),
                "median": float(np.median(v)) if v.size else float("nan"),
                "p95": float(np.percentile(v, 95)) if v.size else float("nan"),
            }
            if v.size >= 3:
                x = r["factors"][ok][np.isfinite(np.asarray(fn(r), float)[ok])]
                rho = []
                for j in range(x.shape[1]):
                    if np.ptp(x[:, j]) == 0 or np.ptp(v) == 0:
                        rho.append(0.0)
                    else:
                        rho.append(float(spearmanr(x[:, j], v).statistic))
                j = int(np.argmax(np.abs(rho)))
                d["driver"] = names[j]
                d["driver_rank_corr"] = rho[j]
            entry["metrics"][label] = d
        summary[ctrl] = entry
    return summary


def format_summary(summary: dict) -> str:
    lines = []
    for ctrl, e in summary.items():
        st = e["status"]
        lines.append(
            f"{ctrl.upper()}: {e['samples']} samples; ok {st['ok']}, envelope violated "
            f"{st['PPC envelope violated']}, failures {e['failures']} (non-finite "
            f"{st['non-finite state']}, solver {st['solver failure']}); envelope held "
            f"{100 * e['envelope_held_rate']:.1f} %, saturated {100 * e['saturation_rate']:.1f} %"
        )
        lines.append(
            f"  {'metric (ok samples)':22s} {'median':>10s} {'p95':>10s}  driver (rank corr.)"
        )
        for label, d in e["metrics"].items():
            drv = f"{d['driver']} ({d['driver_rank_corr']:+.2f})" if "driver" in d else ""
            lines.append(
                f"  {label + ' [' + d['unit'] + ']':22s} {d['median']:10.4g} {d['p95']:10.4g}  {drv}"
            )
    return "\n".join(lines)


def _metric_panels():
    """A figure with one panel per summary metric, five to a row."""
    from .._plots import _plt

    n, cols = len(SUMMARY_METRICS), 5
    rows = -(-n // cols)
    return _plt().subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), constrained_layout=True)


def plot_distributions(results: dict):
    """Histograms of each summary metric per controller (ok samples only)."""
    fig, axes = _metric_panels()
    for ax, (label, fn, unit) in zip(np.ravel(axes), SUMMARY_METRICS):
        for ctrl, r in results.items():
            v = np.asarray(fn(r), float)[r["status"] == OK]
            v = v[np.isfinite(v)]
            if v.size:
                ax.hist(v, bins=min(30, max(5, v.size // 4)), histtype="step", label=ctrl.upper())
        ax.set_xlabel(f"{label} [{unit}]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle("metric distributions (samples that ran to the end)")
    return fig


def plot_drivers(results: dict, summary: dict, names):
    """Each metric against the varied parameter with the largest |rank correlation| (per
    metric, taken from the first controller that has one)."""
    fig, axes = _metric_panels()
    for ax, (label, fn, unit) in zip(np.ravel(axes), SUMMARY_METRICS):
        driver = next(
            (
                summary[c]["metrics"][label].get("driver")
                for c in summary
                if "driver" in summary[c]["metrics"][label]
            ),
            None,
        )
        if driver is None:
            ax.set_axis_off()
            continue
        j = list(names).index(driver)
        for ctrl, r in results.items():
            ok = r["status"] == OK
            ax.plot(
                r["factors"][ok, j], np.asarray(fn(r), float)[ok], ".", ms=3, label=ctrl.upper()
            )
            bad = ~ok
            if np.any(bad):
                ax.plot(r["factors"][bad, j], np.zeros(np.sum(bad)), "x", ms=4, color="r")
        ax.set_xlabel(f"{driver} factor")
        ax.set_ylabel(f"{label} [{unit}]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle("each metric against the parameter that matters most (x: stopped samples)")
    return fig


def write_outputs(out, cfg: SweepConfig, results: dict, summary: dict) -> None:
    from .._io import atomic_write_text, save_npz
    from .._plots import save_figure

    out = Path(out)
    for ctrl, r in results.items():
        save_npz(
            out / f"results_{ctrl}.npz",
            {**r, "names": np.asarray(cfg.vary.names)},
            {"controller": ctrl, "settings": cfg.to_dict()},
            "sweep results",
        )
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    atomic_write_text(out / "summary.txt", format_summary(summary) + "\n")
    save_figure(plot_distributions(results), out / "dist.png")
    save_figure(plot_drivers(results, summary, cfg.vary.names), out / "drivers.png")


def init_distributed(coordinator: str | None, num_processes: int | None, process_id: int | None):
    """(process_index, process_count). With a coordinator, through jax.distributed
    (``auto``: let JAX detect the cluster); without one, an explicit manual slice."""
    if coordinator:
        if coordinator == "auto":
            jax.distributed.initialize()
        else:
            jax.distributed.initialize(
                coordinator_address=coordinator, num_processes=num_processes, process_id=process_id
            )
        return jax.process_index(), jax.process_count()
    count = 1 if num_processes is None else num_processes
    index = 0 if process_id is None else process_id
    if count < 1 or not 0 <= index < count:
        raise EhaarmError(f"--process-id must be in [0, --num-processes), got {index} of {count}")
    return index, count
