"""The adaptive path: one pure function that simulates one rollout with diffrax.

``simulate(plant, controller, demand, q0, ...)`` is jit-, vmap- and grad-able (wrap it in
``eqx.filter_jit`` / ``eqx.filter_vmap``); :class:`SolverOptions` says how to integrate.
Two modes:

- continuous-time control (default): the controller's law (18)-(30) is part of the ODE's
  vector field (:func:`closed_loop_rhs`, with the plant (8)); its states (PID integral,
  ANNC weights, filters) are ODE states, and so is the Padé approximation of the plant's
  transport delay (:func:`pade_delay`);
- sampled control (``sample_period=T``): the law runs at t = kT on the sampled state, its
  current is held (zero-order hold) while the plant is integrated over [kT, (k+1)T]
  (:func:`hold_rhs`), and its own state advances by a forward-Euler step of length T, as a
  digital controller does. The law reads the plant's sensors (``Plant.sensors``: noise,
  encoder, the measured angle's backward difference for the velocity; the true state
  without them) and its current reaches the valve after the plant's transport delay
  (``Plant.delay``): :func:`sample_law`.

The rollout's status (:class:`Status`) says how the solve ended: OK, SOLVER (the solver gave
up), NONFINITE, or ENVELOPE (the error left the PPC envelope (10), for controllers whose law
needs it).
"""

from __future__ import annotations

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._control._controller import AbstractController, ControlOutput
from .._control._ppc import envelope_margin
from .._errors import EhaarmError
from .._model import Plant, read_pressure
from .._units import P_SCALE
from ._link import (
    delay_periods,
    pade_delay,
    sample_law,
    valve_hold_start,
    varied_delay_steps,
)
from ._rhs import closed_loop_rhs, hold_rhs, plant_extras
from ._rollout import (
    ENVELOPE,
    NONFINITE,
    OK,
    SOLVER,
    Rollout,
    all_finite,
    where_advanced,
    whole_steps,
)


class SolverOptions(eqx.Module):
    """How to integrate.

    Attributes:
        method: "tsit5" (default; explicit Runge-Kutta 5(4)), "dopri5", "dopri8" or
            "kvaerno5" (implicit, for very stiff gain sets).
        fixed: take constant steps of ``dt`` instead of adaptive ones.
        rtol, atol: tolerances of the adaptive step-size controller, on the ODE state with
            p_L in MPa.
        dt: initial step (adaptive), the fixed step, and the largest plant sub-step of a
            sampled controller [s].
        max_steps: the step budget; exceeding it is reported as a solver failure.
    """

    method: str = eqx.field(static=True, default="tsit5")
    fixed: bool = eqx.field(static=True, default=False)
    rtol: float = eqx.field(static=True, default=1e-6)
    atol: float = eqx.field(static=True, default=1e-6)
    dt: float = eqx.field(static=True, default=2.5e-4)
    max_steps: int = eqx.field(static=True, default=100_000)

    def __check_init__(self):
        if self.method not in _METHODS:
            raise EhaarmError(
                f"unknown solver method {self.method!r}; use one of {', '.join(_METHODS)}"
            )
        if not (self.rtol > 0 and self.atol > 0 and self.dt > 0 and self.max_steps > 0):
            raise EhaarmError("solver tolerances, dt and max_steps must be positive")

    def solver(self):
        """The diffrax solver that ``method`` names."""
        return _METHODS[self.method]()

    def to_dict(self) -> dict:
        """The settings, for file metadata."""
        return {
            "method": self.method,
            "fixed": self.fixed,
            "rtol": self.rtol,
            "atol": self.atol,
            "dt": self.dt,
            "max_steps": self.max_steps,
        }

    def step_controller(self):
        """diffrax's step size controller: constant steps with ``fixed``, else the PID
        controller at ``rtol``, ``atol``."""
        if self.fixed:
            return diffrax.ConstantStepSize()
        return diffrax.PIDController(rtol=self.rtol, atol=self.atol)


_METHODS = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
    "kvaerno5": diffrax.Kvaerno5,
}


def _margin(controller, t, q, demand):
    return envelope_margin(controller.ppc, t, q - demand(t))


