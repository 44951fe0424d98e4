"""The command link between the law and the valve, and what the law reads:

- the plant's transport delay: under continuous control the first-order Padé state
  (:func:`pade_delay`, :func:`pade_start`; :func:`check_pade_step`: a fixed step resolves
  it), under sampled control a line of whole sample periods (:func:`delay_periods`,
  :func:`delay_line`, :func:`varied_delay_steps`); :func:`check_delay_horizon`: a delay
  shorter than the run;
- the sensors' read at a sample instant (:func:`read_sensors`: ``Plant.sensors``);
- the zero-order hold of a sampled law's current and the servo valve's dynamics over it
  (:func:`valve_hold_start`, :func:`valve_current`: ``Plant.valve``); under continuous
  control the valve's spool is a state of the solver (``Valve.rate``;
  :func:`check_valve_step`: a fixed step resolves it);
- :func:`sample_law`: one sample instant of a sampled law (read, law, saturation, delay
  line), shared by the adaptive path and the fast loop.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from .._errors import EhaarmError
from .._model import Hydraulics, Plant, Sensors, Valve, read_pressure, switched_off_stops
from .._units import P_SCALE
from ._rollout import whole_steps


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


def check_delay_horizon(delay: float, t1: float, name: str = "the delay") -> None:
    """One line if a transport delay is not shorter than the run: its valve would never get
    a command (``name``: the delay's name in the message)."""
    if delay >= t1:
        raise EhaarmError(
            f"{name} {delay:g} s is not shorter than the run ({t1:g} s): the valve would never "
            "get a command; choose a delay below the horizon"
        )


def delay_periods(plant: Plant, period: float | None) -> int:
    """The plant's transport delay as a whole number of sample periods (0 without one,
    and under continuous control, where :func:`pade_delay` approximates it); an
    :class:`EhaarmError` for a delay that is not a whole number of periods, and for sensors
    under continuous control (they live on a digital controller's sample instants)."""
    if period is None:
        if plant.sensors is not None:
            raise EhaarmError(
                "Plant.sensors (sensor noise and encoder quantisation) need sampled control: "
                "give a sample period"
            )
        return 0
    if plant.delay == 0:
        return 0
    return whole_steps(plant.delay, period, "Plant.delay", "the sample period")


def read_sensors(plant: Plant, k, period, q, qdot, p_L, q_prev, batch=None):
    """What the sampled law reads at sample k: (q, qdot, p_L) without ``plant.sensors``,
    else ``Sensors.read`` (``batch``: the batch size of batch-last arrays)."""
    sen = plant.sensors
    if sen is None:
        return q, qdot, p_L
    if batch is None:
        seen = sen.read(k, period, q, p_L, q_prev)
    else:
        sen = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, a.shape[:-1] + (batch,)), sen)
        seen = jax.vmap(lambda s, x, p, xp: s.read(k, period, x, p, xp), in_axes=-1, out_axes=-1)(
            sen, q, p_L, q_prev
        )
    on = sen.on > 0  # off (``Sensors.on`` 0): the true state, as without sensors
    return tuple(jnp.where(on, m, x) for m, x in zip(seen, (q, qdot, p_L)))


# The delay line of a sampled run's program holds this many periods at least (a multiple of
# it for longer delays), so that runs with delays up to it share one program.
DELAY_LINE_PERIODS = 8


