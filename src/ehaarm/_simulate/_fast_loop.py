"""The batched fixed-step closed loop (the sweep's fast loop): :class:`FastSolver`, the
batch-last layout (:func:`batch_last`), and :func:`fast_rollout` / :func:`fast_signals`,
which integrate the same closed loop as :func:`ehaarm.simulate` (:func:`closed_loop_rhs`:
plant (8), controller (18)-(30), saturation; sampled: :func:`hold_rhs` and
:func:`sample_law`) by the stage methods of :mod:`._methods`, in one flat loop of stages
(``_stage_loop``), and return the same metrics; :data:`METRIC_FIELDS` (what a sweep stores
per sample) and :func:`cast_floats` (a float32 sweep's inputs).

- **Fixed steps**: by default Carpenter & Kennedy's five-stage, fourth-order low-storage
  Runge-Kutta method ("ck45") at ``dt`` = 1/1200 s (12 steps per 10 ms save step);
  classical RK4 ("rk4") is the alternative. The loop's fastest modes are the pressure loop
  (C3 = 2000 1/s), the friction tanh near zero speed and the end-stop contact, so the step
  is bounded by stability on the negative real axis: |lambda dt| < 2.79 for RK4 and < 4.66
  for ck45. docs/performance.md gives the measured accuracy against float64 RK4 at a small
  step.
- **Only metrics leave the device**: the state is integrated in a ``lax.scan`` that keeps
  the save-grid signals the metrics need (error, currents, envelope margin, contact
  torque), never the controller state.
- **Status** as in :func:`ehaarm.simulate`: a step that produces a non-finite state, or
  (for the backstepping controllers) an error on or outside the PPC envelope, stops the
  sample there (its state is frozen, later saved times are invalid). Fixed steps never
  give SOLVER.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._control._ppc import envelope, envelope_margin
from .._errors import EhaarmError, is_real_number
from .._model import area_ratio, contact_torque, read_pressure
from .._units import P_SCALE
from ._link import (
    check_pade_step,
    check_valve_step,
    delay_line,
    delay_periods,
    pade_delay,
    read_sensors,
    sample_law,
    valve_hold_start,
    valve_resolved,
    varied_delay_steps,
)
from ._methods import stage_method
from ._metrics import metrics
from ._rhs import closed_loop_rhs, hold_rhs, plant_extras
from ._rollout import (
    ENVELOPE,
    NONFINITE,
    OK,
    Rollout,
    all_finite,
    step_status,
    where_advanced,
    whole_steps,
)
from ._signals import Signals, law_signals

DEFAULT_STEP = 1 / 1200
"""The fixed engine's step [s] (12 steps per 10 ms save step)."""

CYLINDER_STEP = 1 / 4800
"""The fixed engine's largest step [s] under continuous control on a plant with a supply
pressure (``Hydraulics``): there the plant's valve passes more flow per mA than the law's
nominal a0 assumes (4.8 times at 50 bar, 6.8 at 100 bar with the default cylinder), so a
backstepping law's pressure loop, C3 = 2000 1/s on its own model, closes at about 1e4 1/s.
Measured on sim-uncertain's TBC at 100 bar over 2 s: at 1/1200 s the RMS error is 3-27 % off
the adaptive solve's, at 1/4800 s within 2e-6. (Sampled laws hold their current over each
period: their plants need no smaller step.)"""


def default_step(continuous: bool, supply: bool, valve_hz: float | None = None) -> float:
    """The fixed engine's step [s] for a run under continuous (or sampled) control on a
    plant with (or without) a supply pressure: :data:`CYLINDER_STEP` for continuous control
    with a supply, :data:`DEFAULT_STEP` otherwise; under continuous control behind a servo
    valve of ``valve_hz`` [Hz] (the fastest, for a range) halved until it resolves the
    valve's spool (:func:`check_valve_step`), so that it still divides a 10 ms save step."""
    step = CYLINDER_STEP if continuous and supply else DEFAULT_STEP
    if continuous and valve_hz is not None:
        while not valve_resolved(valve_hz, step):
            step /= 2.0
    return step