def simulate(
    plant: Plant,
    controller: AbstractController,
    demand,
    q0: Float[ArrayLike, "2 *#batch"],
    *,
    t1: float = 20.0,
    umax=jnp.inf,
    qdot0=None,
    p0=None,
    sample_period: float | None = None,
    save_dt: float = 0.01,
    solver: SolverOptions = SolverOptions(),
    stop_on_violation: bool | None = None,
    adjoint=None,
) -> Rollout:
    """Simulate one closed-loop rollout from rest (by default) at q0 [rad].

    Args:
        plant: the simulated plant (possibly perturbed); the controller never reads it.
        controller: PID, TBC or ANNC (its nominal parameters are its own).
        demand: a callable t -> q_d(t) [rad], differentiable in t.
        q0: initial joint angles [rad]; qdot0 [rad/s] and p0 [Pa] default to zero.
        t1: horizon [s]; save_dt: spacing of the saved grid [s] (a multiple of the sample
            period for sampled control).
        umax: saturation of the applied current [mA] (inf: none).
        sample_period: None for continuous control, else the controller period T [s].
        solver: integration settings.
        stop_on_violation: stop when the error leaves the envelope; default: for
            controllers whose law needs the envelope (TBC, ANNC).
        adjoint: a diffrax adjoint for gradients (default RecursiveCheckpointAdjoint).
    """
    q0 = jnp.asarray(q0, dtype=float)
    qdot0 = jnp.zeros_like(q0) if qdot0 is None else jnp.asarray(qdot0, dtype=float)
    p0 = jnp.zeros_like(q0) if p0 is None else jnp.asarray(p0, dtype=float)
    umax = jnp.asarray(umax, dtype=q0.dtype)
    stop = controller.uses_ppc if stop_on_violation is None else stop_on_violation
    adjoint = diffrax.RecursiveCheckpointAdjoint() if adjoint is None else adjoint
    period = None if sample_period is None else float(sample_period)
    return _simulate(
        plant, controller, demand, q0, qdot0, p0, umax, t1, period, save_dt, solver, stop, adjoint
    )


@eqx.filter_jit  # (called outside jit, one program instead of one per operation)
def _simulate(
    plant,
    controller,
    demand,
    q0,
    qdot0,
    p0,
    umax,
    t1,
    sample_period,
    save_dt,
    solver,
    stop,
    adjoint,
) -> Rollout:
    c0 = controller.init_state(0.0, q0, qdot0, p0)
    extra = plant_extras(
        plant, controller, demand, umax, q0, qdot0, p0, c0, continuous=sample_period is None
    )
    if sample_period is None:
        return _simulate_continuous(
            plant,
            controller,
            demand,
            (q0, qdot0, p0 / P_SCALE, c0) + ((extra,) if extra else ()),
            t1,
            umax,
            save_dt,
            solver,
            stop,
            adjoint,
        )
    controller = controller.sampled(sample_period)
    return _simulate_sampled(
        plant,
        controller,
        demand,
        (q0, qdot0, p0, c0, extra.get("p_b")),
        t1,
        umax,
        sample_period,
        save_dt,
        solver,
        stop,
        adjoint,
    )


def save_grid(t1: float, save_dt: float) -> jnp.ndarray:
    """The saved times 0, save_dt, ..., t1 (``whole_steps(t1, save_dt) + 1`` of them): strictly
    increasing, inside [0, t1], the first exactly 0 and the last exactly t1. These are the
    checks diffrax makes of ``SaveAt.ts`` with a host callback, which ``EQX_ON_ERROR=nan``
    turns into NaNs: they hold for every grid, so that no NaN can come from them."""
    return jnp.linspace(0.0, t1, whole_steps(t1, save_dt) + 1)


# diffrax traces the vector field several times, for its shapes and for its steps: as a
# jitted function of its arguments it is traced once for each kind of argument it meets
# (sim-tbc's TBC: its law traced twice instead of six times)
_closed_loop_rhs = eqx.filter_jit(closed_loop_rhs)


