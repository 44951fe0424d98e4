"""The hydraulics beyond the paper's load-pressure model (2)-(3) and the third row of
(8), for the simulated plant only (no controller model contains them): the supply
pressure and its build-up (:class:`Hydraulics`, the orifice flow :func:`orifice_factor`),
and the two chamber pressures of single-rod cylinders (:func:`area_ratio`,
:func:`chamber_start`, :func:`chamber_rates`, the pressure the transducers give,
:func:`read_pressure`), and the largest rod the bore allows (:func:`rod_limit`).

The functions of the chambers take the whole plant (a :class:`~ehaarm.Plant` with
``Hydraulics.rod``), its hydraulics and its actuators' A_p, b0 and gain; ``Plant`` itself
is defined above this module (``_plant``), so they do not name its type."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from .._errors import EhaarmError
from ._actuator import ActuatorParams
from ._fields import array_field, as_float_array
from ._valve import valve_drive

# The regularisation of the orifice's square root, as a fraction of the supply pressure.
ORIFICE_DELTA = 1e-2


class Hydraulics(eqx.Module):
    """Hydraulics beyond the paper's model (8), for the simulated plant only (no controller
    model contains them). ``Plant.hydraulics=None`` is the paper's plant.

    Supply pressure. The paper's load-pressure model (2)-(3), p_L' = K_sv a0 u - b0 p_L,
    is the linearisation at p_L = 0 of a critically lapped, symmetric four-way servo valve,
    whose load flow through its metering orifices is Q_L = K_q x_v sqrt(p_s - sgn(x_v)
    p_L) with supply p_s and return to tank at 0 Pa. In the load pressure's continuity
    equation (V_t / 4 beta_e) p_L' = Q_L - C_tl p_L (the paper's (2) has no piston-velocity
    term, and neither has this), a0 K_sv = 4 beta_e K_q sqrt(p_s) / V_t and
    b0 = 4 beta_e C_tl / V_t, so that

        p_L' = K_sv a0 u s(1 - sgn(u) p_L / p_s) - b0 p_L,

    with s the square root, signed so that a load that overruns the valve (p_L beyond p_s
    in the direction it drives) reverses the flow instead of stopping the model (the arm
    can push oil back into the supply line). As p_s -> inf it is the paper's model; the
    valve cannot drive p_L beyond p_s. Of the two equivalences only the products are known
    (a0, b0 from Table I); with beta_e = 0.7 GPa (mineral oil, entrained air) and V_t =
    A_p x 80 mm of stroke (3.9e-5 m^3) they give K_q sqrt(p_s) = 3.1e-6 m^3/(s mm) and C_tl
    = 1.7e-12 m^3/(s Pa), for reference only. ``s(z) = z (z^2 + d^2)^(-1/4) /
    (1 + d^2)^(-1/4)`` with d = ``ORIFICE_DELTA``: the square root, smooth at z = 0 (slope
    d^(-1/2) = 10 instead of infinite, so fixed steps and gradients pass through), equal to
    it within 1e-4 for |z| > 0.5 and exactly 1 at p_L = 0.

    Supply build-up. The bench's pump and accumulators take "approximately 2-5 s" of
    "energy storage integrated with pressure preparation" (V-A) to reach p_s. With ``rise``
    > 0 the supply line's pressure rises linearly from tank pressure, P(t) = p_s min(1, t /
    rise), and the valve's flow is that of its orifices at P(t): in terms of x = P(t) -
    sgn(u) p_L, Q_L / Q_L(p_s, p_L = 0) = x (x^2 + (d p_s)^2)^(-1/4) / (sqrt(p_s) (1 +
    d^2)^(-1/4)), which is s(1 - sgn(u) p_L / p_s) above once P = p_s and 0 at t = 0 with
    p_L = 0: no flow before the pump has built pressure. (K_sv a0 stays the valve's gain at
    the rated p_s.)

    Chambers. With ``rod`` (the rod diameter of single-rod cylinders [m]) the plant models
    the two chamber pressures in place of p_L alone: the bore side a, of area A_p (the
    paper's, 25 mm of bore), and the annulus b, of area A_b = A_p - pi rod^2 / 4 (area ratio
    alpha = A_b / A_p; the bench's UG1511R25/16-80 cylinders, 16 mm of rod: 0.59). The piston
    force is A_p (p_a - alpha p_b), so the state keeps the force's load pressure p_L = p_a -
    alpha p_b, which the arm's equation (5) uses, and adds p_b. The controllers read what the
    bench's two transducers give and the paper calls the load pressure, p_a - p_b (Fig. 20),
    = p_L - (1 - alpha) p_b (:func:`read_pressure`): their models take it for the force's. The
    valve meters the supply line into one chamber and the other to tank, by sgn(u): for u >=
    0, Q_a = K x sqrt(P - p_a) and Q_b = K x sqrt(p_b); for u < 0, Q_a = K x sqrt(p_a) and
    Q_b = K x sqrt(P - p_b). Each chamber's continuity equation, (V / beta_e) p' = its flow
    - the internal leakage C_i (p_a - p_b), with the mid-stroke volumes V_a = A_p L / 2 and
    V_b = A_b L / 2 (chamber b is 1 / alpha times stiffer) and, as in (2), no
    piston-velocity term, gives

        p_a' = v s_a / sqrt(2) - (b0 / 2) (p_a - p_b),
        p_b' = (-v s_b / sqrt(2) + (b0 / 2) (p_a - p_b)) / alpha,

    with v = K_sv a0 u and s_a, s_b the regularised roots of the drops over p_s ((P - p_a) /
    p_s and p_b / p_s for u >= 0, p_a / p_s and (P - p_b) / p_s for u < 0). For alpha = 1 at
    the symmetric null p_a = p_b = p_s / 2 this is the load-pressure model above, p_L' = v
    s(1 - sgn(u) p_L / p_s) - b0 p_L (to the regularisation), so a0 and b0 keep their
    meaning: K sqrt(p_s / 2) and C_i are the orifice's and the leakage's coefficients per
    chamber. A run starts at the valve's null with its p_L(0): equal drops over the two
    metering orifices, p_a + p_b = P(0), so p_b(0) = (P(0) - p_L(0)) / (1 + alpha) (kept
    >= 0 with p_a >= 0; 0 at the start of a supply build-up). The cylinder pushes (p_L > 0)
    up to p_L = P but pulls only to -alpha P: the annulus' smaller area.

    As p_s -> inf the orifice factor is exactly 1: ``supply = inf`` (without a rod) is the
    paper's plant itself, so that one compiled program serves both.

    Attributes:
        supply: p_s [Pa], > 0 (the bench's pump gives 50 bar; inf: the paper's model).
        rise: the build-up time [s], >= 0 (``--supply-rise``; 0: p_s from t = 0).
        rod: the cylinders' rod diameter [m] (``--rod-mm``; > 0, the command line keeps it
            to an annulus of at least MIN_AREA_RATIO of the bore); None: the load-pressure
            model of a symmetric cylinder.
    """

    supply: Float[ArrayLike, "*#batch"] = array_field(5.0e6)
    rise: Float[ArrayLike, "*#batch"] = array_field(0.0)
    rod: Float[ArrayLike, "*#batch"] | None = eqx.field(
        converter=lambda x: None if x is None else as_float_array(x), default=None
    )

    def __check_init__(self):
        fields = (self.supply, self.rise, self.rod)
        if any(isinstance(x, jax.core.Tracer) for x in fields):
            return
        p_s, rise = jax.device_get(self.supply), jax.device_get(self.rise)
        if not (p_s > 0).all():
            raise EhaarmError(f"supply pressure must be a positive number of Pa, got {p_s}")
        if self.rod is not None and not math.isfinite(float(p_s.max())):
            raise EhaarmError(f"chambers (a rod) need a finite supply pressure, got {p_s} Pa")
        if not ((rise >= 0).all() and math.isfinite(float(rise.max()))):
            raise EhaarmError(f"Hydraulics.rise must be a number of seconds >= 0, got {rise}")
        if self.rod is not None:
            rod = jax.device_get(self.rod)
            if not ((rod > 0).all() and math.isfinite(float(rod.max()))):
                raise EhaarmError(f"Hydraulics.rod must be a positive rod diameter in m, got {rod}")

    def fraction(self, t) -> Float[ArrayLike, "*#batch"]:
        """P(t) / p_s at time t [s]: min(1, t / rise), exactly 1 without a build-up."""
        on = self.rise > 0
        return jnp.where(on, jnp.clip(t / jnp.where(on, self.rise, 1.0), 0.0, 1.0), 1.0)

    def supply_at(self, t) -> Float[ArrayLike, "*#batch"]:
        """P(t) [Pa]: the supply line's pressure at time t [s]."""
        return self.supply * self.fraction(t)


