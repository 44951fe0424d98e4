"""A tuning problem (scenario data, base plant, loss weights, simulation settings) and its
plant batches.

Two engines run the rollouts: "fixed" (default), the sweep's fixed-step loop (ck45 at 1/1200
s, float64, continuous or sampled control), and "adaptive", diffrax as in ``simulate``.

Plant batches are drawn by the sweep's sampler (:func:`draw_plants`): independent uniform
factors in [lo, hi] on the named parameters, per-sample keys ``fold_in(PRNGKey(seed), i)``,
so sample i does not depend on the batch size and equals the sweep's sample i of the same
seed and ranges.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from ..._errors import EhaarmError
from ..._model import Plant
from ..._simulate import (
    FastSolver,
    SolverOptions,
    check_delay_horizon,
    check_engine,
    check_pade_step,
    delay_periods,
    fast_signals,
    signals,
    simulate,
    whole_steps,
)
from .._robustness._sampling import (
    DEFAULT_RANGE,
    DEFAULT_VARY,
    VarySpec,
    perturbed_plant,
    sample_factors,
)
from ._loss import LossWeights, rollout_cost

# The sweep's default uncertain parameters and factor range.
DEFAULT_PERTURB = DEFAULT_VARY
"""The parameters a tuning problem perturbs by default: the sweep's :data:`DEFAULT_VARY`."""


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
    # "fixed": the sweep's fixed-step loop (FastSolver ck45 at 1/1200 s, float64; gradients
    # by reverse mode through its checkpointed form); "adaptive": diffrax (``solver``)
    engine: str = eqx.field(static=True, default="fixed")

    def rollout(self, controller, factors, grad: bool = False):
        """(plant, Rollout, Signals) of one perturbed plant; ``grad``: the program that
        reverse mode differentiates (per-sample layout, checkpointed), else the forward one."""
        plant = perturbed_plant(self.perturb, factors, self.plant)
        if plant.sensors is not None:  # each plant its own noise (Sensors.for_plant)
            plant = dataclasses.replace(plant, sensors=plant.sensors.for_plant(factors))
        if self.engine == "fixed":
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
    engine: str = "fixed",
    hydraulics=None,
    valve=None,
    delay: float | None = None,
    sensors=None,
) -> Problem:
    """The tuning :class:`Problem` of ``scenario``: its demand, start and plant (with the given
    end stops, hydraulics, valve, delay and sensors), horizon ``t1`` [s] (default the
    scenario's), saturation ``umax`` [mA], control period (``"scenario"``: the scenario's; None:
    continuous), saved step ``save_dt`` [s], loss ``weights``, the parameters ``perturb`` that
    the plant batches vary, and the ``engine`` ("fixed" or "adaptive", with ``solver``). The run's
    settings are checked here, before any rollout."""
    check_engine(engine)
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
        if engine == "fixed":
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
