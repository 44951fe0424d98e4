"""The hydraulics beyond the paper's load-pressure model (2)-(3) and the third row of
(8), for the simulated plant only (no controller model contains them): the
valve-controlled cylinder as the hydraulics field models it (:class:`Hydraulics`), with
the supply and its build-up, the valve's four orifices rated by their flow, the piston
flow of a moving rod, chamber volumes that follow the stroke (:func:`stroke_position`)
and the leakages: the load pressure of a symmetric cylinder (:func:`load_pressure_rate`)
or the two chamber pressures of single-rod cylinders (:func:`area_ratio`,
:func:`chamber_start`, :func:`chamber_rates`), the pressure the law reads
(:func:`read_pressure`), the linearisation that gives (2)'s a0 and b0
(:func:`valve_linearisation`), the flow limit of a demand (:func:`deliverable_speed`) and
the largest rod the bore allows (:func:`rod_limit`).

The functions of the cylinder take the whole plant (a :class:`~ehaarm.Plant` with
``hydraulics``), its hydraulics and its actuators' geometry; ``Plant`` itself is defined
above this module (``_plant``), so they do not name its type."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from .._errors import EhaarmError
from .._units import DEG
from ._actuator import ActuatorParams, cylinder_length, force_arm
from ._arm import JOINT_RANGE_DEG
from ._fields import array_field, as_float_array
from ._valve import valve_drive

STROKE_M = 0.080
"""The cylinders' stroke [m] (UG1511R25/16-80: 25 mm of bore, 16 mm of rod, 80 mm of stroke)."""

# The regularisation of the orifice's square root, as a fraction of the supply pressure.
ORIFICE_DELTA = 1e-2

CAVITATION_BAND = 0.5e5
"""The band [Pa] above ``Hydraulics.cavitation`` over which a falling chamber pressure is
throttled to a stop (:func:`cavitation_throttle`)."""

PRESSURE_READINGS = ("force", "difference")
"""What a law reads as the load pressure of single-rod cylinders (``Hydraulics.reading``):
the force's p_a - alpha p_b, or the transducers' difference p_a - p_b."""


def _reading_index(x):
    """``Hydraulics.reading`` as its index in PRESSURE_READINGS (a name, or the index)."""
    if isinstance(x, str):
        if x not in PRESSURE_READINGS:
            raise EhaarmError(
                f"Hydraulics.reading must be one of {', '.join(PRESSURE_READINGS)}, got {x!r}"
            )
        x = PRESSURE_READINGS.index(x)
    return as_float_array(x)


