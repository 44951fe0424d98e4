"""The closed loop: one pure function that simulates one rollout with diffrax.

``simulate(plant, controller, demand, q0, ...)`` is jit-, vmap- and grad-able (wrap it in
``eqx.filter_jit`` / ``eqx.filter_vmap``). Two modes:

- continuous-time control (default): the controller's law is part of the ODE's vector
  field; its states (PID integral, ANNC weights, filters) are ODE states, and so is the
  Padé approximation of the plant's transport delay (:func:`pade_delay`);
- sampled control (``sample_period=T``): the law runs at t = kT on the sampled state, its
  current is held (zero-order hold) while the plant is integrated over [kT, (k+1)T], and
  its own state advances by a forward-Euler step of length T, as a digital controller does.
  The law reads the plant's sensors (``Plant.sensors``: noise, encoder, the measured
  angle's backward difference for the velocity; the true state without them) and its
  current reaches the valve after the plant's transport delay (``Plant.delay``).

The solve never returns a failure as plausible numbers: ``Rollout.status`` says OK, SOLVER
(the solver gave up: step limit, step size collapse), NONFINITE, or ENVELOPE (the error left
the PPC envelope, for controllers whose law needs it). Saved values after the stop time are
masked by ``Rollout.valid``.
"""

from __future__ import annotations

import enum
import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Bool, Float, Int, PyTree

from .._control._controller import AbstractController, ControlOutput
from .._control._ppc import envelope, envelope_margin
from .._errors import EhaarmError
from .._model import (
    Plant,
    chamber_start,
    contact_torque,
    has_chambers,
    model_torque,
    read_pressure,
    vector_field,
)
from .._units import P_SCALE


class Status(enum.IntEnum):
    """How a rollout ended (``Rollout.status`` holds the integer value, as diffrax's
    ``RESULTS`` do for a solve)."""

    OK = 0
    """The run reached t1."""
    SOLVER = 1
    """The adaptive solver gave up (step limit, step size collapse); fixed steps never."""
    NONFINITE = 2
    """A step produced a non-finite state."""
    ENVELOPE = 3
    """The error left the PPC envelope (controllers whose law is defined only inside)."""

    @property
    def text(self) -> str:
        """The status in words, as summaries and trajectory files write it
        (:data:`STATUS_NAMES`)."""
        return STATUS_NAMES[self]


OK = Status.OK
"""``Status.OK`` (0): the run reached t1."""
SOLVER = Status.SOLVER
"""``Status.SOLVER`` (1): the adaptive solver gave up (step limit, step size collapse)."""
NONFINITE = Status.NONFINITE
"""``Status.NONFINITE`` (2): a step produced a non-finite state."""
ENVELOPE = Status.ENVELOPE
"""``Status.ENVELOPE`` (3): the error left the PPC envelope of (10)."""
STATUS_NAMES = {
    Status.OK: "ok",
    Status.SOLVER: "solver failure",
    Status.NONFINITE: "non-finite state",
    Status.ENVELOPE: "PPC envelope violated",
}
"""The words used in summaries and trajectory files, per :class:`Status`
(``STATUS_NAMES[int(rollout.status)]``)."""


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


class Rollout(eqx.Module):
    """One simulated run on a uniform save grid.

    ts (T,) [s]; q, qdot (T, 2) [rad, rad/s]; p_L (T, 2) [Pa] (with chambers, the force's
    p_a - alpha p_b); ctrl: the controller state
    with a leading time axis; valid (T,): saved times up to the stop; status, t_stop,
    num_steps: as described in the module docstring.
    """

    ts: Float[ArrayLike, " T"]
    q: Float[ArrayLike, "T 2"]
    qdot: Float[ArrayLike, "T 2"]
    p_L: Float[ArrayLike, "T 2"]
    ctrl: PyTree
    valid: Bool[ArrayLike, " T"]
    status: Int[ArrayLike, "*#batch"]
    t_stop: Float[ArrayLike, "*#batch"]
    num_steps: Int[ArrayLike, "*#batch"]
    sample_period: float | None = eqx.field(static=True, default=None)
    # sampled control with sensors or a delay (``Plant.sensors``, ``Plant.delay``): what the
    # law read at each saved sample instant, (q_m, qdot_m, p_m) (T, 2) each, and the
    # current the valve got there (T, 2) [mA] (continuous control with a delay: that
    # current alone); None without them
    measured: tuple | None = None
    u_applied: Float[ArrayLike, "T 2"] | None = None
    # a plant with chambers (``Hydraulics.rod``): the annulus' pressure p_b (T, 2) [Pa]
    # (p_a = p_L + alpha p_b); None without them
    p_b: Float[ArrayLike, "T 2"] | None = None