def _simulate_continuous(plant, controller, demand, y0, t1, umax, save_dt, solver, stop, adjoint):
    ts = save_grid(t1, save_dt)
    args = (plant, controller, demand, umax)
    rhs = _closed_loop_rhs
    stateless = not jax.tree_util.tree_leaves(y0[3])
    if stateless:
        # diffrax's Runge-Kutta stages cannot carry an empty subtree: the state of a
        # controller without one rides through the solve as a zero-length array
        c_empty = y0[3]
        y0 = y0[:3] + (jnp.zeros((0,), y0[0].dtype),) + y0[4:]

        def rhs(t, y, args):
            d = _closed_loop_rhs(t, y[:3] + (c_empty,) + y[4:], args)
            return d[:3] + (y[3],) + d[4:]

    def violated(t, y, args, **kw):
        bad = ~all_finite(y)
        if stop:
            bad = bad | (_margin(controller, t, y[0], demand) <= 0)
        return bad

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(rhs),
        solver.solver(),
        t0=0.0,
        t1=t1,
        dt0=solver.dt,
        y0=y0,
        args=args,
        saveat=diffrax.SaveAt(ts=ts, t1=True),  # t1: the state where the solve stopped
        stepsize_controller=solver.step_controller(),
        event=diffrax.Event(violated),
        max_steps=solver.max_steps,
        adjoint=adjoint,
        throw=False,
    )
    # diffrax fills the save slots in order and the unused ones with inf: after an early
    # stop the t1 save (the state where it stopped) sits right after the last grid save
    n_saved = jnp.sum(jnp.isfinite(sol.ts))
    end = jnp.maximum(n_saved - 1, 0)
    y_end = jax.tree_util.tree_map(lambda a: a[end], sol.ys)
    grid = jax.tree_util.tree_map(lambda a: a[:-1], sol.ys)
    ok = sol.result == diffrax.RESULTS.successful
    event = sol.result == diffrax.RESULTS.event_occurred
    t_stop = jnp.where(ok, t1, sol.ts[end])
    valid = jnp.arange(ts.shape[0]) < end
    status = jnp.where(
        ok,
        OK,
        jnp.where(event & all_finite(y_end), ENVELOPE, jnp.where(event, NONFINITE, SOLVER)),
    )
    # a solver failure on a non-finite state is reported as such
    status = jnp.where((status == SOLVER) & ~all_finite(y_end), NONFINITE, status)
    if stateless:
        grid = grid[:3] + (c_empty,) + grid[4:]
    q, qdot, p_mpa, c = grid[:4]
    extra = grid[4] if len(grid) > 4 else {}
    u_applied = None
    if "pade" in extra:  # the Padé approximation's output on the grid

        def applied(t, q, qdot, p_mpa, c, x, p_b):
            p_seen = read_pressure(plant, p_mpa * P_SCALE, p_b)
            u = jnp.clip(controller(t, q, qdot, p_seen, c, demand).u, -umax, umax)
            return pade_delay(plant, x, u, umax)[0]

        p_b = extra["p_b"] * P_SCALE if "p_b" in extra else None
        u_applied = jax.vmap(applied)(ts, q, qdot, p_mpa, c, extra["pade"], p_b)
    return Rollout(
        ts=ts,
        q=q,
        qdot=qdot,
        p_L=p_mpa * P_SCALE,
        ctrl=c,
        valid=valid,
        status=status.astype(jnp.int32),
        t_stop=t_stop,
        num_steps=sol.stats["num_steps"],
        u_applied=u_applied,
        p_b=extra["p_b"] * P_SCALE if "p_b" in extra else None,
    )


