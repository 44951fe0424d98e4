"""Gain tuning through the closed loop: Adam on the gradient, or CMA-ES, on a
parametrisation of the gains that keeps them admissible by construction, over a batch of
perturbed plants:

- every gain but the envelope's rho's (C1, C2, C3 of (18), (21)/(30), (24), lambda of
  Definition 2, Gamma, eta of (29), the PID gains kp, ki, kd, and any gain a user's
  controller names in its ``gain_table``) is optimised as a log-gain: g = exp(theta) > 0.
- rho(0), rho(inf) of Definition 2 must satisfy 0 < rho_inf < rho0 <= 1 (the check in
  ``PPC.check``). They are optimised through sigmoids: rho0 = rho_inf_lo + (1 - rho_inf_lo)
  sigmoid(theta) when only rho0 is tuned (rho_inf_lo: the fixed rho_inf), rho_inf = rho0
  sigmoid(theta) when only rho_inf is tuned, and when both are, rho0 = sigmoid(theta0),
  rho_inf = rho0 sigmoid(theta1). Clipping would leave a zero gradient on the bound; the
  sigmoid never reaches it. Tuning the rho's changes the prescribed envelope itself (the spec
  that the barrier term measures), so they are not in the default set.

Two engines run the rollouts: "fast" (default), the sweep's fixed-step loop (ck45 at 1/1200
s, float64, continuous or sampled control), and "adaptive", diffrax as in ``simulate``.
Two methods search: "adam" (optax) on the gradient of the objective, and "cmaes" (evosax's
CMA-ES), which ranks candidates by forward rollouts only and so also works from a start
whose rollouts all run away (the paper's C3 = 2000 under the bench's 5 ms hold), where the
gradient has nothing to work with.

The cost of one rollout (all integrals by the rectangle rule on the save grid, divided by the
horizon t1, so the loss is a time average in deg^2):

    L = (1/t1) [ int_{t >= error_from} |e|^2 dt                      (e in deg)
               + w_u   int |u|^2 dt                                  (u applied, mA)
               + w_sat int sum_i relu(|u_cmd,i| - umax)^2 dt         (mA)
               + w_env int (relu(delta - m) / delta)^2 dt ]          (m: envelope margin)

plus, for the backstepping laws under sampled control, a term of the gains alone:

    + w_stab sum_i ln(max(1, |1 - C3_i (1 - exp(-b0 T)) / b0|))

the e-folds by which one period of zero-order hold at least grows the pressure error z3
when the nominal sampled pressure loop is unstable (``Backstepping.sampled_pressure_factor``),
0 when it contracts. It gives a direction from a start whose rollouts all run away, where
the per-plant terms have none (their gradients are dropped), and in CMA-ES's ranking it
works as a constraint: a candidate with an unstable pressure loop ranks behind every one
with a stable loop, whatever its rollouts did.

with m the distance of e to the PPC envelope as a fraction of its half-width
(:func:`ehaarm.envelope_margin`, as :class:`ehaarm.Signals` holds it); the last term is a smooth (C^1) barrier that starts
at m = delta and keeps growing outside the envelope (m < 0), where a log barrier would be
undefined. Rollouts run with ``stop_on_violation=False``: an early stop is a discontinuity
in t1 that gradients cannot see, so the barrier carries that information instead.

Gradients: on the fast engine, forward mode (``jacfwd``: one tangent per scalar gain,
through the batch-last forward program) for up to ``FORWARD_MAX_PARAMS`` scalar gains, else
reverse mode through the fixed-step loop in its checkpointed form (one scan over the save
intervals, each interval's stages rematerialised in the backward pass), per sample under
plain ``vmap`` (:func:`gradient_mode`); on the adaptive engine, reverse mode through diffrax
with ``RecursiveCheckpointAdjoint``. All give the exact gradient of the discretised solve
(discretise-then-optimise), which is what a finite difference of the same code measures. The continuous adjoint (BacksolveAdjoint) would only approximate it, and a
backward solve of this stiff loop (C3 = 2000 1/s, friction tanh) is itself fragile.

Bookkeeping: every loss the tuner reports or compares comes from one program
(:func:`batch_loss`), on the training plants and on disjoint validation plants; the best
step is the one with the lowest validation objective, the start included.

Plant batches are drawn by the sweep's sampler (:func:`draw_plants`): independent uniform
factors in [lo, hi] on the named parameters, per-sample keys ``fold_in(PRNGKey(seed), i)``,
so sample i does not depend on the batch size and equals the sweep's sample i of the same
seed and ranges.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import ArrayLike, Float

from ..._compute import WorkerPool
from ..._control._gains import gain_table, set_gains
from ..._errors import EhaarmError
from ..._model import Plant
from ..._simulate import (
    FastSolver,
    SolverOptions,
    check_delay_horizon,
    check_pade_step,
    delay_periods,
    fast_signals,
    metrics,
    signals,
    simulate,
    whole_steps,
)
from ..._units import DEG
from .._robustness._sampling import (
    DEFAULT_RANGE,
    DEFAULT_VARY,
    VarySpec,
    perturbed_plant,
    sample_factors,
)
from .._robustness._stats import clopper_pearson

# The sweep's default uncertain parameters and factor range.
DEFAULT_PERTURB = DEFAULT_VARY
RHO_GAINS = ("rho0", "rho_inf")
# Caps of the per-time cost terms (see rollout_cost): the PPC bound k [deg], and a current
# excess [mA] five times the bench's saturation.
E_CAP_DEG = 100.0
U_CAP_MA = 100.0
# A rollout whose margin went below this (the error beyond the envelope by this many
# half-widths) has run away: its cost counts, its gradient (through a clamped law, often
# astronomically large) does not.
DIVERGED_MARGIN = -1.0
ENGINES = ("fast", "adaptive")
METHODS = ("adam", "cmaes")
DEFAULT_TUNE = {
    "pid": ("kp", "ki", "kd"),
    "tbc": ("C1", "C2", "C3"),
    "annc": ("C1", "C2", "C3", "Gamma"),
}


# ----------------------------------------------------------------------------- loss
@dataclasses.dataclass(frozen=True)
class LossWeights:
    """Weights of the tuning cost (module docstring).

    Attributes:
        w_u: weight of the integral of u^2 [deg^2/mA^2]: 1e-3 makes a steady 10 mA on both
            joints cost as much as a 0.45 deg RMS error.
        w_sat: weight of the squared excess of the commanded current over umax
            [deg^2/mA^2]; ignored when umax is infinite.
        w_env: weight of the envelope barrier [deg^2]: the cost per second of sitting on
            the envelope (m = 0), relative to 1 deg^2 of squared error.
        delta: margin [-] (fraction of the envelope's half-width) below which the barrier
            acts; in (0, 1].
        error_from: start of the error integral [s]; 0 counts the initial transient.
        w_stab: weight of the sampled pressure loop's instability [deg^2 per e-fold of
            growth per period]: 1e4 makes one e-fold cost about as much as a rollout that
            runs away on the rails (1e4-2e4 deg^2).
    """

    w_u: float = 1e-3
    w_sat: float = 1.0
    w_env: float = 100.0
    delta: float = 0.2
    error_from: float = 0.0
    w_stab: float = 1e4

    def check(self) -> "LossWeights":
        for k in ("w_u", "w_sat", "w_env", "w_stab"):
            v = getattr(self, k)
            if not (v >= 0 and math.isfinite(v)):
                raise EhaarmError(f"loss weight {k} must be a finite number >= 0, got {v}")
        if not (0 < self.delta <= 1):
            raise EhaarmError(f"envelope margin delta must be in (0, 1], got {self.delta}")
        if not (self.error_from >= 0 and math.isfinite(self.error_from)):
            raise EhaarmError(f"error_from must be >= 0 s, got {self.error_from}")
        return self


def rollout_cost(rollout, sig, controller, weights: LossWeights, umax) -> dict:
    """The four terms of the cost of one rollout (time averages, deg^2), and their sum."""
    ts = rollout.ts
    dt = ts[1] - ts[0]
    t1 = ts[-1] - ts[0]
    valid = rollout.valid
    w = jnp.where(valid, dt, 0.0)
    # Caps keep the cost of a rollout that ran away (left the envelope, where the law's
    # transform is clamped) large but finite; inside the caps the cost is the plain one.
    e_deg = jnp.clip(sig.e / DEG, -E_CAP_DEG, E_CAP_DEG)
    err = jnp.sum(jnp.where(ts >= weights.error_from, w, 0.0) * jnp.sum(e_deg**2, axis=1))
    energy = jnp.sum(w * jnp.sum(sig.u**2, axis=1))
    umax = jnp.asarray(umax, dtype=ts.dtype)
    finite_umax = jnp.isfinite(umax)
    excess = jnp.clip(jnp.abs(sig.u_cmd) - jnp.where(finite_umax, umax, 0.0), 0.0, U_CAP_MA)
    sat = jnp.where(finite_umax, jnp.sum(w * jnp.sum(excess**2, axis=1)), 0.0)
    m = sig.margin
    m_valid = jnp.where(valid, m, jnp.inf)
    env = jnp.sum(w * (jax.nn.relu(weights.delta - jnp.maximum(m, -1.0)) / weights.delta) ** 2)
    parts = {
        "error": err / t1,
        "effort": weights.w_u * energy / t1,
        "saturation": weights.w_sat * sat / t1,
        "envelope": weights.w_env * env / t1,
    }
    parts["total"] = parts["error"] + parts["effort"] + parts["saturation"] + parts["envelope"]
    parts["min_margin"] = jnp.min(m_valid)
    return parts


def pressure_instability(controller, period) -> Float[ArrayLike, ""]:
    """sum_i ln(max(1, |rho_i|)) of the sampled pressure loop's per-period factors rho
    (``sampled_pressure_factor``): 0 when every joint's loop contracts, or for continuous
    control, or for a controller without that loop."""
    factor = getattr(controller, "sampled_pressure_factor", None)
    if period is None or factor is None:
        return jnp.zeros(())
    return jnp.sum(jnp.log(jnp.maximum(jnp.abs(factor(period)), 1.0)))


# ----------------------------------------------------------------------------- gains
class GainParam(eqx.Module):
    """The unconstrained parametrisation theta of the tuned gains (module docstring).

    ``names`` is static; ``fixed`` holds the untuned rho's that the sigmoid maps need."""

    names: tuple[str, ...] = eqx.field(static=True)
    fixed_rho0: Float[ArrayLike, "2"]
    fixed_rho_inf: Float[ArrayLike, "2"]

    def to_gains(self, theta: dict) -> dict:
        g = {k: jnp.exp(theta[k]) for k in self.names if k not in RHO_GAINS}
        both = "rho0" in self.names and "rho_inf" in self.names
        if both:
            g["rho0"] = jax.nn.sigmoid(theta["rho0"])
            g["rho_inf"] = g["rho0"] * jax.nn.sigmoid(theta["rho_inf"])
        elif "rho0" in self.names:
            lo = self.fixed_rho_inf
            g["rho0"] = lo + (1.0 - lo) * jax.nn.sigmoid(theta["rho0"])
        elif "rho_inf" in self.names:
            g["rho_inf"] = self.fixed_rho0 * jax.nn.sigmoid(theta["rho_inf"])
        return g

    def from_gains(self, gains: dict) -> dict:
        """theta for the given gain values (the inverse of :meth:`to_gains`)."""
        th = {
            k: jnp.log(jnp.asarray(gains[k], dtype=float)) for k in self.names if k not in RHO_GAINS
        }
        logit = lambda p: jnp.log(p) - jnp.log1p(-p)  # noqa: E731
        r0 = jnp.asarray(gains.get("rho0", self.fixed_rho0), dtype=float)
        ri = jnp.asarray(gains.get("rho_inf", self.fixed_rho_inf), dtype=float)
        if "rho0" in self.names and "rho_inf" in self.names:
            th["rho0"], th["rho_inf"] = logit(r0), logit(ri / r0)
        elif "rho0" in self.names:
            lo = self.fixed_rho_inf
            # rho0 = 1 exactly (allowed by Definition 2) maps to theta = +inf: back off
            th["rho0"] = logit(jnp.clip((r0 - lo) / (1.0 - lo), 1e-6, 1 - 1e-6))
        elif "rho_inf" in self.names:
            th["rho_inf"] = logit(ri / self.fixed_rho0)
        return th