def orifice_factor(
    hyd: Hydraulics,
    u: Float[ArrayLike, "2 *#batch"],
    p_L: Float[ArrayLike, "2 *#batch"],
    t: Float[ArrayLike, "*#batch"] = 0.0,
) -> Float[ArrayLike, "2 *#batch"]:
    """Q_L / Q_L(p_L = 0) of the valve with supply pressure: s(1 - sgn(u) p_L / p_s), see
    :class:`Hydraulics` (1 at p_L = 0, 0 at p_L = sgn(u) p_s, negative beyond); during the
    supply's build-up (``hyd.rise`` > 0), the flow at the line pressure P(t) < p_s."""
    # (P(t) - sgn(u) p_L) / p_s, with P(t) / p_s exactly 1 once the supply is up
    return _orifice_root(hyd.fraction(t) - jnp.where(u >= 0, p_L, -p_L) / hyd.supply)


def _orifice_root(z):
    """s(z) of :class:`Hydraulics`: the signed square root, regularised by ORIFICE_DELTA."""
    d2 = ORIFICE_DELTA**2
    return z * (z * z + d2) ** -0.25 / (1.0 + d2) ** -0.25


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
    """The load pressure a controller reads [Pa]: p_L itself or, with chambers, the paper's
    p_L = p_a - p_b of its two transducers (Fig. 20's caption), which is not the force's
    p_a - alpha p_b: p_L - (1 - alpha) p_b."""
    if p_b is None:
        return p_L
    return p_L - (1.0 - area_ratio(plant)) * p_b