@dataclasses.dataclass(frozen=True)
class FastSolver:
    """Fixed-step integration of the sweep.

    Attributes:
        dt: step [s]; None (a sweep's, :class:`~ehaarm.sweep.SweepConfig`): the step its
            runs need, :func:`default_step`.
        save_dt: save grid [s] (a multiple of dt).
        dtype: "float64" or "float32" (float32 traces the whole loop with 64-bit types off).
        method: "ck45" (default: Carpenter-Kennedy's five-stage, fourth-order, low-storage
            method, stable to |lambda dt| < 4.66 on the negative real axis), "rk4"
            (classical, < 2.79), or "rkcS" (S-stage, second-order Runge-Kutta-Chebyshev,
            :func:`rkc_rows`, stable to about 0.65 S^2). rkcS is for plants whose fastest
            real mode exceeds ck45's interval at the chosen step: choose S with
            0.65 S^2 > |lambda dt| (rkc5 at 1/1200 s covers |lambda| up to about 1.9e4 1/s
            at ck45's cost per step). Being second order, it is less accurate than ck45 on
            the nominal plants (see docs/performance.md).
    """

    dt: float | None = DEFAULT_STEP
    save_dt: float = 0.01
    dtype: str = "float32"
    method: str = "ck45"

    def __post_init__(self):
        for name in ("save_dt", "dt"):
            v = getattr(self, name)
            if (v is not None or name == "save_dt") and not is_real_number(v):
                raise EhaarmError(f"{name} must be a number of seconds, got {v!r}")
        if not (self.save_dt > 0 and math.isfinite(self.save_dt)):
            raise EhaarmError(f"save step must be a positive number of seconds, got {self.save_dt}")
        if self.dt is None:  # (a sweep's: the step its runs need, default_step)
            return
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise EhaarmError(f"step dt must be a positive number of seconds, got {self.dt}")
        whole_steps(self.save_dt, self.dt, "the save step", "the step dt")
        if self.dtype not in ("float64", "float32"):
            raise EhaarmError(f"dtype must be float64 or float32, got {self.dtype!r}")
        stage_method(self.method)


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
    Their shape annotations say so: a per-joint argument is ``"2 *#batch"``, a per-sample
    scalar ``"*#batch"`` (trailing batch axes, broadcastable), and they are checked in
    both layouts.
    """

    def call(batch, batched, args):
        def to_last(a, b):
            return jnp.moveaxis(a, 0, -1) if b else jnp.asarray(a)[..., None]

        args = jax.tree_util.tree_map(to_last, tuple(args), tuple(batched))
        with jax.numpy_rank_promotion("allow"):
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


def fast_rollout(
    plant,
    controller,
    demand,
    q0,
    umax,
    t1: float,
    solver: FastSolver,
    stop: bool | None = None,
    *,
    trajectory: bool = False,
    sample_period: float | None = None,
):
    """One closed-loop rollout by fixed steps (``solver.method``) on the core's
    ``closed_loop_rhs``, returning
    (Metrics, status, t_stop); jit/vmap-able. Same state layout, saturation, signals and
    metrics as :func:`ehaarm.simulate` + :func:`ehaarm.signals` + :func:`ehaarm.metrics`.
    Under ``vmap`` the whole time loop runs once on the batch, laid out batch-last (see
    :func:`batch_last`), for a controller that declares ``batch_last_safe`` (see
    :class:`ehaarm.AbstractController`); any other controller runs per sample under
    plain ``vmap``.
    With ``trajectory`` a fourth item holds the save grid as the arrays of a trajectory file
    (``t``, ``q``, ``qdot``, ``p_L``, ``q_d``, ``u``, ``u_cmd``, ``e``, ``bound_lo``,
    ``bound_hi``, ``tau_contact``, and ``q_meas`` with sensors or a delay; the ANNC's weights
    are not kept on this path).
    ``sample_period`` T runs the controller sampled, as ``simulate(..., sample_period=T)``
    does (zero-order hold; T a whole number of steps dt, the save step a whole number of
    periods)."""
    roll, sig = fast_signals(
        plant,
        controller,
        demand,
        q0,
        umax,
        t1,
        solver,
        stop,
        sample_period=sample_period,
        with_demand=trajectory,
    )
    m = metrics(roll, sig, umax)
    if not trajectory:
        return m, roll.status, roll.t_stop

    lo, hi = jax.vmap(lambda t: envelope(controller.ppc, t))(roll.ts)
    traj = {"t": roll.ts, "q": roll.q, "qdot": roll.qdot, "p_L": roll.p_L}
    traj.update({"bound_lo": lo, "bound_hi": hi})
    traj.update({k: getattr(sig, k) for k in ("q_d", "u", "u_cmd", "e", "tau_contact")})
    if roll.measured is not None:
        traj["q_meas"] = roll.measured[0]
    if roll.p_b is not None:  # the chambers: p_a = p_L + alpha p_b
        traj["p_b"] = roll.p_b
        traj["p_a"] = roll.p_L + area_ratio(plant) * roll.p_b
    return m, roll.status, roll.t_stop, traj


def fast_signals(
    plant,
    controller,
    demand,
    q0,
    umax,
    t1: float,
    solver: FastSolver,
    stop: bool | None = None,
    *,
    sample_period: float | None = None,
    layout: str = "auto",
    checkpoint: bool = False,
    with_demand: bool = False,
):
    """The fixed-step rollout of :func:`fast_rollout` as (:class:`ehaarm.Rollout`,
    :class:`ehaarm.Signals`) on the save grid: the signals the metrics and the tuner's cost
    read (e, u_cmd, u, margin, tau_contact; q_d with ``with_demand``; the others NaN) and
    the state (no controller state). ``layout="per-sample"`` runs the loop per sample even
    for a batch-last controller (plain ``vmap``; reverse-mode differentiation goes through
    it), and ``checkpoint`` rematerialises each save interval in the backward pass (memory:
    one carry per save interval instead of one per stage)."""
    n_save = whole_steps(t1, solver.save_dt)
    n_sub = whole_steps(solver.save_dt, solver.dt, "the save step", "the step dt")
    n_st = stage_method(solver.method).stages
    if n_st * n_sub * n_save >= 2**31:
        raise EhaarmError(f"t1 / dt = {n_sub * n_save} steps is too many; shorten t1 or raise dt")
    if layout not in ("auto", "per-sample"):
        raise EhaarmError(f"layout must be auto or per-sample, got {layout!r}")
    if sample_period is not None:
        whole_steps(solver.save_dt, sample_period, "the save step", "the sample period")
        controller = controller.sampled(float(sample_period))
    stop = controller.uses_ppc if stop is None else stop
    dtype = q0.dtype

    keep = _GRID_SIGNALS + (("q_d",) if with_demand else ())

    def loop(plant, controller, demand, q0, umax, *, batch):
        return _stage_loop(
            plant,
            controller,
            demand,
            q0,
            umax,
            batch,
            t1,
            n_save,
            n_sub,
            solver,
            stop,
            dtype,
            keep,
            sample_period,
            checkpoint,
        )

    if type(controller).batch_last_safe and layout == "auto":
        status, t_stop, xs, sig = batch_last(loop)(plant, controller, demand, q0, umax)
    else:  # per-sample layout: plain vmap batches it like any other function
        status, t_stop, xs, sig = loop(plant, controller, demand, q0, umax, batch=None)
    ts = jnp.arange(n_save + 1, dtype=dtype) * jnp.asarray(solver.save_dt, dtype)
    measured = tuple(sig.pop(k) for k in _MEASURED) if _MEASURED[0] in sig else None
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
        sample_period=sample_period,
        measured=measured,
        u_applied=None if measured is None else sig["u"],
        p_b=xs[3] if len(xs) > 3 else None,
    )
    nan = jnp.full_like(sig["e"], jnp.nan)  # signals nobody reads here: not computed
    sig = Signals(**{"q_d": nan, **sig}, bound_lo=nan, bound_hi=nan, F_hat=nan, F_true=nan)
    return roll, sig


# the save-grid signals that metrics() reads (besides tau_contact, from the plant)
_GRID_SIGNALS = ("e", "u_cmd", "u", "margin")
# and with sensors or a delay, what the sampled law read (Rollout.measured)
_MEASURED = ("q_meas", "qdot_meas", "p_meas")


def _stage_loop(
    plant,
    controller,
    demand,
    q0,
    umax,
    batch,
    t1,
    n_save,
    n_sub,
    solver,
    stop,
    dtype,
    keep=_GRID_SIGNALS,
    period: float | None = None,
    checkpoint: bool = False,
):
    """The time loop of :func:`fast_rollout` on batch-last arrays (trailing axis: batch),
    or on per-sample arrays with ``batch=None``.

    With ``period`` T (a whole number m of steps) the control is sampled as in
    :func:`ehaarm.simulate`: at the start of every m-th step (t = kT) the law runs on the
    state, its current is held for T while the stages integrate the plant alone, and its
    own state advances by a forward-Euler step of length T; the envelope is checked at the
    sample instants (and at t1), where the law is evaluated.

    Returns (status, t_stop, (q, qdot, p_L[, p_b with chambers]) on the save grid, the grid's
    signals)."""
    method = stage_method(solver.method)
    n_st = method.stages
    n_stages = n_st * n_sub * n_save  # loop iterations: one stage each
    args = (plant, controller, demand, umax)
    sampled = period is not None
    m_hold = whole_steps(period, solver.dt, "the sample period", "the step dt") if sampled else 0
    m_delay = delay_periods(plant, period)
    d_steps = varied_delay_steps(plant, period, m_delay)
    io_on = m_delay > 0 or plant.sensors is not None

    def full(a):
        return a if batch is None else jnp.broadcast_to(a, a.shape[:-1] + (batch,))

    per_sample = () if batch is None else (batch,)

    q0 = full(q0)
    zero = jnp.zeros_like(q0)
    # the solver's state of closed_loop_rhs: (q, qdot, p_L [MPa], controller state)
    ctrl0 = jax.tree_util.tree_map(full, controller.init_state(0.0, q0, zero, zero))
    y0 = (q0, zero, zero, ctrl0)
    pade = plant.delay > 0 and not sampled  # continuous control: the delay's Padé state
    if pade and plant.delay_varied is None:  # (a varied delay's range is checked by the sweep)
        check_pade_step(plant.delay, solver.dt)
    if not sampled and plant.valve is not None and not isinstance(plant.valve.hz, jax.core.Tracer):
        # (continuous control: the spool is a state; a traced frequency, the sweep checks)
        check_valve_step(np.max(np.asarray(plant.valve.hz)), solver.dt, solver.save_dt)
    # the further states (the Padé state, the chambers' p_b): a dict after the controller's
    extra = plant_extras(plant, controller, demand, umax, q0, zero, zero, ctrl0, not sampled)
    h = jnp.asarray(solver.dt, dtype)

    # One stage per loop iteration, all steps in one flat loop (see :class:`AbstractStageMethod`). Measured on
    # one core (TBC, blocks of 128, per step against four evaluations of the vector field
    # in a plain loop): the four RK4 stages written out in one loop body cost 2.5x (1.7x
    # with the state split into per-joint scalars, the previous version), because XLA
    # fused the stages into each other (duplicated work, layout copies); this flat stage
    # loop costs 1.4x, and the same loop nested inside a loop over save intervals 1.9x.
    # The save grid is written from inside the flat loop by a lax.cond whose predicate
    # depends on the iteration number only.
    coef = jnp.asarray(method.rows, dtype)

    def outside(t, y):
        # NaN-safe: a non-finite q gives a NaN margin, which is not "outside"
        return envelope_margin(controller.ppc, t, y[0] - demand(t)) <= 0

    def save(y, t, io=None, k=None):
        """The save row of the closed-loop state y at t (with sensors or a delay: sample k,
        io = (previous measured angle, delay buffer)): the state and the grid's signals."""
        p_L = y[2] * P_SCALE
        p_b = y[4].get("p_b") if len(y) > 4 else None
        # the load pressure the law reads (with chambers: ``read_pressure``)
        p_seen = read_pressure(plant, p_L, None if p_b is None else p_b * P_SCALE)
        seen = read_sensors(plant, k, period, y[0], y[1], p_seen, io[0], batch) if io_on else None
        _, s = law_signals(controller, demand, umax, t, y[0], y[1], p_seen, y[3], seen)
        if io_on:
            s["u"], _ = delay_line(io[1], s["u"], d_steps)
            s.update(zip(_MEASURED, seen))
        if pade:
            s["u"] = pade_delay(plant, y[4]["pade"], s["u"], umax)[0]
        sig = {k: s[k] for k in keep + (_MEASURED if io_on else ())}
        sig["tau_contact"] = contact_torque(plant.stops, y[0], y[1])
        return (y[0], y[1], p_L) + (() if p_b is None else (p_b * P_SCALE,)), sig

    def sample(c):
        """At t = kT: the envelope check, the law's held current and its state's Euler step.
        The stages integrate the plant alone, (q, qdot, p_L); the controller state is
        constant over the hold, so it rides in the carry beside the held current instead
        of through the stage registers (for the ANNC, its weights are most of the state)."""
        y, ys, out, u_held, ctrl, io, e_prev, t, k = c
        full_y = y + (ctrl,)
        if stop:
            out = out | outside(t, full_y)
        law, u, io, _ = sample_law(
            plant, controller, demand, umax, k, t, period, y, ctrl, io, d_steps, batch
        )
        ctrl = jax.tree_util.tree_map(lambda a, da: a + period * da, ctrl, law.state_dot)
        e0 = valve_hold_start(plant, period, u_held, e_prev, u)
        return y, y, out, u, ctrl, io, e0, t, k

    def stage(carry, j):
        """One stage of the loop, on the carry (y, Y_s, acc, status, t_stop, out, k_0,
        [held current])."""
        y, ys, acc, status, t_stop, out, f0, *held = carry
        s = j % n_st
        t = (j // n_st).astype(dtype) * h  # the step's start
        last = s == n_st - 1
        c_s, t_next = method.times(coef[s])
        if sampled:
            k_sample = (j // n_st) // m_hold
            y, ys, out, u_held, ctrl, io, e0, *_ = jax.lax.cond(
                (s == 0) & ((j // n_st) % m_hold == 0),
                sample,
                lambda c: c,
                (y, ys, out, *held, t, k_sample),
            )
            held = [u_held, ctrl, io, e0]
            # the valve's current at the stage's time, s into the hold that began at k T
            s_hold = t + c_s * h - (k_sample * m_hold).astype(dtype) * h
            k = hold_rhs(plant, t + c_s * h, ys, u_held, e0, s_hold)
        else:
            k = closed_loop_rhs(t + c_s * h, ys, args)
        y_new, ys, acc, f0 = method.stage(s, coef[s], last, h, y, ys, acc, f0, k)
        if stop and not sampled:
            # A step whose stages leave the envelope is a violation even if it then
            # overflows: the law is undefined outside (in float32 the clamped transform
            # (12) reaches log(0) there), so the stage states are checked too.
            out = out | outside(t + t_next * h, ys)

        # The end of a step, as a branch (batch-last, so no vmap turns it into a select):
        # the other stages skip the finiteness check and the update of the committed state.
        def end_of_step(c):
            y, status, t_stop, out, acc = c
            finite = all_finite((y_new, *held[1:2]), batch_last=batch is not None)
            new = jnp.where(out, ENVELOPE, jnp.where(finite, OK, NONFINITE))
            status, t_stop, advance = step_status(status, new, t, t_stop)
            y = where_advanced(advance, y, y_new)
            if method.resets:
                acc = jax.tree_util.tree_map(jnp.zeros_like, acc)
            return y, status, t_stop, jnp.zeros_like(out), acc

        y, status, t_stop, out, acc = jax.lax.cond(
            last, end_of_step, lambda c: c, (y, status, t_stop, out, acc)
        )
        return (y, ys, acc, status, t_stop, out, f0, *held)

    buf0 = jnp.zeros((m_delay,) + q0.shape, dtype) if m_delay else None
    y_save0 = y0 + ((extra,) if extra else ())  # (sampled: the chambers' p_b only)
    row0 = (
        save(y_save0, jnp.asarray(0.0, dtype), (q0, buf0), 0)
        if io_on
        else save(y_save0, jnp.asarray(0.0, dtype))
    )
    # sampled: the stage registers hold the plant's state only (with the chambers' p_b
    # after p_L); the held current and the controller state follow them in the carry
    if sampled:
        y_int = y0[:3] + ((extra["p_b"],) if extra else ())
    else:
        y_int = y0 + ((extra,) if extra else ())
    carry0 = (
        y_int,
        y_int,
        jax.tree_util.tree_map(jnp.zeros_like, y_int),
        jnp.full(per_sample, OK, jnp.int32),
        jnp.full(per_sample, t1, dtype),
        jnp.zeros(per_sample, bool),
        method.init_k0(y_int),
        *(
            [jnp.zeros_like(q0), ctrl0, (q0, buf0), None if plant.valve is None else (zero, zero)]
            if sampled
            else []
        ),
    )

    def state(carry):
        """The committed closed-loop state (q, qdot, p_L, controller state) of a carry."""
        if not sampled:
            return carry[0]
        chambers = ({"p_b": carry[0][3]},) if len(carry[0]) > 3 else ()
        return carry[0][:3] + (carry[8],) + chambers

    def save_carry(carry, i_save):
        """The save row at save instant i_save of a carry (sampled with sensors or a delay:
        also what the law reads there and the current applied)."""
        t = i_save.astype(dtype) * jnp.asarray(solver.save_dt, dtype)
        if not io_on:
            return save(state(carry), t)
        return save(state(carry), t, carry[9], i_save * (per_save // (n_st * m_hold)))

    per_save = n_st * n_sub
    if checkpoint:
        # For reverse mode: one scan over the save intervals whose body (a scan over the
        # interval's stages) is rematerialised, so the backward pass stores the carry
        # once per save interval instead of once per stage; the grid rows are its outputs.
        @jax.checkpoint
        def interval(carry, i):
            carry, _ = jax.lax.scan(
                lambda c, j: (stage(c, j), None), carry, i * per_save + jnp.arange(per_save)
            )
            return carry, save_carry(carry, i + 1)

        carry, rows = jax.lax.scan(interval, carry0, jnp.arange(n_save, dtype=jnp.int32))
        xs, sig = jax.tree_util.tree_map(lambda a, r: jnp.concatenate([a[None], r]), row0, rows)
    else:
        # One stage per iteration, all steps in one flat loop (see above); the save grid
        # is written from inside it by a branch on the iteration number only.
        def flat(c, j):
            carry, grid = c
            carry = stage(carry, j)
            i_save = (j + 1) // per_save

            def write(g):
                row = save_carry(carry, i_save)
                return jax.tree_util.tree_map(
                    lambda buf, v: jax.lax.dynamic_update_index_in_dim(buf, v, i_save, 0), g, row
                )

            return (carry, jax.lax.cond((j + 1) % per_save == 0, write, lambda g: g, grid)), None

        grid0 = jax.tree_util.tree_map(
            lambda v: jnp.zeros((n_save + 1,) + v.shape, v.dtype).at[0].set(v), row0
        )
        (carry, (xs, sig)), _ = jax.lax.scan(
            flat, (carry0, grid0), jnp.arange(n_stages, dtype=jnp.int32)
        )
    y, status, t_stop = state(carry), carry[3], carry[4]
    if sampled and stop:  # the last sample instant, t1, is checked like every other one
        t_end = jnp.asarray(t1, dtype)
        end_bad = (status == OK) & outside(t_end, y)
        status = jnp.where(end_bad, ENVELOPE, status).astype(jnp.int32)
        t_stop = jnp.where(end_bad, t_end, t_stop)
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
"""The :class:`~ehaarm.Metrics` fields that a sweep stores per sample (with ``status`` and
``t_stop``) and that a replay compares with the sweep's values."""


def cast_floats(tree, dtype):
    """``tree`` with every floating-point array as ``dtype`` (a float32 sweep casts its
    controller, demand, start and plants once, before tracing)."""
    return jax.tree_util.tree_map(
        lambda a: jnp.asarray(np.asarray(a), dtype) if eqx.is_inexact_array(a) else a, tree
    )