def make_param(controller, names: Sequence[str]) -> GainParam:
    """Check the gain names against the controller and build the parametrisation."""
    table = gain_table(controller)
    names = tuple(names)
    if not names:
        raise EhaarmError("choose at least one gain to tune")
    for n in names:
        if n not in table:
            raise EhaarmError(
                f"unknown gain {n!r} for {type(controller).__name__}; choose from {', '.join(table)}"
            )
    if len(set(names)) != len(names):
        raise EhaarmError(f"gain names repeat in {','.join(names)}")
    return GainParam(
        names=names,
        fixed_rho0=jnp.asarray(controller.ppc.rho0),
        fixed_rho_inf=jnp.asarray(controller.ppc.rho_inf),
    )


def initial_theta(controller, param: GainParam) -> dict:
    cur = {k: gain_table(controller)[k](controller) for k in param.names}
    if "rho0" in cur or "rho_inf" in cur:
        r0, ri = np.asarray(controller.ppc.rho0), np.asarray(controller.ppc.rho_inf)
        if not (np.all(0 < ri) and np.all(ri < r0) and np.all(r0 <= 1)):
            raise EhaarmError("the starting gains need 0 < rho_inf < rho0 <= 1")
    return param.from_gains(cur)


def apply_theta(controller, param: GainParam, theta: dict):
    return set_gains(controller, param.to_gains(theta))