def chamber_start(plant, p_L, t=0.0):
    """p_b at the start of a run with load pressure p_L [Pa]: the valve's null, p_a + p_b =
    P(t), kept >= 0 with p_a = p_L + alpha p_b >= 0 (see :class:`Hydraulics`)."""
    alpha = area_ratio(plant)
    null = (plant.hydraulics.supply_at(t) - p_L) / (1.0 + alpha)
    return jnp.maximum(jnp.maximum(null, -p_L / alpha), 0.0)


def chamber_rates(plant, u, p_L, p_b, t):
    """(p_L', p_b') [Pa/s] of the chambers (:class:`Hydraulics`)."""
    hyd, act = plant.hydraulics, plant.actuator
    alpha = area_ratio(plant)
    p_a = p_L + alpha * p_b
    line = hyd.supply_at(t)
    fwd = u >= 0
    s_a = _orifice_root(jnp.where(fwd, line - p_a, p_a) / hyd.supply)
    s_b = _orifice_root(jnp.where(fwd, p_b, line - p_b) / hyd.supply)
    flow = valve_drive(act, u) / math.sqrt(2.0)
    leak = 0.5 * act.b0 * (p_a - p_b)
    pa_dot = flow * s_a - leak
    pb_dot = (leak - flow * s_b) / alpha
    return pa_dot - alpha * pb_dot, pb_dot