def whole_steps(
    total: float,
    step: float,
    total_name: str = "t1",
    step_name: str = "the save step",
    hint: str = "",
) -> int:
    """The number of steps ``step`` in ``total`` when ``total`` is a positive whole multiple
    of it (to 1e-9 relative), else an :class:`EhaarmError` that names both. The one check of
    every time grid: horizon against save step, save step against sample period or fixed
    step."""
    if not (step > 0 and math.isfinite(step)):
        raise EhaarmError(f"{step_name} must be a positive number of seconds, got {step!r}")
    if not (total > 0 and math.isfinite(total)):
        raise EhaarmError(f"{total_name} must be a positive number of seconds, got {total!r}")
    ratio = total / step
    if not math.isfinite(ratio) or ratio > 2**53:
        raise EhaarmError(
            f"{total_name} = {total:g} s is too many steps of {step_name} {step:g} s; use a "
            "larger step"
        )
    n = int(round(ratio))
    if n < 1 or abs(n * step - total) > 1e-9 * max(1.0, abs(total)):
        raise EhaarmError(
            f"{total_name} = {total:g} s must be a positive multiple of {step_name} {step:g} s{hint}"
        )
    return n


def _margin(controller, t, q, demand):
    return envelope_margin(controller.ppc, t, q - demand(t))


def all_finite(tree, batch_last: bool = False) -> Bool[ArrayLike, "*#batch"]:
    """Whether every entry of the state is finite; with ``batch_last``, per entry of the
    arrays' trailing (batch) axis."""
    leaves = jax.tree_util.tree_leaves(tree)
    per_leaf = [
        jnp.all(jnp.isfinite(x), axis=tuple(range(x.ndim - 1)) if batch_last else None)
        for x in leaves
    ]
    return jnp.all(jnp.stack(per_leaf), axis=0)


def closed_loop_rhs(t, y, args):
    """Vector field of the continuous-time closed loop on the solver's state
    (q, qdot, p_L / 1e6, controller state), followed, where the plant has any, by a dict
    of its own further states (:func:`plant_extras`): "pade", the state of the transport
    delay's Padé approximation (:func:`pade_delay`), and "p_b", the annulus chambers'
    pressure / 1e6 (:class:`ehaarm.Hydraulics`)."""
    plant, controller, demand, umax = args
    q, qdot, p_mpa, c = y[:4]
    extra = y[4] if len(y) > 4 else {}
    p_L = p_mpa * P_SCALE
    p_b = extra["p_b"] * P_SCALE if "p_b" in extra else None
    out = controller(t, q, qdot, read_pressure(plant, p_L, p_b), c, demand)
    u = jnp.clip(out.u, -umax, umax)
    d_extra = {}
    if "pade" in extra:
        u, d_extra["pade"] = pade_delay(plant, extra["pade"], u, umax)
    dq, dqdot, dp, *d_pb = vector_field(plant, q, qdot, p_L, u, t, p_b)
    if d_pb:
        d_extra["p_b"] = d_pb[0] / P_SCALE
    return (dq, dqdot, dp / P_SCALE, out.state_dot) + ((d_extra,) if d_extra else ())


def plant_extras(plant, controller, demand, umax, q0, qdot0, p0, c0, continuous=True) -> dict:
    """The initial values of the closed loop's further states (see :func:`closed_loop_rhs`):
    the Padé state of a continuous-control delay and the chambers' p_b; {} for the
    paper's plant."""
    extra, p_b = {}, None
    if has_chambers(plant):
        p_b = chamber_start(plant, p0)
        extra["p_b"] = p_b / P_SCALE
    if continuous and plant.delay > 0:
        p_seen = read_pressure(plant, p0, p_b)
        extra["pade"] = pade_start(controller, demand, umax, q0, qdot0, p_seen, c0)
    return extra