# ----------------------------------------------------------------------------- plants
def draw_plants(seed: int, n: int, names: Sequence[str], factor_range=DEFAULT_RANGE) -> np.ndarray:
    """Factors (n, len(names)) of n plants drawn like the sweep's (uniform in
    ``factor_range``, sample i from fold_in(PRNGKey(seed), i); no forced paper sample)."""
    if not (isinstance(n, int) and n >= 1):
        raise EhaarmError(f"the batch needs at least one plant, got {n}")
    lo, hi = factor_range
    if not (0 < lo <= hi and math.isfinite(hi)):
        raise EhaarmError(f"factor range needs 0 < lo <= hi, got {lo}, {hi}")
    spec = VarySpec(tuple(names), (lo,) * len(names), (hi,) * len(names), paper_sample0=False)
    return sample_factors(spec, seed, np.arange(n))


# ----------------------------------------------------------------------------- problem
class Problem(eqx.Module):
    """One tuning problem: scenario data, the base (scenario) plant, the loss weights and
    the simulation settings. Everything a rollout needs except the gains and the plant
    factors."""

    plant: Plant
    demand: Callable
    q0: Float[ArrayLike, "2"]
    umax: Float[ArrayLike, ""]
    perturb: tuple[str, ...] = eqx.field(static=True)
    weights: LossWeights = eqx.field(static=True)
    t1: float = eqx.field(static=True)
    sample_period: float | None = eqx.field(static=True)
    save_dt: float = eqx.field(static=True)
    solver: SolverOptions = eqx.field(static=True)
    # "fast": the sweep's fixed-step loop (FastSolver ck45 at 1/1200 s, float64; gradients
    # by reverse mode through its checkpointed form); "adaptive": diffrax (``solver``)
    engine: str = eqx.field(static=True, default="fast")

    def rollout(self, controller, factors, grad: bool = False):
        """(plant, Rollout, Signals) of one perturbed plant; ``grad``: the program that
        reverse mode differentiates (per-sample layout, checkpointed), else the forward one."""
        plant = perturbed_plant(self.perturb, factors, self.plant)
        if plant.sensors is not None:  # each plant its own noise (Sensors.for_plant)
            plant = dataclasses.replace(plant, sensors=plant.sensors.for_plant(factors))
        if self.engine == "fast":
            r, s = fast_signals(
                plant,
                controller,
                self.demand,
                self.q0,
                self.umax,
                self.t1,
                FastSolver(save_dt=self.save_dt, dtype="float64"),
                stop=False,
                sample_period=self.sample_period,
                layout="per-sample" if grad else "auto",
                checkpoint=grad,
            )
            return plant, r, s
        r = simulate(
            plant,
            controller,
            self.demand,
            self.q0,
            t1=self.t1,
            umax=self.umax,
            sample_period=self.sample_period,
            save_dt=self.save_dt,
            solver=self.solver,
            stop_on_violation=False,
        )
        return plant, r, signals(r, plant, controller, self.demand, self.umax)

    def cost(self, controller, factors, grad: bool = False) -> dict:
        _, r, s = self.rollout(controller, factors, grad)
        parts = rollout_cost(r, s, controller, self.weights, self.umax)
        parts["ok"] = (r.status == 0) & jnp.isfinite(parts["total"])
        return parts