def _simulate_sampled(
    plant, controller, demand, y0, t1, umax, period, save_dt, solver, stop, adjoint
):
    per_save = whole_steps(save_dt, period, "the save step", "the sample period")
    n_save = whole_steps(t1, save_dt)
    n_sub = max(1, int(math.ceil(period / solver.dt - 1e-9)))
    ts = save_grid(t1, save_dt)

    def plant_rhs(t, x, args):  # x: (q, qdot, p_L / 1e6[, p_b / 1e6 with chambers])
        u, e0, t0 = args
        return hold_rhs(plant, t, x, u, e0, t - t0)

    def hold(t0, x, u, e0):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(plant_rhs),
            solver.solver(),
            t0=t0,
            t1=t0 + period,
            dt0=period / n_sub,
            y0=x,
            args=(u, e0, t0),
            stepsize_controller=solver.step_controller(),
            saveat=diffrax.SaveAt(t1=True),
            max_steps=max(16, 64 * n_sub),
            adjoint=adjoint,
            throw=False,
        )
        good = sol.result == diffrax.RESULTS.successful
        return jax.tree_util.tree_map(lambda a: a[-1], sol.ys), good, sol.stats["num_steps"]

    def law(k, x, c, io):
        """The law at sample k on what it reads: (its output, the applied current, the
        next (previous measured angle, delay buffer), the reading)."""
        return sample_law(plant, controller, demand, umax, k, k * period, period, x, c, io, d_steps)

    def sample_step(carry, k):
        x, c, status, t_stop, steps, io, (u_prev, e_prev) = carry
        t = k * period
        q = x[0]
        running = status == OK
        bad_env = stop & (_margin(controller, t, q, demand) <= 0)
        out, u, io_new, seen = law(k, x, c, io)
        e0 = valve_hold_start(plant, period, u_prev, e_prev, u)
        x_new, good, nst = hold(t, x, u, e0)
        c_new = jax.tree_util.tree_map(lambda a, da: a + period * da, c, out.state_dot)
        fin = all_finite((x_new, c_new))
        new_status = jnp.where(
            bad_env, ENVELOPE, jnp.where(~fin, NONFINITE, jnp.where(~good, SOLVER, OK))
        )
        # the status update of the fast loop's step_status, written out on purpose: with a
        # call to step_status XLA compiles this program to results that differ in the last
        # bit, which a stiff, saturated run (bench-b-real's PID) amplifies to 0.05 deg over
        # 20 s; keep it this way unless the trajectories are compared again
        new_status = jnp.where(running, new_status, status)
        newly_stopped = running & (new_status != OK)
        t_stop = jnp.where(newly_stopped, t, t_stop)
        advance = running & (new_status == OK)
        x, c, io, valve = where_advanced(
            advance, (x, c, io, (u_prev, e_prev)), (x_new, c_new, io_new, (u, e0))
        )
        # the saved row's law: its output (without the state's rate), reading and current
        row = (ControlOutput(out.u, None, out.aux), seen, u)
        return (x, c, new_status, t_stop, steps + nst, io, valve), row

    def save_step(carry, j):
        """One saved row (the state at sample j * per_save and the law there, as it ran)
        and the per_save samples that follow it."""
        saved = (carry[0], carry[1], carry[2])
        carry, rows = jax.lax.scan(sample_step, carry, j * per_save + jnp.arange(per_save))
        return carry, saved + jax.tree_util.tree_map(lambda a: a[0], rows)

    q0, qdot0, p0, c0, p_b0 = y0
    m_delay = delay_periods(plant, period)
    d_steps = varied_delay_steps(plant, period, m_delay)
    io_on = m_delay > 0 or plant.sensors is not None
    buf0 = jnp.zeros((m_delay,) + q0.shape, q0.dtype) if m_delay else None
    carry0 = (
        (q0, qdot0, p0 / P_SCALE) + (() if p_b0 is None else (p_b0,)),
        c0,
        jnp.asarray(OK, jnp.int32),
        jnp.asarray(t1, q0.dtype),
        jnp.asarray(0, jnp.int32),
        (q0, buf0),
        # the valve's previous hold (current, initial state): at rest before the first
        (jnp.zeros_like(q0), None if plant.valve is None else (jnp.zeros_like(q0),) * 2),
    )
    carry, (xs, cs, sts, outs, seen, us) = jax.lax.scan(save_step, carry0, jnp.arange(n_save))
    # the state at t1 itself, and the law there (for the signals)
    out_end, u_end, _, seen_end = law(n_save * per_save, carry[0], carry[1], carry[5])
    last = (carry[0], carry[1], carry[2], ControlOutput(out_end.u, None, out_end.aux))
    xs, cs, sts, outs, seen, us = jax.tree_util.tree_map(
        lambda a, b: jnp.concatenate([a, b[None]]),
        (xs, cs, sts, outs, seen, us),
        last + (seen_end, u_end),
    )
    measured, u_applied = (seen, us) if io_on else (None, None)
    status, t_stop = carry[2], carry[3]
    # the last sample's state (at t1) is checked like every other one
    q_end = carry[0][0]
    end_bad = stop & (_margin(controller, jnp.asarray(t1, q_end.dtype), q_end, demand) <= 0)
    end_bad = (status == OK) & end_bad
    status = jnp.where(end_bad, ENVELOPE, status)
    t_stop = jnp.where(end_bad, t1, t_stop)
    # as in the continuous solve, the state where the run stopped is not a valid result
    valid = jnp.where(status == OK, ts <= t1, ts < t_stop)
    q, qdot, p_mpa = xs[:3]
    return Rollout(
        ts=ts,
        q=q,
        qdot=qdot,
        p_L=p_mpa * P_SCALE,
        ctrl=cs,
        valid=valid,
        status=status,
        t_stop=t_stop,
        num_steps=carry[4],
        sample_period=period,
        measured=measured,
        u_applied=u_applied,
        p_b=xs[3] * P_SCALE if len(xs) > 3 else None,
        law_output=outs,
    )