class Hydraulics(eqx.Module):
    """The valve-controlled cylinder, for the simulated plant only (no controller model
    contains it): ``Plant.hydraulics=None``, or ``supply = inf`` without a rod, is the
    paper's load-pressure model (2)-(3), p_L' = K_sv a0 u - b0 p_L.

    The model is the standard one of Merritt (*Hydraulic Control Systems*, 1967, ch. 5) and
    Jelali & Kroll (*Hydraulic Servo-systems*, 2003, ch. 3): per joint a critically lapped,
    matched and symmetric four-way servo valve meters the supply line (pressure P) into one
    chamber and the other chamber to tank (pressure p_T), by the sign of the current u
    [mA]. Each of its metering lands passes Q = K_v u r(drop), the signed square root of
    the pressure drop over it, with the coefficient fixed from the valve's rated flow Q_n at
    its rated current i_n and rated drop dp_n over the whole valve (two lands in series),
    K_v = Q_n / (i_n sqrt(dp_n / 2)): a higher supply gives more flow. Each chamber's
    continuity equation, with its volume at the rod's stroke position y
    (:func:`stroke_position`, y' = l(q) qdot) plus its dead volume V_0 (line and port), is

        (V_a / beta) p_a' = Q_a - C_in (p_a - p_b) - C_ex (p_a - p_T) - A_a y',
        (V_b / beta) p_b' = Q_b + C_in (p_a - p_b) - C_ex (p_b - p_T) + A_b y',

    V_a = V_0 + A_a y, V_b = V_0 + A_b (L - y), with the bore side a of area A_a = A_p and
    the annulus b of A_b = alpha A_p, C_in the internal leakage across the piston and C_ex
    the external one of each chamber. For u >= 0, Q_a = K_v u r(P - p_a) and Q_b = -K_v u
    r(p_b - p_T); for u < 0, Q_a = K_v u r(p_a - p_T) and Q_b = -K_v u r(P - p_b).

    Single-rod cylinders (``rod``, the rod's diameter; the bench's UG1511R25/16-80: 25 mm of
    bore, 16 mm of rod, alpha = 0.59) keep both chamber pressures: the state is the force's
    load pressure p_L = p_a - alpha p_b (the arm's equation (5) takes A_p p_L) and p_b
    (:func:`chamber_rates`). A symmetric cylinder (``rod=None``) keeps only p_L, in
    Merritt's load-pressure form at mid-stroke, V_t = 2 V_0 + A_p L, C_tl = C_in + C_ex / 2
    (:func:`load_pressure_rate`):

        (V_t / 4 beta) p_L' = K_v u r((P - p_T - sgn(u) p_L) / 2) - C_tl p_L - A_p y'.

    Linearised at rest with the piston blocked this is (2): a0 K_sv = 4 beta K_q / V_t and
    b0 = 4 beta (K_c + C_tl) / V_t, K_q and K_c the valve's flow gain and flow-pressure
    coefficient at the operating point (:func:`valve_linearisation`); a controller keeps
    the paper's a0 and b0, which the plant no longer uses.

    ``r(D) = sqrt(p_s) z (z^2 + d^2)^(-1/4) / (1 + d^2)^(-1/4)``, z = D / p_s, d =
    ``ORIFICE_DELTA``: the signed square root, smooth through a zero drop (so fixed steps
    and gradients pass through), equal to sqrt(D) within 1e-4 for |D| > p_s / 2; a load
    that overruns the valve pushes oil back into the supply line instead of stopping the
    model.

    Cavitation (single-rod chambers): oil cannot be stretched below its vapour pressure; a
    chamber that the rod expands faster than the valve fills releases air and vapour instead.
    A falling chamber pressure is throttled smoothly to a stop at ``cavitation`` (its rate
    times the smoothstep of (p - cavitation) / CAVITATION_BAND, 0.5 bar), a rising one is
    not (the cavity's collapse, which delays a real chamber's rise, is not modelled). Above
    ``cavitation`` + 0.5 bar the chambers are the continuity equations above.

    Supply build-up: the bench's pump and accumulators take "approximately 2-5 s" (V-A).
    With ``rise`` > 0 the supply line's pressure rises linearly from tank pressure, P(t) =
    p_T + (p_s - p_T) min(1, t / rise): no flow before the pump has built pressure.

    The default values: the stroke (80 mm), bore and rod are the cylinders' model code's;
    beta is Merritt's design value (1e5 psi, with entrained air and hoses; plausible 0.3-1.4
    GPa); the rated flow (4 L/min at 20 mA and 70 bar over the valve, the usual rating
    point of two-stage servo valves; plausible 2-30 L/min), the dead volume (1e-5 m^3 per
    chamber: 0.3 m of 6.5 mm line; plausible 0.2-4e-5) and the internal leakage (2e-13
    m^3/(s Pa): 0.06 L/min at 50 bar; plausible 0-1e-12) are assumptions, for no data sheet
    is at hand; a rod seal leaks nothing that matters (C_ex = 0). docs/model.md gives the
    a0 and b0 they imply, the poles along the stroke and the flow the demands need.

    Attributes:
        supply: p_s [Pa], > 0 (the bench's pump gives 50 bar; inf without a rod: the paper's
            model).
        rise: the build-up time [s], >= 0 (``--supply-rise``; 0: p_s from t = 0).
        rod: the cylinders' rod diameter [m] (``--rod-mm``; > 0, the command line keeps it
            to an annulus of at least MIN_AREA_RATIO of the bore); None: a symmetric
            cylinder.
        tank: the return pressure p_T [Pa], >= 0 and below the supply.
        beta: the effective bulk modulus [Pa], > 0.
        stroke: L, the cylinders' stroke [m], longer than the travel the joint ranges use
            (74.6 and 71.4 mm).
        dead: V_0, each chamber's volume at its end of the stroke (line, port) [m^3], > 0.
        rated_flow: Q_n [m^3/s], > 0; rated_current: i_n [mA], > 0; rated_drop: dp_n [Pa],
            > 0, over the whole valve.
        leak_in, leak_ex: C_in and C_ex [m^3/(s Pa)], >= 0.
        cavitation: the chamber pressure at which oil cavitates [Pa, gauge like all the
            pressures here]: -1 bar, 0 bar absolute with tank at atmospheric pressure; at
            least CAVITATION_BAND below tank.
        reading: what a law reads as the load pressure of single-rod cylinders: "force"
            (p_a - alpha p_b, the force's; the default) or "difference" (the transducers'
            p_a - p_b, as the paper's Fig. 20 plots it). Kept as its index in
            PRESSURE_READINGS, 0 or 1, the share of p_b's (1 - alpha) p_b that the law
            reads less (:func:`read_pressure`), so that both readings run in one compiled
            program; :attr:`reading_name` gives the name.
    """

    supply: Float[ArrayLike, "*#batch"] = array_field(5.0e6)
    rise: Float[ArrayLike, "*#batch"] = array_field(0.0)
    rod: Float[ArrayLike, "*#batch"] | None = eqx.field(
        converter=lambda x: None if x is None else as_float_array(x), default=None
    )
    tank: Float[ArrayLike, "*#batch"] = array_field(0.0)
    beta: Float[ArrayLike, "*#batch"] = array_field(6.9e8)
    stroke: Float[ArrayLike, "*#batch"] = array_field(STROKE_M)
    dead: Float[ArrayLike, "*#batch"] = array_field(1.0e-5)
    rated_flow: Float[ArrayLike, "*#batch"] = array_field(4.0e-3 / 60.0)
    rated_current: Float[ArrayLike, "*#batch"] = array_field(20.0)
    rated_drop: Float[ArrayLike, "*#batch"] = array_field(7.0e6)
    leak_in: Float[ArrayLike, "*#batch"] = array_field(2.0e-13)
    leak_ex: Float[ArrayLike, "*#batch"] = array_field(0.0)
    cavitation: Float[ArrayLike, "*#batch"] = array_field(-1.0e5)
    reading: Float[ArrayLike, "*#batch"] = eqx.field(converter=_reading_index, default="force")

    def __check_init__(self):
        names = [f for f in _POSITIVE + _NONNEGATIVE if getattr(self, f) is not None]
        checked = [*names, "cavitation", "reading"]
        if any(isinstance(getattr(self, f), jax.core.Tracer) for f in checked):
            return
        index = jax.device_get(self.reading)
        if not np.isin(index, (0.0, 1.0)).all():
            raise EhaarmError(
                f"Hydraulics.reading must be one of {', '.join(PRESSURE_READINGS)} (or its "
                f"index, 0 or 1), got {index}"
            )
        p_s = jax.device_get(self.supply)
        if not (p_s > 0).all():
            raise EhaarmError(f"supply pressure must be a positive number of Pa, got {p_s}")
        if self.rod is not None and not math.isfinite(float(p_s.max())):
            raise EhaarmError(f"chambers (a rod) need a finite supply pressure, got {p_s} Pa")
        if not math.isfinite(float(p_s.max())) and jax.device_get(self.rise).any():
            raise EhaarmError(
                f"a supply build-up (rise {jax.device_get(self.rise)} s) needs a finite supply "
                "pressure"
            )
        if index.any() and self.rod is None:
            raise EhaarmError(
                "Hydraulics.reading='difference' reads two chamber pressures: give the "
                "single-rod cylinders their rod"
            )
        for name in names:
            v = jax.device_get(getattr(self, name))
            bad = not (v > 0).all() if name in _POSITIVE else not (v >= 0).all()
            if bad or (name != "supply" and not math.isfinite(float(np.max(v)))):
                what = "> 0" if name in _POSITIVE else ">= 0"
                raise EhaarmError(
                    f"Hydraulics.{name} must be a finite number {what} ({_UNITS[name]}), got {v}"
                )
        cav = jax.device_get(self.cavitation)
        if not (
            np.isfinite(cav).all() and (cav + CAVITATION_BAND <= jax.device_get(self.tank)).all()
        ):
            raise EhaarmError(
                f"Hydraulics.cavitation must be a finite pressure at least {CAVITATION_BAND:g} "
                f"Pa below tank ({jax.device_get(self.tank)} Pa), got {cav}"
            )
        if not (jax.device_get(self.tank) < p_s).all():
            raise EhaarmError(
                f"Hydraulics.tank ({jax.device_get(self.tank)} Pa) must lie below the supply "
                f"({p_s} Pa)"
            )

    @property
    def reading_name(self) -> str:
        """The name of :attr:`reading`, "force" or "difference" (of concrete values)."""
        return PRESSURE_READINGS[int(np.max(jax.device_get(self.reading)))]

    def fraction(self, t) -> Float[ArrayLike, "*#batch"]:
        """(P(t) - p_T) / (p_s - p_T) at time t [s]: min(1, t / rise), exactly 1 without a
        build-up."""
        on = self.rise > 0
        return jnp.where(on, jnp.clip(t / jnp.where(on, self.rise, 1.0), 0.0, 1.0), 1.0)

    def supply_at(self, t) -> Float[ArrayLike, "*#batch"]:
        """P(t) [Pa]: the supply line's pressure at time t [s]."""
        return self.tank + (self.supply - self.tank) * self.fraction(t)

    def land_coefficient(self) -> Float[ArrayLike, "*#batch"]:
        """K_v [m^3/(s mA Pa^(1/2))]: one metering land's flow per mA and root pascal, from
        the rated flow at the rated current and drop (dp_n / 2 per land)."""
        return self.rated_flow / (self.rated_current * jnp.sqrt(self.rated_drop / 2.0))