def pade_delay(plant: Plant, x, u, umax):
    """The plant's transport delay T of the saturated command u under continuous control,
    by the first-order Padé approximation exp(-s T) ~ (1 - s T / 2) / (1 + s T / 2):
    returns (the applied current, x'), with x [mA] the approximation's state,

        u_a = clip(2 x - u, -umax, umax),   x' = 2 (u - x) / T

    (T: ``Plant.delay_varied`` where a sweep varies it, else ``Plant.delay``). The clip is
    the card's rails: 2 x - u can leave them where u moves fast. The approximation passes
    every frequency with gain 1 and lags it by 2 atan(w T / 2) instead of w T: within 1 deg
    of phase for w T < 0.59 (below 9.4 Hz at T = 10 ms). From x(0) = u(0) / 2
    (:func:`pade_start`) the applied current starts at 0, as the exact delay's does, and
    follows a held command as u (1 - exp(-2 t / T)), where the exact delay holds 0 until T
    and then steps."""
    T = plant.delay if plant.delay_varied is None else plant.delay_varied
    return jnp.clip(2.0 * x - u, -umax, umax), 2.0 * (u - x) / T


def pade_start(controller, demand, umax, q0, qdot0, p0, c0):
    """x(0) of :func:`pade_delay`: half the saturated command at t = 0, so that the applied
    current starts at 0."""
    u0 = controller(jnp.zeros((), q0.dtype), q0, qdot0, p0, c0, demand).u
    return 0.5 * jnp.clip(u0, -umax, umax)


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
    controller = controller.sampled(float(sample_period))
    return _simulate_sampled(
        plant,
        controller,
        demand,
        (q0, qdot0, p0, c0, extra.get("p_b")),
        t1,
        umax,
        float(sample_period),
        save_dt,
        solver,
        stop,
        adjoint,
    )


def _simulate_continuous(plant, controller, demand, y0, t1, umax, save_dt, solver, stop, adjoint):
    n = whole_steps(t1, save_dt)
    ts = jnp.linspace(0.0, t1, n + 1)
    args = (plant, controller, demand, umax)
    rhs = closed_loop_rhs
    stateless = not jax.tree_util.tree_leaves(y0[3])
    if stateless:
        # diffrax's Runge-Kutta stages cannot carry an empty subtree: the state of a
        # controller without one rides through the solve as a zero-length array
        c_empty = y0[3]
        y0 = y0[:3] + (jnp.zeros((0,), y0[0].dtype),) + y0[4:]

        def rhs(t, y, args):
            d = closed_loop_rhs(t, y[:3] + (c_empty,) + y[4:], args)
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


def check_delay_horizon(delay: float, t1: float, flag: str = "--delay") -> None:
    """One line if a transport delay is not shorter than the run: its valve would never get
    a command."""
    if delay >= t1:
        raise EhaarmError(
            f"{flag} {delay:g} s is not shorter than the run ({t1:g} s): the valve would never "
            "get a command; choose a delay below the horizon"
        )


def delay_periods(plant: Plant, period: float | None) -> int:
    """The plant's transport delay as a whole number of sample periods (0 without one,
    and under continuous control, where :func:`pade_delay` approximates it); an
    :class:`EhaarmError` for a delay that is not a whole number of periods, and for sensors
    or the valve's dynamics under continuous control (the options that live on a digital
    controller's hold)."""
    if period is None:
        if plant.sensors is not None:
            raise EhaarmError(
                "sensor noise and encoder quantisation (the options, or a -real scenario's "
                "own) need sampled control (a scenario with a sample period, or --sample-period)"
            )
        if plant.valve is not None:
            raise EhaarmError(
                "the servo valve's dynamics (--valve-hz) need sampled control (a scenario with "
                "a sample period, or --sample-period): the valve is integrated exactly over "
                "each hold"
            )
        return 0
    if plant.delay == 0:
        return 0
    return whole_steps(plant.delay, period, "--delay", "the sample period")


def read_sensors(plant: Plant, k, period, q, qdot, p_L, q_prev, batch=None):
    """What the sampled law reads at sample k: (q, qdot, p_L) without ``plant.sensors``,
    else ``Sensors.read`` (``batch``: the batch size of batch-last arrays)."""
    sen = plant.sensors
    if sen is None:
        return q, qdot, p_L
    if batch is None:
        return sen.read(k, period, q, p_L, q_prev)
    sen = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, a.shape[:-1] + (batch,)), sen)
    return jax.vmap(lambda s, x, p, xp: s.read(k, period, x, p, xp), in_axes=-1, out_axes=-1)(
        sen, q, p_L, q_prev
    )


def valve_hold_start(plant: Plant, period, u_prev, e_prev, u):
    """The valve's state at a sample instant as e0 = (u_v - u, u_v') against the current u
    held from now, from the previous hold's current and initial state (``Valve.advance``
    over one period); None for the static valve."""
    if plant.valve is None:
        return None
    e_end, uv_end = plant.valve.advance(u_prev, e_prev, period)
    return (uv_end - u, e_end[1])