def superset_plant(plant: Plant, period: float | None) -> Plant:
    """``plant`` with the options that are data in a scenario run's program present, those it
    lacks switched off by their values: end stops that no joint reaches
    (:func:`~ehaarm._model.switched_off_stops`) and, under sampled control at ``period``
    [s], the static valve (``Valve.hz = inf``), the true state (``Sensors.on = 0``), a delay
    of 0 on a delay line of :data:`DELAY_LINE_PERIODS` (``Plant.delay_varied``) and, without
    chambers, the paper's load pressure (``Hydraulics.supply = inf``). Each switched-off
    option computes what its absence does, so the run is the same to rounding (the stops:
    bit for bit), and runs that differ in these options or their values share one compiled
    program. (Chambers add a state, as does the valve's spool under continuous control: they
    stay programs of their own. Under continuous control the supply stays one too: there
    the switched-off supply moves an adaptive solve's steps by rounding, which a run that
    meets the stops carries to about 1e-5 of its velocity.)"""
    changes = {}
    if plant.stops is None:
        changes["stops"] = switched_off_stops()
    if period is not None:
        m = delay_periods(plant, period)
        if plant.delay_varied is None:
            line = -(-max(m, 1) // DELAY_LINE_PERIODS) * DELAY_LINE_PERIODS
            changes["delay"] = line * period
            changes["delay_varied"] = jnp.asarray(m * period, dtype=float)
        if plant.hydraulics is None:
            changes["hydraulics"] = Hydraulics(supply=jnp.inf)
        if plant.valve is None:
            changes["valve"] = Valve(hz=jnp.inf)
        if plant.sensors is None:
            changes["sensors"] = Sensors(on=0.0)
    return dataclasses.replace(plant, **changes)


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


def check_pade_step(
    delay: float, dt: float, fix: str | None = None, save_dt: float = 0.01, what: str = ""
) -> None:
    """One line if the fixed step ``dt`` does not resolve the Padé state of a
    continuous-control delay (``pade_delay``, pole -2 / delay): the step must keep
    |lambda dt| <= 1, i.e. delay >= 2 dt. (Stability alone would allow 2.3 times more with
    ck45, but at |lambda dt| = 1.67 the applied current's integral of u^2 is 9.7 % off on
    sim-uncertain's TBC with 1 ms of delay; at 0.83, 1.2 %; at 0.42, 0.05 %.) ``fix``: how
    to mend it (default: a --dt that divides the save step ``save_dt`` and resolves it, or a
    longer delay); ``what``: the delay's name in the message (default: "a delay of D s")."""
    if delay < 2.0 * dt * (1 - 1e-9):
        if fix is None and delay > 0:
            n = math.ceil(save_dt / (delay / 2.0) - 1e-9)  # steps per save step
            fix = f"use a step (dt) of {save_dt:g}/{n} or a longer delay"
        elif fix is None:
            fix = f"raise it to {2.0 * dt:.4g} s or more"
        raise EhaarmError(
            f"{what or f'a delay of {delay:g} s'} under continuous control (a Padé state with "
            f"pole 2 / delay) needs delay >= 2 dt = {2.0 * dt:.4g} s at the fixed step "
            f"{dt:.4g} s; {fix}"
        )


# A fixed step resolves the continuous-control valve's spool when omega dt is at most this
# (omega = 2 pi hz). Measured in float64 against the adaptive solve over 5 s: the angles of
# sim-uncertain's TBC behind a 100 Hz valve, where the spool rings against the saturation,
# within 4.9e-3 deg at omega dt = 0.26 (1/2400 s); behind 200 and 300 Hz within 3.3e-4 deg
# at 0.26-0.39 (1/4800 s); sim-tbc's TBC and ANNC behind 300 Hz and 1 kHz within 3.2e-5 deg.
VALVE_STEP_BOUND = 0.5


def valve_resolved(hz: float, dt: float) -> bool:
    """Whether the fixed step ``dt`` resolves a continuous-control valve of ``hz`` [Hz]:
    2 pi hz dt <= :data:`VALVE_STEP_BOUND` (always for the static valve, hz = inf)."""
    return not math.isfinite(hz) or 2.0 * math.pi * hz * dt <= VALVE_STEP_BOUND * (1 + 1e-9)


def check_valve_step(hz, dt: float, save_dt: float = 0.01, what: str = "") -> None:
    """One line if the fixed step ``dt`` does not resolve the spool of a servo valve of
    natural frequency ``hz`` [Hz] under continuous control: 2 pi hz dt must be at most
    :data:`VALVE_STEP_BOUND`; the message names a step that divides the save step
    ``save_dt`` and does (``what``: the valve's name, default "a valve of H Hz")."""
    hz = float(hz)
    if not valve_resolved(hz, dt):
        n = math.ceil(save_dt * 2.0 * math.pi * hz / VALVE_STEP_BOUND - 1e-9)
        raise EhaarmError(
            f"{what or f'a valve of {hz:g} Hz'} under continuous control needs a fixed step of "
            f"at most {VALVE_STEP_BOUND:g} / (2 pi hz) = {VALVE_STEP_BOUND / (2 * math.pi * hz):.3g}"
            f" s, not {dt:.4g} s; use a step (dt) of {save_dt:g}/{n}, a slower valve, or "
            "sampled control, where the valve is integrated exactly over each hold"
        )


def sample_law(plant: Plant, controller, demand, umax, k, t, period, x, c, io, steps, batch=None):
    """The sampled law at sample k (time t = kT) on the plant's state x = (q, qdot,
    p_L / 1e6[, p_b / 1e6 with chambers]) and its own state c: what it reads (``Plant.sensors``,
    ``read_pressure``), its output, and its saturated current through the delay line
    (``steps``: a varied delay, :func:`varied_delay_steps`); io = (the previous measured
    angle, the delay buffer). Returns (the law's output, the current the valve gets, the
    next io, the reading (q_m, qdot_m, p_m)); ``batch``: as in :func:`read_sensors`."""
    q, qdot, p_mpa = x[:3]
    q_prev, buf = io
    p_seen = read_pressure(plant, p_mpa * P_SCALE, x[3] * P_SCALE if len(x) > 3 else None)
    seen = read_sensors(plant, k, period, q, qdot, p_seen, q_prev, batch)
    out = controller(t, *seen, c, demand)
    u, buf = delay_line(buf, jnp.clip(out.u, -umax, umax), steps)
    return out, u, (seen[0], buf), seen