_POSITIVE = (
    "supply",
    "rod",
    "beta",
    "stroke",
    "dead",
    "rated_flow",
    "rated_current",
    "rated_drop",
)
_NONNEGATIVE = ("rise", "tank", "leak_in", "leak_ex")
_UNITS = {
    "supply": "Pa",
    "rod": "m",
    "rise": "s",
    "tank": "Pa",
    "beta": "Pa",
    "stroke": "m",
    "dead": "m^3",
    "rated_flow": "m^3/s",
    "rated_current": "mA",
    "rated_drop": "Pa",
    "leak_in": "m^3/(s Pa)",
    "leak_ex": "m^3/(s Pa)",
}


def _root(drop, supply):
    """r(drop) of :class:`Hydraulics` [Pa^(1/2)]: the signed square root, regularised by
    ORIFICE_DELTA of the supply."""
    z = drop / supply
    d2 = ORIFICE_DELTA**2
    return jnp.sqrt(supply) * z * (z * z + d2) ** -0.25 / (1.0 + d2) ** -0.25


def stroke_position(
    act: ActuatorParams, hyd: Hydraulics, q: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """y [m]: each rod's position in its stroke, c(q) - c_0, with the cylinder length c(q)
    (:func:`~ehaarm.cylinder_length`) and the travel that the joint ranges use centred in the
    stroke: c_0 = (c(q_lo) + c(q_hi)) / 2 - L / 2. (On the paper's geometry the ranges use
    74.6 and 71.4 mm of the 80 mm stroke, leaving 2.7 and 4.3 mm at each end.)"""
    c_lo, c_hi = range_lengths(act, jnp.ndim(q))
    return cylinder_length(act, q) - 0.5 * (c_lo + c_hi) + 0.5 * hyd.stroke


def range_lengths(act: ActuatorParams, ndim: int = 1):
    """(c(q_lo), c(q_hi)) [m]: each cylinder's length at the lower and upper ends of its
    joint's range (JOINT_RANGE_DEG), shaped (2, 1, ...) to broadcast with ``ndim``-dimensional
    joint arrays; their difference is the travel the ranges use."""
    lo, hi = (jnp.asarray([r[k] * DEG for r in JOINT_RANGE_DEG]) for k in (0, 1))
    shape = (2,) + (1,) * (ndim - 1)
    return cylinder_length(act, lo.reshape(shape)), cylinder_length(act, hi.reshape(shape))


def rod_speed(act, q, qdot):
    """y' = dc/dq qdot = l(q) qdot [m/s] (the force arm is the cylinder length's derivative)."""
    return force_arm(act, q) * qdot


def load_pressure_rate(plant, u, p_L, q, qdot, t):
    """p_L' [Pa/s] of symmetric cylinders (no rod), :class:`Hydraulics`; with ``supply =
    inf``, the paper's (2): K_sv a0 u - b0 p_L."""
    hyd, act = plant.hydraulics, plant.actuator
    finite = jnp.isfinite(hyd.supply)
    p_s = jnp.where(finite, hyd.supply, 1.0)  # (the paper's branch takes none of it)
    line = jnp.where(finite, hyd.supply_at(t), 1.0)
    volume = 2.0 * hyd.dead + act.A_p * hyd.stroke
    drop = 0.5 * (line - hyd.tank - jnp.where(u >= 0, p_L, -p_L))
    flow = hyd.land_coefficient() * u * _root(drop, p_s)
    leak = (hyd.leak_in + 0.5 * hyd.leak_ex) * p_L
    real = 4.0 * hyd.beta / volume * (flow - leak - act.A_p * rod_speed(act, q, qdot))
    return jnp.where(finite, real, valve_drive(act, u) - act.b0 * p_L)


def area_ratio(plant) -> Float[ArrayLike, "*#batch"]:
    """alpha = A_b / A_p of the chambers' cylinders: 1 - pi rod^2 / (4 A_p)."""
    return 1.0 - jnp.pi * plant.hydraulics.rod**2 / (4.0 * plant.actuator.A_p)


# The smallest area ratio A_b / A_p a rod may leave: chamber b's pressure rate goes as
# 1 / alpha, so thinner annuli are stiff modes (an annulus of a quarter of the bore's area
# already makes it 4 times the bore side's); differential cylinders have 0.5 and more.
MIN_AREA_RATIO = 0.25


def rod_limit(act: ActuatorParams | None = None) -> tuple[float, float]:
    """(the largest rod diameter, the bore) [mm]: the rod that leaves an annulus of
    MIN_AREA_RATIO of the bore's area, the bore from A_p (21.7 and 25 mm for the paper's)."""
    a_p = float(np.max(np.asarray((act or ActuatorParams()).A_p)))
    bore_mm = 2e3 * math.sqrt(a_p / math.pi)
    return bore_mm * math.sqrt(1.0 - MIN_AREA_RATIO), bore_mm


def read_pressure(plant, p_L, p_b=None):
    """The load pressure a law reads [Pa]: p_L itself or, with chambers and ``reading =
    "difference"``, the transducers' p_a - p_b = p_L - (1 - alpha) p_b, which is not the
    force's p_a - alpha p_b."""
    if p_b is None:
        return p_L
    # (the force's reading, index 0: p_L - 0 = p_L exactly)
    return p_L - plant.hydraulics.reading * ((1.0 - area_ratio(plant)) * p_b)


def chamber_start(plant, p_L, t=0.0):
    """p_b at the start of a run with load pressure p_L [Pa]: the valve's null, equal drops
    over its two metering lands (p_a + p_b = P(t) + p_T), kept >= 0 with p_a = p_L + alpha
    p_b >= 0 (see :class:`Hydraulics`)."""
    hyd = plant.hydraulics
    alpha = area_ratio(plant)
    null = (hyd.supply_at(t) + hyd.tank - p_L) / (1.0 + alpha)
    return jnp.maximum(jnp.maximum(null, -p_L / alpha), 0.0)


def chamber_rates(plant, u, p_L, p_b, q, qdot, t):
    """(p_L', p_b') [Pa/s] of single-rod cylinders (:class:`Hydraulics`)."""
    hyd, act = plant.hydraulics, plant.actuator
    alpha = area_ratio(plant)
    a_b = alpha * act.A_p
    p_a = p_L + alpha * p_b
    line, tank = hyd.supply_at(t), hyd.tank
    fwd = u >= 0
    k_u = hyd.land_coefficient() * u
    q_a = k_u * _root(jnp.where(fwd, line - p_a, p_a - tank), hyd.supply)
    q_b = -k_u * _root(jnp.where(fwd, p_b - tank, line - p_b), hyd.supply)
    y = stroke_position(act, hyd, q)
    y_dot = rod_speed(act, q, qdot)
    # the volumes, with the rod kept within its stroke (only a joint past its end stop
    # can take it beyond, and the cylinder's end cap stops it there)
    y_in = jnp.clip(y, 0.0, hyd.stroke)
    v_a = hyd.dead + act.A_p * y_in
    v_b = hyd.dead + a_b * (hyd.stroke - y_in)
    inner = hyd.leak_in * (p_a - p_b)
    pa_dot = hyd.beta / v_a * (q_a - inner - hyd.leak_ex * (p_a - tank) - act.A_p * y_dot)
    pb_dot = hyd.beta / v_b * (q_b + inner - hyd.leak_ex * (p_b - tank) + a_b * y_dot)
    pa_dot = cavitation_throttle(hyd, p_a, pa_dot)
    pb_dot = cavitation_throttle(hyd, p_b, pb_dot)
    return pa_dot - alpha * pb_dot, pb_dot


def cavitation_throttle(hyd: Hydraulics, p, rate):
    """A chamber's pressure rate [Pa/s] at pressure p [Pa] with cavitation: a falling
    ``rate`` times the smoothstep x^2 (3 - 2 x) of x = (p - cavitation) / CAVITATION_BAND
    (clipped to [0, 1]: 1 from cavitation + 0.5 bar up, 0 at cavitation), a rising one as
    it is."""
    x = jnp.clip((p - hyd.cavitation) / CAVITATION_BAND, 0.0, 1.0)
    return jnp.where(rate < 0, rate * (x * x * (3.0 - 2.0 * x)), rate)


def deliverable_speed(plant, p_L, extend, current=None):
    """The largest steady rod speed [m/s] that the valve, open at ``current`` [mA] (default:
    its rated current), passes at load pressure p_L [Pa], extending (``extend`` true) or
    retracting, with the full supply and the leakage neglected: the steady continuity of
    both chambers, A_p v = K r(drop_a) and A_b v = K r(drop_b) with K = K_v |current|, gives

        extending:  v = K sqrt((p_s - alpha p_T - p_L) / (A_p^2 + alpha A_b^2)),
        retracting: v = K sqrt((p_L - p_T + alpha p_s) / (A_p^2 + alpha A_b^2)),

    (0 where the load pressure leaves no drop), alpha = A_b / A_p (1 for a symmetric
    cylinder, whose load flow is the same). The flow limit of a demand: a rod speed above it
    cannot be followed at that load pressure."""
    hyd, act = plant.hydraulics, plant.actuator
    if hyd is None or not np.isfinite(np.max(np.asarray(hyd.supply))):
        raise EhaarmError("deliverable_speed needs Plant.hydraulics with a finite supply")
    alpha = 1.0 if hyd.rod is None else area_ratio(plant)
    a_p = act.A_p
    a_b = alpha * a_p
    i = hyd.rated_current if current is None else jnp.abs(current)
    k = hyd.land_coefficient() * i
    room = jnp.where(
        extend, hyd.supply - alpha * hyd.tank - p_L, p_L - hyd.tank + alpha * hyd.supply
    )
    return k * jnp.sqrt(jnp.maximum(room, 0.0) / (a_p**2 + alpha * a_b**2))


def valve_linearisation(plant, u0: float = 0.0, p_L0: float = 0.0) -> dict[str, np.ndarray]:
    """The symmetric cylinder's load-pressure model linearised with the piston blocked at
    mid-stroke, at the operating point (u0 [mA], p_L0 [Pa]) with the full supply, in closed
    form (the exact square root): the valve's flow gain K_q = dQ_L/du [m^3/(s mA)] and
    flow-pressure coefficient K_c = -dQ_L/dp_L [m^3/(s Pa)], and the (2) they imply, a0 = 4
    beta K_q / (V_t K_sv) [Pa/(mm s)] and b0 = 4 beta (K_c + C_tl) / V_t [1/s] (the paper's
    2.2e8 and 124). At the null (u0 = 0) K_c is 0 for the critically lapped valve, and b0 is
    the leakage's alone."""
    hyd, act = plant.hydraulics, plant.actuator
    if hyd is None or not np.isfinite(np.max(np.asarray(hyd.supply))):
        raise EhaarmError("valve_linearisation needs Plant.hydraulics with a finite supply")
    f = {
        k: np.asarray(getattr(hyd, k), dtype=float) for k in _POSITIVE + _NONNEGATIVE if k != "rod"
    }
    k_v = np.asarray(hyd.land_coefficient(), dtype=float)
    drop = f["supply"] - f["tank"] - (p_L0 if u0 >= 0 else -p_L0)  # over both open lands
    if not np.all(drop > 0):
        raise EhaarmError(f"p_L0 = {p_L0} Pa leaves no pressure drop over the valve")
    k_q = k_v * np.sqrt(drop / 2.0)
    k_c = k_v * abs(u0) / (2.0 * np.sqrt(2.0 * drop))
    volume = 2.0 * f["dead"] + np.asarray(act.A_p) * f["stroke"]
    c_tl = f["leak_in"] + 0.5 * f["leak_ex"]
    out = {
        "K_q": k_q,
        "K_c": k_c,
        "a0": 4.0 * f["beta"] * k_q / (volume * np.asarray(act.K_sv)),
        "b0": 4.0 * f["beta"] * (k_c + c_tl) / volume,
    }
    return {k: np.asarray(v, dtype=float) for k, v in out.items()}