def valve_current(plant: Plant, u, e0, s):
    """The current the valve passes s [s] into a hold of u that began at state e0: u itself
    for the static valve, else the spool's equivalent current u_v."""
    if plant.valve is None:
        return u
    return plant.valve.advance(u, e0, s)[1]


def delay_line(buffer, u, steps=None):
    """(the current applied now, the next buffer) for the saturated command u of this
    sample: the oldest of the buffer's commands (one per period of delay, oldest first),
    or u itself without a delay (``buffer`` None); with ``steps`` (a traced whole number
    of periods, 0..len(buffer): a varied delay), the command of ``steps`` samples ago."""
    if buffer is None:
        return u, None
    if steps is None:
        return buffer[0], jnp.concatenate([buffer[1:], u[None]])
    full = jnp.concatenate([buffer, u[None]])  # oldest first, u last
    # per element (a batch-last layout carries one delay per trailing batch index)
    idx = jnp.broadcast_to(buffer.shape[0] - steps, full.shape[1:])[None]
    return jnp.take_along_axis(full, idx, axis=0)[0], full[1:]


def varied_delay_steps(plant: Plant, period: float | None, m_delay: int):
    """``Plant.delay_varied`` as whole periods, 0..m_delay (None without one)."""
    if plant.delay_varied is None or period is None:
        return None
    steps = jnp.round(jnp.asarray(plant.delay_varied) / period).astype(jnp.int32)
    return jnp.clip(steps, 0, m_delay)


def _simulate_sampled(
    plant, controller, demand, y0, t1, umax, period, save_dt, solver, stop, adjoint
):
    per_save = whole_steps(save_dt, period, "the save step", "the sample period")
    n_save = whole_steps(t1, save_dt)
    n_sub = max(1, int(math.ceil(period / solver.dt - 1e-9)))
    ts = jnp.linspace(0.0, t1, n_save + 1)

    def plant_rhs(t, x, args):
        q, qdot, p_mpa = x[:3]  # (and p_b / 1e6 with chambers)
        u, e0, t0 = args
        u_v = valve_current(plant, u, e0, t - t0)
        p_b = x[3] * P_SCALE if len(x) > 3 else None
        d = vector_field(plant, q, qdot, p_mpa * P_SCALE, u_v, t, p_b)
        return (d[0], d[1]) + tuple(v / P_SCALE for v in d[2:])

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
        t = k * period
        q, qdot, p_mpa = x[:3]
        q_prev, buf = io
        p_seen = read_pressure(plant, p_mpa * P_SCALE, x[3] * P_SCALE if len(x) > 3 else None)
        seen = read_sensors(plant, k, period, q, qdot, p_seen, q_prev)
        out = controller(t, *seen, c, demand)
        u, buf = delay_line(buf, jnp.clip(out.u, -umax, umax), d_steps)
        return out, u, (seen[0], buf), seen

    def sample_step(carry, k):
        x, c, status, t_stop, steps, io, (u_prev, e_prev) = carry
        t = k * period
        q = x[0]
        running = status == OK
        bad_env = stop & (_margin(controller, t, q, demand) <= 0)
        out, u, io_new, _ = law(k, x, c, io)
        e0 = valve_hold_start(plant, period, u_prev, e_prev, u)
        x_new, good, nst = hold(t, x, u, e0)
        c_new = jax.tree_util.tree_map(lambda a, da: a + period * da, c, out.state_dot)
        fin = all_finite((x_new, c_new))
        new_status = jnp.where(
            bad_env, ENVELOPE, jnp.where(~fin, NONFINITE, jnp.where(~good, SOLVER, OK))
        )
        new_status = jnp.where(running, new_status, status)
        newly_stopped = running & (new_status != OK)
        t_stop = jnp.where(newly_stopped, t, t_stop)
        advance = running & (new_status == OK)
        x = jax.tree_util.tree_map(lambda a, b: jnp.where(advance, b, a), x, x_new)
        c = jax.tree_util.tree_map(lambda a, b: jnp.where(advance, b, a), c, c_new)
        io = jax.tree_util.tree_map(lambda a, b: jnp.where(advance, b, a), io, io_new)
        valve = jax.tree_util.tree_map(
            lambda a, b: jnp.where(advance, b, a), (u_prev, e_prev), (u, e0)
        )
        return (x, c, new_status, t_stop, steps + nst, io, valve), None

    def reading(carry, k):
        """What the law reads at sample k and the current applied there (the saved row)."""
        _, u, _, seen = law(k, carry[0], carry[1], carry[5])
        return seen, u

    def save_step(carry, j):
        saved = (carry[0], carry[1], carry[2]) + ((reading(carry, j * per_save),) if io_on else ())
        carry, _ = jax.lax.scan(sample_step, carry, j * per_save + jnp.arange(per_save))
        return carry, saved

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
    carry, (xs, cs, sts, *read) = jax.lax.scan(save_step, carry0, jnp.arange(n_save))
    # the state at t1 itself
    xs = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]]), xs, carry[0])
    cs = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]]), cs, carry[1])
    sts = jnp.concatenate([sts, carry[2][None]])
    measured = u_applied = None
    if io_on:  # the reading at t1 too (the law is evaluated there for the signals)
        measured, u_applied = jax.tree_util.tree_map(
            lambda a, b: jnp.concatenate([a, b[None]]), read[0], reading(carry, n_save * per_save)
        )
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
    )