def make_problem(
    scenario,
    *,
    t1=None,
    umax=None,
    sample_period="scenario",
    save_dt=0.01,
    solver: SolverOptions | None = None,
    weights: LossWeights | None = None,
    perturb: Sequence[str] = DEFAULT_PERTURB,
    end_stops: bool = True,
    engine: str = "fast",
    hydraulics=None,
    valve=None,
    delay: float | None = None,
    sensors=None,
) -> Problem:
    if engine not in ENGINES:
        raise EhaarmError(f"--engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    period = scenario.sample_period if sample_period == "scenario" else sample_period
    t1 = scenario.t1 if t1 is None else float(t1)
    if period is not None:
        save_dt = period * max(1, round(save_dt / period))
    whole_steps(t1, save_dt)
    umax = scenario.umax if umax is None else umax
    plant = scenario.plant(
        end_stops=end_stops, hydraulics=hydraulics, valve=valve, delay=delay, sensors=sensors
    )
    delay_periods(plant, period)  # sensors need sampled control, a delay whole periods
    check_delay_horizon(plant.delay, t1)
    if period is None and plant.delay > 0:  # the fixed steps must resolve the Padé state
        if engine == "fast":
            dt = FastSolver().dt
            check_pade_step(
                plant.delay, dt, f"use --delay {2 * dt:.4g} or more, or --engine adaptive"
            )
        elif solver is not None and solver.fixed:
            check_pade_step(
                plant.delay,
                solver.dt,
                f"use --fixed-dt {plant.delay / 2:.4g} or less, or adaptive steps (no --fixed-dt)",
            )
    return Problem(
        plant=plant,
        demand=scenario.demand(),
        q0=scenario.q0(),
        umax=jnp.asarray(umax, dtype=float),
        perturb=tuple(perturb),
        weights=(weights or LossWeights()).check(),
        t1=t1,
        sample_period=period,
        save_dt=float(save_dt),
        solver=solver or SolverOptions(),
        engine=engine,
    )


# ----------------------------------------------------------------------------- evaluation
@eqx.filter_jit
def _pair_costs(thetas, param, controller, problem, factors) -> dict:
    """Per-plant cost terms of K stacked parameter sets: a dict of (K, B) arrays (one
    program: the K x B rollouts side by side)."""

    def one(theta):
        ctrl = apply_theta(controller, param, theta)
        return jax.vmap(lambda f: problem.cost(ctrl, f))(factors)

    return jax.vmap(one)(thetas)


@eqx.filter_jit
def _pair_grads(theta, param, controller, problem, factors, mode: str):
    """Per-plant cost terms (B,) and their gradients in theta (leaves (B, *leaf shape)).

    ``mode`` "reverse": reverse mode per plant, through the checkpointed per-sample loop;
    "forward": one tangent per scalar of theta (``jacfwd``) through the forward program,
    batch-last layout included (its ``custom_vmap`` rule carries tangents)."""
    if mode == "reverse":

        def one(th, f):
            parts = problem.cost(apply_theta(controller, param, th), f, grad=True)
            return parts["total"], parts

        (_, parts), grads = jax.vmap(jax.value_and_grad(one, has_aux=True), in_axes=(None, 0))(
            theta, factors
        )
        return parts, grads

    def costs(th):
        ctrl = apply_theta(controller, param, th)
        parts = jax.vmap(lambda f: problem.cost(ctrl, f))(factors)
        return parts["total"], parts

    grads, parts = jax.jacfwd(costs, has_aux=True)(theta)
    return parts, grads


PLANT_BLOCK = 24  # plants per program call (measured: 88 % of the 48-wide rate)


def _run_job(job, param, controller, problem, factors):
    if job[0] == "costs":
        return _pair_costs(job[1], param, controller, problem, factors)
    return _pair_grads(job[1], param, controller, problem, factors, job[2])


class _WorkerJobs:
    """The tuning jobs in a worker process (one JAX device): numpy in, numpy out."""

    def __init__(self, param, controller, problem, devices):
        self.args = (param, controller, problem)

    def compile(self) -> float:
        return 0.0  # each job shape compiles on its first call

    def __call__(self, payload):
        job, block = payload
        return jax.device_get(_run_job(job, *self.args, jnp.asarray(block)))


class Evaluator:
    """The per-plant cost terms, and their gradients, of one tuning problem, in blocks of
    ``min(PLANT_BLOCK, n)`` plants (the last padded by repeating the last plant), dealt
    round-robin to the local devices or, with ``workers`` > 0, to that many worker
    processes, each pinned to a core with one JAX device (as the sweep's: on a CPU host
    they run faster than devices in one process, which share one thread pool). Every
    plant's result comes from the same block program whatever the device count (bitwise);
    worker processes compile it for another thread pool, which can change the last bits.
    Use it as a context manager (it closes its workers)."""

    def __init__(self, param, controller, problem, workers: int = 0):
        self.args = (param, controller, problem)
        self._pool = None
        if workers > 0:
            self._pool = WorkerPool(
                functools.partial(_WorkerJobs, param, controller, problem),
                workers,
                what="tuning",
                rerun="nothing was written; rerun the command",
            )

    @property
    def where(self) -> str:
        if self._pool is not None:
            return f"{self._pool.workers} worker process(es)"
        devices = jax.local_devices()
        return f"{len(devices)} {devices[0].platform} device(s)"

    def costs(self, thetas, factors) -> dict:
        """Cost terms of K stacked parameter sets (leading axis K of every leaf of
        ``thetas``) on each plant: a dict of (K, B) arrays."""
        return self._blocks(("costs", thetas), factors, plant_axis=1)

    def grads(self, theta, factors, mode: str):
        """(cost terms (B,), gradients with a leading B) of :func:`_pair_grads`."""
        return self._blocks(("grads", theta, mode), factors, plant_axis=0)

    def _blocks(self, job, factors, plant_axis):
        n = factors.shape[0]
        b = min(PLANT_BLOCK, n)
        k = -(-n // b)
        f = np.asarray(factors)
        f = np.concatenate([f, np.repeat(f[-1:], k * b - n, axis=0)])
        blocks = [f[i * b : (i + 1) * b] for i in range(k)]
        if self._pool is not None:
            self._pool.compile()  # the workers' "ready"
            job = jax.device_get(job)
            workers = self._pool.workers
            for i, block in enumerate(blocks):
                self._pool.send(i % workers, (job, np.ascontiguousarray(block)))
            outs = [self._pool.receive(i % workers) for i in range(k)]
        else:
            devices = jax.local_devices()
            outs = []
            for i, block in enumerate(blocks):
                dev = devices[i % len(devices)]

                def put(tree, dev=dev):
                    if len(devices) == 1:  # nothing to move: every array is already there
                        return tree
                    return jax.tree_util.tree_map(
                        lambda a: jax.device_put(a, dev) if eqx.is_array(a) else a, tree
                    )

                outs.append(_run_job(put(job), *put(self.args), put(jnp.asarray(block))))
            if k == 1:
                return outs[0]
            outs = jax.device_get(outs)

        def join(*parts):
            a = np.concatenate(parts, axis=plant_axis)
            return jnp.asarray(np.take(a, np.arange(n), axis=plant_axis))

        return jax.tree_util.tree_map(join, *outs)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def parse_objective(text: str) -> float | None:
    """``mean`` (None) or ``cvar:ALPHA`` (the mean of the worst ALPHA fraction of the
    plants' costs, ALPHA in (0, 1])."""
    if text == "mean":
        return None
    name, sep, a = text.partition(":")
    try:
        alpha = float(a) if name == "cvar" and sep else math.nan
    except ValueError:
        alpha = math.nan
    if not (0.0 < alpha <= 1.0):
        raise EhaarmError(
            f"--objective expects mean or cvar:ALPHA with ALPHA in (0, 1] (e.g. cvar:0.2), "
            f"got {text!r}"
        )
    return alpha


def _plant_weights(total, ok, cvar):
    """Each plant's weight in the objective: 1/n over the rollouts that ran (mean), or 1/k
    over the k = ceil(cvar * n) costliest of them (CVaR); failed rollouts weigh 0."""
    n_ok = jnp.maximum(jnp.sum(ok), 1)
    if cvar is None:
        return jnp.where(ok, 1.0, 0.0) / n_ok
    k = jnp.maximum(jnp.ceil(cvar * n_ok), 1)
    c = jnp.where(ok, total, -jnp.inf)
    rank = jnp.argsort(jnp.argsort(-c))  # 0 = the costliest
    return jnp.where(ok & (rank < k), 1.0 / k, 0.0)


def _reduce(parts, ok, cvar=None):
    """The objective (``total``: the mean, or the CVaR, of the plants' costs over the
    rollouts that ran), the mean of each cost term, the worst plant's cost, the smallest
    margin, and the counts of failed and run-away rollouts."""
    n_ok = jnp.maximum(jnp.sum(ok), 1)
    out = {
        k: jnp.sum(jnp.where(ok, v, 0.0)) / n_ok
        for k, v in parts.items()
        if k not in ("ok", "min_margin")
    }
    out["mean"] = out["total"]
    out["total"] = jnp.sum(
        _plant_weights(parts["total"], ok, cvar) * jnp.where(ok, parts["total"], 0.0)
    )
    out["worst"] = jnp.max(jnp.where(ok, parts["total"], -jnp.inf))
    # no rollout ran: no cost to report (not a zero one)
    none = ~jnp.any(ok)
    for k in [k for k in out if k not in ("min_margin",)]:
        out[k] = jnp.where(none, jnp.inf, out[k])
    out["min_margin"] = jnp.min(jnp.where(ok, parts["min_margin"], jnp.inf))
    out["failed"] = jnp.sum(~ok)
    out["diverged"] = jnp.sum(ok & (parts["min_margin"] < DIVERGED_MARGIN))
    return out, n_ok


@functools.partial(jax.jit, static_argnames="cvar")
def _objectives(parts, cvar=None) -> dict:
    """:func:`_reduce` of each of K parameter sets' per-plant terms ((K, B) arrays)."""
    return jax.vmap(lambda p: _reduce(p, p["ok"], cvar)[0])(parts)


def batch_losses(thetas, param, controller, problem, factors, cvar=None, evaluator=None):
    """The objective of each of K stacked parameter sets over the batch (failed rollouts
    excluded and counted): dict of (K,) arrays. With :func:`batch_loss` (K = 1), the one
    evaluation program behind every loss the tuner reports or compares. ``evaluator``: an
    :class:`Evaluator` of the same problem (default: one on the local devices)."""
    ev = evaluator or Evaluator(param, controller, problem)
    out = _objectives(ev.costs(thetas, factors), cvar)
    stab = jax.vmap(lambda th: _stability_term(th, param, controller, problem))(thetas)
    return {**out, "stability": stab, "total": out["total"] + stab}


def _stability_term(theta, param, controller, problem):
    """w_stab times :func:`pressure_instability` of the gains theta."""
    ctrl = apply_theta(controller, param, theta)
    return problem.weights.w_stab * pressure_instability(ctrl, problem.sample_period)


def batch_loss(theta, param, controller, problem, factors, cvar=None, evaluator=None) -> dict:
    """The objective of one parameter set over the batch: :func:`batch_losses` of it."""
    one = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[None], theta)
    out = batch_losses(one, param, controller, problem, factors, cvar, evaluator)
    return {k: v[0] for k, v in out.items()}


GRADIENT_MODES = ("auto", "reverse", "forward")
FORWARD_MAX_PARAMS = 8  # "auto": forward mode up to this many scalar parameters


def gradient_mode(theta, mode: str = "auto", engine: str = "fast") -> str:
    """The differentiation mode for ``theta``: on the fast engine forward (one tangent per
    scalar parameter) for a handful of gains, reverse beyond ``FORWARD_MAX_PARAMS`` of them;
    on the adaptive engine reverse (diffrax's checkpointed adjoint has no forward mode)."""
    if mode not in GRADIENT_MODES:
        raise EhaarmError(f"--gradient must be one of {', '.join(GRADIENT_MODES)}, got {mode!r}")
    if engine != "fast":
        if mode == "forward":
            raise EhaarmError(
                "--gradient forward needs --engine fast (the adaptive engine differentiates "
                "in reverse mode only)"
            )
        return "reverse"
    if mode != "auto":
        return mode
    size = sum(int(np.size(a)) for a in jax.tree_util.tree_leaves(theta))
    return "forward" if size <= FORWARD_MAX_PARAMS else "reverse"


def batch_value_and_grad(
    theta, param, controller, problem, factors, cvar=None, mode="auto", evaluator=None
):
    """The objective (as :func:`batch_loss`, from the differentiated program) and its
    gradient in theta (``mode``: see :func:`gradient_mode`; forward and reverse give the
    same gradient up to rounding).

    Per-plant gradients, so that a rollout that failed or ran away (margin below
    ``DIVERGED_MARGIN``), whose gradient is NaN or meaningless, is dropped (its cost is
    held constant) instead of poisoning the mean. The plants are split over the local
    devices."""
    mode = gradient_mode(theta, mode, problem.engine)
    ev = evaluator or Evaluator(param, controller, problem)
    out, grad = _combine_grads(*ev.grads(theta, factors, mode), cvar)
    stab, sgrad = jax.value_and_grad(_stability_term)(theta, param, controller, problem)
    out = {**out, "stability": stab, "total": out["total"] + stab}
    return out, jax.tree_util.tree_map(jnp.add, grad, sgrad)


@functools.partial(jax.jit, static_argnames="cvar")
def _combine_grads(parts, grads, cvar=None):
    mean, n_ok = _reduce(parts, parts["ok"], cvar)
    wts = _plant_weights(parts["total"], parts["ok"], cvar)
    gfinite = jnp.all(
        jnp.stack(
            [
                jnp.all(jnp.isfinite(g.reshape(g.shape[0], -1)), axis=1)
                for g in jax.tree_util.tree_leaves(grads)
            ]
        ),
        axis=0,
    )
    use = parts["ok"] & gfinite & (parts["min_margin"] >= DIVERGED_MARGIN)

    def gmean(a):
        w = jnp.where(use, wts, 0.0).reshape((-1,) + (1,) * (a.ndim - 1))
        return jnp.sum(jnp.where(w > 0, a, 0.0) * w, axis=0)

    return mean, jax.tree_util.tree_map(gmean, grads)


# ----------------------------------------------------------------------------- tuning
@dataclasses.dataclass
class TuneResult:
    gains: dict  # the chosen gains (the best step on the validation plants), plain values
    start_gains: dict
    history: list  # per step: {"step", "loss" (training), "val_loss", parts..., "wall_s"}
    loss_before: float  # validation objective of the start
    loss_after: float  # validation objective of the chosen gains
    best_step: int
    method: str = "adam"
    best_theta: dict | None = None  # the chosen step's parameters (log-gains)


def tune(
    controller,
    problem: Problem,
    names: Sequence[str],
    *,
    batch: int = 8,
    steps: int = 20,
    seed: int = 1,
    learning_rate: float = 0.05,
    factor_range=DEFAULT_RANGE,
    progress: Callable[[str], None] | None = None,
    method: str = "adam",
    val_batch: int | None = None,
    objective: float | None = None,
    population: int | None = None,
    sigma: float = 1.0,
    time_limit_s: float | None = None,
    gradient: str = "auto",
    workers: int = 0,
) -> TuneResult:
    """Tune the gains ``names`` of ``controller`` on ``batch`` training plants.

    ``method``: "adam" (optax, on the gradient of the objective: reverse mode through the
    closed loop) or "cmaes" (evosax's CMA-ES on the same log-gains, ``population``
    candidates per generation, initial step ``sigma`` in log-gain units, forward rollouts
    only). ``objective``: None for the mean of the plants' costs, or ALPHA for their CVaR.
    ``time_limit_s``: stop after the step during which the wall time since the start
    passed it (fewer than ``steps`` steps then; the history says how many ran).
    ``gradient``: Adam's differentiation mode (:func:`gradient_mode`). The rollouts of
    every evaluation run in blocks on the local devices or, with ``workers`` > 0, in that
    many pinned worker processes (:class:`Evaluator`; ``ehaarm tune`` uses one per core).

    Bookkeeping: every loss reported or compared comes from one program,
    :func:`batch_loss`, evaluated on the training plants and on ``val_batch`` validation
    plants (default: as many; drawn after the training plants with the same seed, so
    disjoint from them). The result is the step with the lowest validation objective (fewer
    failed or run-away validation rollouts first), the start included, so the tuner never
    returns gains that did worse than the start on plants it did not train on."""
    if batch < 1:
        raise EhaarmError(f"--batch must be a positive number of plants, got {batch}")
    if steps < 0:
        raise EhaarmError(f"--steps must be >= 0, got {steps}")
    if not (learning_rate > 0 and math.isfinite(learning_rate)):
        raise EhaarmError(f"learning rate must be > 0, got {learning_rate}")
    if method not in METHODS:
        raise EhaarmError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "adam" and problem.engine not in ENGINES:
        raise EhaarmError(f"unknown engine {problem.engine!r}")
    val_batch = batch if val_batch is None else val_batch
    if val_batch < 1:
        raise EhaarmError(f"--val-batch must be a positive number of plants, got {val_batch}")
    param = make_param(controller, names)
    theta = initial_theta(controller, param)
    if method == "adam":
        gradient_mode(theta, gradient, problem.engine)  # a bad mode fails before any work
    both = jnp.asarray(draw_plants(seed, batch + val_batch, problem.perturb, factor_range))
    train, val = both[:batch], both[batch:]

    with Evaluator(param, controller, problem, workers) as ev:
        return _tune_loop(
            ev, controller, problem, param, theta, train, val, method, steps, learning_rate,
            objective, gradient, population, sigma, seed, time_limit_s, progress,
        )  # fmt: skip


def _tune_loop(
    ev, controller, problem, param, theta, train, val, method, steps, learning_rate,
    objective, gradient, population, sigma, seed, time_limit_s, progress,
) -> TuneResult:  # fmt: skip
    def evaluate_theta(th):
        # one compiled program for both batches when they have the same size
        return (
            batch_loss(th, param, controller, problem, train, objective, ev),
            batch_loss(th, param, controller, problem, val, objective, ev),
        )

    if method == "adam":
        search = _adam_search(
            theta, param, controller, problem, train, learning_rate, objective, gradient, ev
        )
    else:
        search = _cmaes_search(
            theta, param, controller, problem, train, objective, population, sigma, seed, ev
        )

    history = []
    best = ((math.inf, math.inf), theta, -1)
    t_start = time.perf_counter()
    for k in range(steps + 1):
        t0 = time.perf_counter()
        tr, va = evaluate_theta(theta)
        out_of_time = time_limit_s is not None and t0 - t_start > time_limit_s
        last = k == steps or out_of_time
        new_theta = next(search) if not last else theta
        wall = time.perf_counter() - t0
        rec = {
            "step": k,
            "loss": float(tr["total"]),
            "val_loss": float(va["total"]),
            **{p: float(v) for p, v in tr.items() if p != "total"},
            "val_failed": float(va["failed"]),
            "val_diverged": float(va["diverged"]),
            "wall_s": wall,
            "elapsed_s": time.perf_counter() - t_start,
            "gains": _plain(param.to_gains(theta)),
        }
        history.append(rec)
        if progress is not None:
            g = ", ".join(f"{n}={_fmt(v)}" for n, v in rec["gains"].items())
            progress(
                f"step {k:3d}/{steps}: loss {rec['loss']:.4f}, validation {rec['val_loss']:.4f} "
                f"deg^2 (error {rec['error']:.4f}, effort {rec['effort']:.4f}, saturation "
                f"{rec['saturation']:.4f}, envelope {rec['envelope']:.4f}, stability "
                f"{rec['stability']:.4f}; min margin "
                f"{rec['min_margin']:.3f}, {int(rec['failed'])} failed, {int(rec['diverged'])} "
                f"ran away; validation {int(rec['val_failed'])} failed, "
                f"{int(rec['val_diverged'])} ran away) [{wall:.1f} s]  {g}"
            )
        # fewer failed or run-away validation rollouts first (their costs are capped, so
        # the loss alone could prefer a step that loses plants), then the lower loss
        rank = (rec["val_failed"] + rec["val_diverged"], rec["val_loss"])
        if rank < best[0]:
            best = (rank, theta, k)
        rec["best_step"] = best[2]
        theta = new_theta
        if last:
            break
    start = _plain(_gains_of(controller, param))
    # the start itself, not exp(log(start)): the closed loop can tell 1e-16 apart (its
    # cost moves by 1e-5 relative on some plants with stick-slip on the stops)
    tuned = start if best[2] == 0 else _plain(param.to_gains(best[1]))
    return TuneResult(
        gains=tuned,
        start_gains=start,
        history=history,
        loss_before=history[0]["val_loss"],
        loss_after=history[best[2]]["val_loss"],
        best_step=best[2],
        method=method,
        best_theta=best[1],
    )


def _adam_search(theta, param, controller, problem, train, learning_rate, objective, gradient, ev):
    """Adam steps on theta: yields the next theta, one per step."""
    opt = optax.adam(learning_rate)
    state = opt.init(theta)

    @jax.jit
    def update(grad, state, theta):
        updates, state = opt.update(grad, state, theta)
        return optax.apply_updates(theta, updates), state

    while True:
        _, grad = batch_value_and_grad(
            theta, param, controller, problem, train, objective, gradient
        )
        theta, state = update(grad, state, theta)
        yield theta


def _cmaes_search(theta, param, controller, problem, train, objective, population, sigma, seed, ev):
    """CMA-ES (evosax) on the flattened theta: each generation's fitness is the objective
    of every candidate on the training plants (forward rollouts, all candidates in one
    vmapped program); yields the distribution's mean after each generation."""
    from evosax.algorithms import CMA_ES
    from jax.flatten_util import ravel_pytree

    x0, unravel = ravel_pytree(theta)
    n = x0.size
    pop = population or max(8, 4 + int(3 * math.log(n)))
    es = CMA_ES(population_size=pop, solution=x0)
    params = es.default_params.replace(std_init=sigma)
    key = jax.random.PRNGKey(seed)
    key, k0 = jax.random.split(key)
    with jax.numpy_rank_promotion("allow"):
        state = es.init(k0, x0, params)

    def fitness(xs):
        f = batch_losses(jax.vmap(unravel)(xs), param, controller, problem, train, objective, ev)
        # a candidate that loses plants ranks behind any that does not, and one whose
        # sampled pressure loop is unstable behind any whose loop contracts (one e-fold of
        # its growth per period counts as losing every plant)
        w = problem.weights.w_stab
        unstable = f["stability"] / w if w > 0 else 0.0
        lost = f["failed"] + f["diverged"] + len(train) * unstable
        return f["total"] + 1e6 * lost

    while True:
        key, k1, k2 = jax.random.split(key, 3)
        with jax.numpy_rank_promotion("allow"):  # evosax broadcasts implicitly
            xs, state = es.ask(k1, state, params)
        fit = fitness(xs)
        with jax.numpy_rank_promotion("allow"):
            state, _ = es.tell(k2, xs, fit, state, params)
        yield unravel(state.mean)


def _gains_of(controller, param):
    return {k: gain_table(controller)[k](controller) for k in param.names}


def _plain(g: dict) -> dict:
    return {k: np.asarray(v).tolist() for k, v in g.items()}


def _fmt(v):
    a = np.atleast_1d(np.asarray(v, dtype=float))
    return "/".join(f"{x:.4g}" for x in a)


# ----------------------------------------------------------------------------- held-out
@eqx.filter_jit
def _eval_chunk(controller, problem: Problem, factors):
    def one(f):
        plant, r, s = problem.rollout(controller, f)
        cost = rollout_cost(r, s, controller, problem.weights, problem.umax)
        m = metrics(r, s, problem.umax)
        return cost, m, r.status

    return eqx.filter_vmap(one)(factors)


def evaluate(
    controller,
    problem: Problem,
    *,
    n: int = 256,
    seed: int = 0,
    chunk: int = 16,
    factor_range=DEFAULT_RANGE,
) -> dict:
    """Held-out check: cost and metrics of ``controller`` on ``n`` plants drawn with
    ``seed`` (vmapped ``simulate`` + ``metrics``, in chunks of ``chunk`` plants).

    Returns per-plant arrays (numpy): loss parts, steady_max_e (n, 2) [deg], rms_e,
    peak_u [mA], sat_frac, envelope_held, status."""
    factors = jnp.asarray(draw_plants(seed, n, problem.perturb, factor_range))
    out: dict = {}
    for i in range(0, n, chunk):
        f = factors[i : i + chunk]
        if f.shape[0] < chunk:  # pad the last chunk so that one compilation serves all
            f = jnp.concatenate([f, jnp.broadcast_to(f[-1:], (chunk - f.shape[0], f.shape[1]))])
        cost, m, status = _eval_chunk(controller, problem, f)
        k = min(chunk, n - i)
        rows = {
            **{f"loss_{p}": v for p, v in cost.items()},
            "steady_max_e": m.steady_max_e,
            "rms_e": m.rms_e,
            "peak_u": m.peak_u,
            "sat_frac": m.sat_frac,
            "min_margin": m.min_margin,
            "envelope_held": m.envelope_held & (status == 0),
            "status": status,
        }
        for key, v in rows.items():
            out.setdefault(key, []).append(np.asarray(v)[:k])
    return {k: np.concatenate(v) for k, v in out.items()}


def summarise(ev: dict) -> dict:
    """One row of the held-out table."""
    tot = ev["loss_total"]
    ok = ev["status"] == 0
    e = ev["steady_max_e"]
    if np.all(np.isnan(e)):  # no steady window (t1 < 10 s) or no run that finished
        ok = np.zeros_like(ok)
    return {
        "plants": int(tot.size),
        "loss_mean": float(np.mean(tot)),
        "loss_median": float(np.median(tot)),
        "loss_p90": float(np.percentile(tot, 90)),
        "loss_worst": float(np.max(tot)),
        "envelope_held_frac": float(np.mean(ev["envelope_held"])),
        # exact 95 % Clopper-Pearson interval of the envelope-held rate
        "envelope_held_ci": list(
            clopper_pearson(int(np.sum(ev["envelope_held"])), int(tot.size), 0.95)
        ),
        "ok_frac": float(np.mean(ok)),
        "steady_max_e_deg_median": np.nanmedian(e, axis=0).tolist() if ok.any() else [math.nan] * 2,
        "steady_max_e_deg_p90": np.nanpercentile(e, 90, axis=0).tolist()
        if ok.any()
        else [math.nan] * 2,
        "peak_u_mA_max": np.max(ev["peak_u"], axis=0).tolist(),
        "sat_frac_mean": float(np.mean(ev["sat_frac"])),
    }


def format_table(rows: dict) -> str:
    """Markdown table of held-out summaries, one row per label."""
    head = (
        "| gains | plants | loss mean | median | p90 | worst | envelope held [95 % CI] "
        "| steady max e med (deg) | p90 (deg) | peak u max (mA) | sat. frac |"
    )
    lines = [head, "|" + "---|" * 11]
    for label, s in rows.items():
        lo, hi = s.get("envelope_held_ci", (math.nan, math.nan))
        lines.append(
            f"| {label} | {s['plants']} | {s['loss_mean']:.3f} | {s['loss_median']:.3f} | "
            f"{s['loss_p90']:.3f} | {s.get('loss_worst', math.nan):.3f} | "
            f"{100 * s['envelope_held_frac']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] | "
            f"{_fmt(s['steady_max_e_deg_median'])} | {_fmt(s['steady_max_e_deg_p90'])} | "
            f"{_fmt(s['peak_u_mA_max'])} | {s['sat_frac_mean']:.3f} |"
        )
    return "\n".join(lines)


def plot_history(history: list, *, title: str = "", method: str = "adam"):
    """The training objective against step (total and its terms) and the validation
    objective, log scale; ``method`` names the x axis (Adam steps or CMA-ES generations)."""
    from ..._plots import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    steps = [h["step"] for h in history]
    ax.semilogy(steps, [h["loss"] for h in history], "k-o", ms=3, label="total")
    ax.semilogy(steps, [h["val_loss"] for h in history], "k--", lw=1, label="validation")
    for p in ("error", "effort", "saturation", "envelope", "stability"):
        # a term below 1e-6 deg^2 is off the scale (a gap in its line), not a spike to 1e-12
        vals = [h.get(p, 0.0) if h.get(p, 0.0) > 1e-6 else float("nan") for h in history]
        if any(v == v for v in vals):
            ax.semilogy(steps, vals, lw=1, label=p)
    ax.set_xlabel("CMA-ES generation (its mean)" if method == "cmaes" else "Adam step")
    ax.set_ylabel("objective [deg$^2$]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)
    return fig