class Signals(eqx.Module):
    """Controller-side signals on the save grid, from re-evaluating the law there.

    u_cmd, u (applied, saturated) [mA]; q_d, e [rad]; bound_lo, bound_hi [rad];
    margin (T,): distance to the envelope as a fraction of its half-width; F_hat, F_true
    [N m] for the backstepping controllers (NaN otherwise), with F_true the model term (28)
    of the simulated plant (which has no end-stop contact: no controller knows the stops);
    tau_contact [N m]: the end stops' contact torque on each joint.
    """

    q_d: Float[ArrayLike, "*T 2"]
    e: Float[ArrayLike, "*T 2"]
    u_cmd: Float[ArrayLike, "*T 2"]
    u: Float[ArrayLike, "*T 2"]
    bound_lo: Float[ArrayLike, "*T 2"]
    bound_hi: Float[ArrayLike, "*T 2"]
    margin: Float[ArrayLike, "*T"]
    F_hat: Float[ArrayLike, "*T 2"]
    F_true: Float[ArrayLike, "*T 2"]
    tau_contact: Float[ArrayLike, "*T 2"]


def signals(
    rollout: Rollout, plant: Plant, controller: AbstractController, demand, umax=jnp.inf
) -> Signals:
    """Evaluate the law and the envelope on the rollout's save grid (jit/vmap-able).

    For a sampled controller the grid is made of sample instants, so these are exactly
    the held currents."""

    umax = jnp.asarray(umax, dtype=rollout.q.dtype)
    if rollout.sample_period is not None:
        controller = controller.sampled(rollout.sample_period)

    def at(t, q, qdot, p_L, c, seen=None, u_applied=None, p_b=None):
        p_seen = read_pressure(plant, p_L, p_b)  # (with chambers: p_a - p_b)
        out, base = law_signals(controller, demand, umax, t, q, qdot, p_seen, c, seen)
        if u_applied is not None:
            base["u"] = u_applied
        lo, hi = envelope(controller.ppc, t)
        if "F_hat" in out.aux:
            f_hat = out.aux["F_hat"]
            f_true = model_torque(
                plant.arm, plant.actuator, q, qdot, out.aux["alpha1dot"], out.aux["alpha1"]
            )
        else:
            f_hat = f_true = jnp.full((2,), jnp.nan)
        return Signals(
            **base,
            bound_lo=lo,
            bound_hi=hi,
            F_hat=f_hat,
            F_true=f_true,
            tau_contact=contact_torque(plant.stops, q, qdot),
        )

    return jax.vmap(at)(
        rollout.ts,
        rollout.q,
        rollout.qdot,
        rollout.p_L,
        rollout.ctrl,
        rollout.measured,
        rollout.u_applied,
        rollout.p_b,
    )


def law_signals(
    controller, demand, umax, t, q, qdot, p_L, c, seen=None
) -> tuple[ControlOutput, dict]:
    """The law's output at one state and (q_d, e, u_cmd, u, margin) of :class:`Signals`
    from it; ``seen``: what the law reads there (q_m, qdot_m, p_m) when that is not the
    state (sensors); works on batch-last arrays too (the sweep's save grid). The error and
    the margin are the true ones."""
    out = controller(t, *((q, qdot, p_L) if seen is None else seen), c, demand)
    qd = demand(t)
    return out, {
        "q_d": qd,
        "e": q - qd,
        "u_cmd": out.u,
        "u": jnp.clip(out.u, -umax, umax),
        "margin": envelope_margin(controller.ppc, t, q - qd),
    }
