"""The EHA-driven two-joint arm: parameters (Table I), force arm (4), H, C, G (6)-(7),
friction (5), the joints' end stops, and the state-space vector field (8).

Units, decided once for the whole package:

- angles in rad, angular velocities in rad/s (scenario demands are written in degrees and
  converted when a scenario is built);
- load pressure p_L in Pa, torques in N m, forces in N, lengths in m, masses in kg,
  inertias in kg m^2;
- valve current u in mA and spool position x_v in mm, so K_sv is in mm/mA and
  a0 in Pa/(mm s). The steady load pressure per mA is K_sv a0 / b0 = 2.2e5 Pa (2.2 bar).

The parameters are split in two: :class:`ArmParams` holds what a user would not know exactly
(masses, lengths, inertias, gravity, cylinder friction); :class:`ActuatorParams` holds the
installation geometry and hydraulic constants that every controller may use. The ANNC only
ever sees an ``ActuatorParams``; the TBC additionally holds a nominal ``ArmParams``.
:class:`EndStops` (the mechanical limits of the joints) and :class:`Hydraulics` (the supply
pressure, beyond the paper's model) belong to the simulated plant only: no controller model
contains them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._errors import EhaarmError
from .._units import BAR, DEG
from ._trig import cos, sin, sincos

# Joint ranges of section IV [deg]: the rod travel of the cylinders between their stops.
JOINT_RANGE_DEG = ((29.84, 115.76), (47.85, 135.92))


def _arr(x):
    return jnp.asarray(x, dtype=float)


def _field(default):
    return eqx.field(converter=_arr, default=default)


class ArmParams(eqx.Module):
    """Mechanical parameters of the arm (paper Table I, with the errata of docs/model.md).

    All values in SI units.

    Attributes:
        m1, m2, mf: upper arm (with its cylinder), forearm and disc load masses [kg]. The
            payload mf is a point mass at the end of link 2.
        I1, I2: moments of inertia of the links about their centres of mass [kg m^2].
        Lc1, Lc2: joint-to-centre-of-mass distances [m].
        L1, L2: link lengths [m].
        g: gravitational acceleration [m/s^2] (Table I prints m^2/s).
        mu: magnitude of the cylinder friction force [N] (Table I prints "500 s/m"; in (5)
            it multiplies a sign and the force arm, so it is a force).
        viscous: a viscous cylinder friction coefficient [N s/m], multiplying the rod
            velocity cdot_i = l_i qdot_i (0 by default; Table I's unit "s/m" for mu and the
            word "viscous" of (5) suggest this reading, see docs/model.md).
        friction_speed: the joint speed [rad/s] of the tanh that smooths sgn(qdot) in the
            friction of (5). 0.1 rad/s (5.7 deg/s) is small against the demands' peak
            speeds (about 1.8 rad/s), so the tanh is above 98 % of its limit for most of a
            cycle, and large enough that the friction's stiffness (mu l / (friction_speed
            n2), about 1.7e3 1/s at the elbow) stays in the range of the pressure loop's.
        exact_sign: use the discontinuous sgn instead of the tanh (fixed-step runs only:
            adaptive solvers and gradients break on the jump).
    """

    m1: Float[ArrayLike, "*#batch"] = _field(6.012)
    m2: Float[ArrayLike, "*#batch"] = _field(1.479)
    mf: Float[ArrayLike, "*#batch"] = _field(1.068)
    I1: Float[ArrayLike, "*#batch"] = _field(0.118)
    I2: Float[ArrayLike, "*#batch"] = _field(0.017)
    Lc1: Float[ArrayLike, "*#batch"] = _field(0.177)
    Lc2: Float[ArrayLike, "*#batch"] = _field(0.114)
    L1: Float[ArrayLike, "*#batch"] = _field(0.438)
    L2: Float[ArrayLike, "*#batch"] = _field(0.345)
    g: Float[ArrayLike, "*#batch"] = _field(9.81)
    mu: Float[ArrayLike, "*#batch"] = _field(500.0)
    viscous: Float[ArrayLike, "*#batch"] = _field(0.0)
    friction_speed: Float[ArrayLike, "*#batch"] = _field(0.1)
    exact_sign: bool = eqx.field(static=True, default=False)


class ActuatorParams(eqx.Module):
    """Installation geometry and hydraulics of the two EHAs (Table I), known to controllers.

    Attributes:
        kappa, varsigma: cylinder mounting distances from the joint [m], per joint (2,).
        eps: cylinder bias angles [rad], per joint (2,): 6.1 deg and 13.8 deg.
        A_p: ram area [m^2].
        K_sv: servo-valve gain [mm/mA].
        a0: pressure-flow gain of (2) [Pa/(mm s)].
        a1: the zero of (2) [Pa/mm]; it only sets a lag of pole a0/a1 = 3.1e7 rad/s in (41),
            far beyond every other time scale, so u = v / (K_sv a0) is exact to numerical
            precision (docs/model.md, errata (41)). Kept for reference.
        b0: pressure-loop pole of (2) [1/s].
    """

    kappa: Float[ArrayLike, "2 *#batch"] = _field((0.403, 0.403))
    varsigma: Float[ArrayLike, "2 *#batch"] = _field((0.055, 0.055))
    eps: Float[ArrayLike, "2 *#batch"] = _field((6.1 * DEG, 13.8 * DEG))
    A_p: Float[ArrayLike, "*#batch"] = _field(4.91e-4)
    K_sv: Float[ArrayLike, "*#batch"] = _field(0.125)
    a0: Float[ArrayLike, "*#batch"] = _field(2.2e8)
    a1: Float[ArrayLike, "*#batch"] = _field(7.0)
    b0: Float[ArrayLike, "*#batch"] = _field(124.0)


class EndStops(eqx.Module):
    """Mechanical end stops at both ends of each joint's range (the cylinders' rod travel).

    The contact is a one-sided spring-damper (a stiff elastomer bumper) on the penetration
    delta >= 0 past a stop (delta = lower - q below the range, q - upper above it):

        tau = max(0, k delta + c min(1, delta / delta_c) d(delta)/dt),

    pushing the joint back into its range. The force is zero inside the range and never
    pulls (the max), so it only dissipates: the total energy (kinetic, gravity and the
    bumper's k delta^2 / 2) never rises. The damper engages over the first delta_c of
    penetration, so the force is continuous at the moment of impact. There are no events,
    so adaptive and fixed-step integration and ``grad`` all pass through a contact.

    Attributes:
        lower, upper: the stops [rad], per joint (2,); by default the joint ranges of
            section IV (29.84..115.76 deg and 47.85..135.92 deg).
        stiffness: k [N m/rad], per joint (2,). 1.5e5 N m/rad holds the unsaturated PID of
            sim-pid, which pushes the shoulder into its stop with about 0.4 kN m at the
            start, within 0.17 deg (a 20 mA current pushes at most about 110 N m, held
            within 0.04 deg). How deep a controller presses a joint it does not know
            to be blocked depends on its law as well (docs/model.md: the TBC's friction
            compensation).
        damping: c [N m s/rad], per joint (2,): about 0.15 of critical damping of the
            contact mode for the inertias the joints present at their stops (shoulder about
            0.6, elbow about 0.08 kg m^2), a restitution of about 0.6 in a fast impact, as
            of a rubber bumper. At low speed the cylinder friction (its tanh, about 275 N m
            s/rad) damps the contact far more; a larger c added to it would leave the
            stability interval of the sweep's fixed step for light elbows resting on a stop.
        engage: delta_c [rad], the penetration over which the damper engages.
    """

    lower: Float[ArrayLike, "2 *#batch"] = _field(tuple(r[0] * DEG for r in JOINT_RANGE_DEG))
    upper: Float[ArrayLike, "2 *#batch"] = _field(tuple(r[1] * DEG for r in JOINT_RANGE_DEG))
    stiffness: Float[ArrayLike, "2 *#batch"] = _field((1.5e5, 1.5e5))
    damping: Float[ArrayLike, "2 *#batch"] = _field((100.0, 30.0))
    engage: Float[ArrayLike, "*#batch"] = _field(1e-4)

    def __check_init__(self):
        fields = (self.lower, self.upper, self.stiffness, self.damping, self.engage)
        if any(isinstance(x, jax.core.Tracer) for x in fields):
            return  # inside jit/vmap: the values are not known
        lo, hi, k, c, e = (jax.device_get(x) for x in fields)
        if not (lo < hi).all():
            raise EhaarmError(f"end stops: lower {lo} must be below upper {hi} [rad]")
        if not ((k > 0).all() and (c >= 0).all() and (e > 0).all()):
            raise EhaarmError(
                f"end stops: stiffness {k} and engage {e} must be > 0, damping {c} >= 0"
            )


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

    Attributes:
        supply: p_s [Pa], > 0 (``--supply-bar``; the bench's pump gives 50 bar).
        rise: the build-up time [s], >= 0 (``--supply-rise``; 0: p_s from t = 0).
        rod: the cylinders' rod diameter [m] (``--rod-mm``; > 0, the command line keeps it
            to an annulus of at least MIN_AREA_RATIO of the bore); None: the load-pressure
            model of a symmetric cylinder.
    """

    supply: Float[ArrayLike, "*#batch"] = _field(5.0e6)
    rise: Float[ArrayLike, "*#batch"] = _field(0.0)
    rod: Float[ArrayLike, "*#batch"] | None = eqx.field(
        converter=lambda x: None if x is None else _arr(x), default=None
    )

    def __check_init__(self):
        fields = (self.supply, self.rise, self.rod)
        if any(isinstance(x, jax.core.Tracer) for x in fields):
            return
        p_s, rise = jax.device_get(self.supply), jax.device_get(self.rise)
        if not ((p_s > 0).all() and math.isfinite(float(p_s.max()))):
            raise EhaarmError(f"supply pressure must be a positive number of Pa, got {p_s}")
        if not ((rise >= 0).all() and math.isfinite(float(rise.max()))):
            raise EhaarmError(f"--supply-rise must be a number of seconds >= 0, got {rise}")
        if self.rod is not None:
            rod = jax.device_get(self.rod)
            if not ((rod > 0).all() and math.isfinite(float(rod.max()))):
                raise EhaarmError(f"--rod-mm must be a positive rod diameter, got {rod * 1e3} mm")

    def fraction(self, t) -> Float[ArrayLike, "*#batch"]:
        """P(t) / p_s at time t [s]: min(1, t / rise), exactly 1 without a build-up."""
        on = self.rise > 0
        return jnp.where(on, jnp.clip(t / jnp.where(on, self.rise, 1.0), 0.0, 1.0), 1.0)

    def supply_at(self, t) -> Float[ArrayLike, "*#batch"]:
        """P(t) [Pa]: the supply line's pressure at time t [s]."""
        return self.supply * self.fraction(t)


def check_supply(supply_bar, rise, own_bar=None) -> None:
    """One line if --supply-bar or --supply-rise is out of range or the rise has no supply
    (``own_bar``: the scenario's own supply, which a rise may build up)."""
    if supply_bar is not None and not (supply_bar > 0 and math.isfinite(supply_bar)):
        raise EhaarmError(f"--supply-bar must be a positive number of bar, got {supply_bar}")
    if not (rise >= 0 and math.isfinite(rise)):
        raise EhaarmError(f"--supply-rise must be a number of seconds >= 0, got {rise}")
    if rise and supply_bar is None and own_bar is None:
        raise EhaarmError(
            "--supply-rise builds up a supply pressure: give it with --supply-bar (e.g. 50, the "
            "bench's), or use a -real scenario, which has one"
        )


class Valve(eqx.Module):
    """The servo valve's spool as a second-order lag, for sampled control (the simulated
    plant only): in place of the static gain of (41), the flow follows the spool's
    equivalent current u_v [mA] (the current whose static flow it passes), with

        u_v'' + 2 zeta omega u_v' + omega^2 u_v = omega^2 u,   omega = 2 pi ``hz``,

    from rest (u_v = u_v' = 0). Under the zero-order hold u is constant over each period, so
    the valve's state e = (u_v - u, u_v') is advanced exactly: e(s) = Phi(s) e(0) with
    Phi(s) = exp(-zeta omega s) [C(s) I + S(s) (A + zeta omega I)], A = [[0, 1], [-omega^2,
    -2 zeta omega]], C = cos(omega_d s), S = sin(omega_d s) / omega_d, omega_d^2 = omega^2 (1 -
    zeta^2) (cosh and sinh for zeta > 1). No step size sees the valve's pole: a fast valve
    costs nothing and, as hz grows, the plant is the paper's. The paper neglects the valve
    because "the cutoff frequency of a servo valve is far greater than the control system
    bandwidth" (III-A).

    Attributes:
        hz: natural frequency [Hz] (> 0; ``--valve-hz``).
        zeta: damping ratio [-] (> 0; ``--valve-zeta``).
    """

    hz: Float[ArrayLike, "*#batch"] = _field(100.0)
    zeta: Float[ArrayLike, "*#batch"] = _field(0.7)

    def __check_init__(self):
        if isinstance(self.hz, jax.core.Tracer) or isinstance(self.zeta, jax.core.Tracer):
            return
        hz, z = jax.device_get(self.hz), jax.device_get(self.zeta)
        if not ((hz > 0).all() and math.isfinite(float(hz.max()))):
            raise EhaarmError(f"--valve-hz must be a positive number of Hz, got {hz}")
        if not ((z > 0).all() and math.isfinite(float(z.max()))):
            raise EhaarmError(f"--valve-zeta must be a positive damping ratio, got {z}")

    def transition(self, s):
        """Phi(s) as its four entries (phi11, phi12, phi21, phi22), for s >= 0 [s]."""
        w = 2.0 * jnp.pi * self.hz
        zw = self.zeta * w
        x = w * w * (1.0 - self.zeta * self.zeta) * s * s  # (omega_d s)^2, < 0 if zeta > 1
        # cos(sqrt x) and sin(sqrt x)/sqrt x are, for x < 0, cosh and sinh(r)/r of r =
        # sqrt(-x): one power series in x, used near x = 0 (each stage's s = 0 included)
        # so that values and gradients stay finite there
        small = jnp.abs(x) < 1e-6
        xs = jnp.where(small, 1.0, x)
        r = jnp.sqrt(jnp.abs(xs))
        c = jnp.where(
            small, 1.0 - x / 2.0 + x * x / 24.0, jnp.where(xs > 0, jnp.cos(r), jnp.cosh(r))
        )
        sr = jnp.where(
            small, 1.0 - x / 6.0 + x * x / 120.0, jnp.where(xs > 0, jnp.sin(r), jnp.sinh(r)) / r
        )
        sv = sr * s  # S(s)
        decay = jnp.exp(-zw * s)
        return (
            decay * (c + sv * zw),
            decay * sv,
            decay * (-sv * w * w),
            decay * (c - sv * zw),
        )

    def advance(self, u, e, s):
        """The valve state e = (u_v - u, u_v') after s [s] of the held current u, and the
        equivalent current u_v there: (e(s), u_v(s))."""
        p11, p12, p21, p22 = self.transition(s)
        pos = p11 * e[0] + p12 * e[1]
        return (pos, p21 * e[0] + p22 * e[1]), u + pos


class Sensors(eqx.Module):
    """What a digital (sampled) controller reads, for the simulated plant only: at each
    sample instant k the law sees

        q_m(k) = Q(q(kT) + sigma_q n_q(k)),  p_m(k) = p_L(kT) + sigma_p n_p(k),
        qdot_m(k) = (q_m(k) - q_m(k-1)) / T  (qdot_m(0) = 0: the runs start at rest),

    with n ~ N(0, I) drawn from ``jax.random.fold_in(key, k)`` (so a run is reproducible,
    and a sweep's sample i, keyed by :meth:`for_sample`, does not depend on how the sweep
    is chunked), and Q the encoder's quantiser: rounding to the nearest of
    ``counts`` steps per revolution (2 pi / counts rad). The controller has no tachometer:
    its velocity is the backward difference of the measured angle. ``Plant.sensors=None``
    (the default) gives the law the true state, as in the paper.

    Attributes:
        noise_q: standard deviation of the angle noise [rad] (>= 0).
        noise_p: standard deviation of the load pressure noise [Pa] (>= 0).
        counts: encoder counts per revolution (> 0; ``inf``: no quantisation).
        key: the run's PRNG key data (``jax.random.key_data`` of a key, shape (2,)).
    """

    noise_q: Float[ArrayLike, "*#batch"] = _field(0.0)
    noise_p: Float[ArrayLike, "*#batch"] = _field(0.0)
    counts: Float[ArrayLike, "*#batch"] = _field(math.inf)
    key: ArrayLike = eqx.field(
        converter=lambda k: jnp.asarray(k, dtype=jnp.uint32),
        default_factory=lambda: jax.random.key_data(jax.random.PRNGKey(0)),
    )

    def __check_init__(self):
        fields = (self.noise_q, self.noise_p, self.counts)
        if any(isinstance(x, jax.core.Tracer) for x in fields):
            return
        nq, np_, c = (jax.device_get(x) for x in fields)
        for name, v in (("angle noise", nq), ("pressure noise", np_)):
            if not ((v >= 0).all() and math.isfinite(float(v.max()))):
                raise EhaarmError(f"{name} must be a finite standard deviation >= 0, got {v}")
        if not (c > 0).all():
            raise EhaarmError(f"encoder counts per revolution must be > 0, got {c}")

    def for_sample(self, i) -> "Sensors":
        """These sensors with the key of sample i of a sweep: ``fold_in(key, i)``."""
        key = jax.random.fold_in(jax.random.wrap_key_data(self.key), i)
        return eqx.tree_at(lambda s: s.key, self, jax.random.key_data(key))

    def with_options(self, noise_deg=None, noise_bar=None, counts=None) -> "Sensors":
        """These sensors with each option that is given (not None) replacing its part:
        angle noise [deg], pressure noise [bar], encoder counts per revolution."""
        return Sensors(
            noise_q=self.noise_q if noise_deg is None else noise_deg * DEG,
            noise_p=self.noise_p if noise_bar is None else noise_bar * BAR,
            counts=self.counts if counts is None else counts,
            key=self.key,
        )

    def for_plant(self, factors) -> "Sensors":
        """These sensors keyed by a perturbed plant itself (the tuner's plants): the key
        with the bits of each of the plant's factors (as float32) folded in, in order. A
        plant's noise is then the same in whichever batch, block or worker it runs, and
        distinct plants draw distinct noise."""
        bits = jax.lax.bitcast_convert_type(jnp.asarray(factors, jnp.float32), jnp.uint32)
        key = jax.random.wrap_key_data(self.key)
        for b in jnp.atleast_1d(bits):
            key = jax.random.fold_in(key, b)
        return eqx.tree_at(lambda s: s.key, self, jax.random.key_data(key))

    def read(self, k, period, q, p_L, q_prev):
        """(q_m, qdot_m, p_m) at sample k, given the previous sample's measured angle
        ``q_prev`` (ignored at k = 0); one sample's arrays (q, p_L: (2,))."""
        n = jax.random.normal(
            jax.random.fold_in(jax.random.wrap_key_data(self.key), k), (4,), q.dtype
        )
        step = 2.0 * jnp.pi / self.counts  # 0 for inf counts: no quantisation
        raw = q + self.noise_q * n[:2]
        q_m = jnp.where(step > 0, jnp.round(raw / jnp.where(step > 0, step, 1.0)) * step, raw)
        qdot_m = jnp.where(k == 0, jnp.zeros_like(q), (q_m - q_prev) / period)
        return q_m, qdot_m, p_L + self.noise_p * n[2:]


class Plant(eqx.Module):
    """The simulated plant: an arm, its two actuators, the joints' end stops (``stops=None``:
    no end stops, the joints can pass their ranges) and the hydraulics beyond the paper's
    model (``hydraulics=None``, the default: the paper's (2)-(3)); for sampled control, the
    servo valve's dynamics (``valve=None``: the static valve of (41)), the sensors the law
    reads (``sensors=None``: the true state); and the transport delay of the valve command
    [s] (``delay``; sampled control: a whole number of sample periods, the current applied
    over [kT, (k+1)T) is the saturated command of sample k - delay / T, 0 before the
    first; continuous control: a first-order Padé approximation, ``pade_delay``).
    ``delay_varied`` [s], for a sweep that varies the delay in one program: the delay that
    applies, at most ``delay`` (sampled: rounded to whole periods, ``delay`` the length of
    the command buffer); None: ``delay``."""

    arm: ArmParams = eqx.field(default_factory=ArmParams)
    actuator: ActuatorParams = eqx.field(default_factory=ActuatorParams)
    stops: EndStops | None = eqx.field(default_factory=EndStops)
    hydraulics: Hydraulics | None = None
    valve: Valve | None = None
    sensors: Sensors | None = None
    delay: float = eqx.field(static=True, default=0.0)
    delay_varied: Float[ArrayLike, "*#batch"] | None = None

    def __check_init__(self):
        if not (self.delay >= 0 and math.isfinite(self.delay)):
            raise EhaarmError(f"--delay must be a number of seconds >= 0, got {self.delay}")
        d = self.delay_varied
        if d is not None and not isinstance(d, jax.core.Tracer):
            d = jax.device_get(d)
            if not ((d >= 0).all() and (d <= self.delay * (1 + 1e-9)).all()):
                raise EhaarmError(
                    f"a varied delay must lie in [0, {self.delay}] s (the plant's delay, the "
                    f"buffer's length), got {d}"
                )


# Names a user may scale, and which of them must stay strictly positive.
_ARM_NAMES = (
    "m1",
    "m2",
    "mf",
    "I1",
    "I2",
    "Lc1",
    "Lc2",
    "L1",
    "L2",
    "g",
    "mu",
    "viscous",
    "friction_speed",
)
_ACT_NAMES = ("kappa", "varsigma", "eps", "A_p", "K_sv", "a0", "a1", "b0")
_HYD_NAMES = ("supply",)  # of a plant that has Hydraulics
SCALABLE = _ARM_NAMES + _ACT_NAMES + _HYD_NAMES
_MAY_BE_ZERO = frozenset({"mf", "g", "mu", "viscous", "eps", "a1"})


def check_scale(name: str, factor: float) -> None:
    """Raise :class:`EhaarmError` unless ``factor`` is a valid scale for parameter ``name``."""
    if name not in SCALABLE:
        raise EhaarmError(f"unknown plant parameter {name!r}; choose one of {', '.join(SCALABLE)}")
    if not math.isfinite(factor):
        raise EhaarmError(f"scale factor for {name} must be finite, got {factor}")
    if factor < 0:
        raise EhaarmError(f"scale factor for {name} must be >= 0, got {factor}")
    if factor == 0 and name not in _MAY_BE_ZERO:
        raise EhaarmError(f"scale factor for {name} must be > 0: {name} must stay positive")


def scale_plant(plant: Plant, factors: Mapping[str, float | ArrayLike]) -> Plant:
    """Return a copy of ``plant`` with each named parameter multiplied by its factor.

    Works on traced factors too (vmap over a batch of factor vectors); their values are
    then not validated.

    >>> p = scale_plant(Plant(), {"m1": 1.5, "L2": 0.7})
    """
    arm = {}
    act = {}
    hyd = {}
    for name, factor in factors.items():
        if isinstance(factor, jax.core.Tracer):  # inside vmap/jit: the name, not the value
            check_scale(name, 1.0)
        else:
            check_scale(name, float(factor))
        if name in _ARM_NAMES:
            arm[name] = getattr(plant.arm, name) * factor
        elif name in _HYD_NAMES:
            if plant.hydraulics is None:
                raise EhaarmError(
                    f"cannot scale {name!r}: the plant has no supply pressure (the paper's "
                    "model); set one first (e.g. --supply-bar 50)"
                )
            hyd[name] = getattr(plant.hydraulics, name) * factor
        else:
            act[name] = getattr(plant.actuator, name) * factor
    return dataclasses.replace(
        plant,
        arm=dataclasses.replace(plant.arm, **arm),
        actuator=dataclasses.replace(plant.actuator, **act),
        hydraulics=plant.hydraulics if not hyd else dataclasses.replace(plant.hydraulics, **hyd),
    )


def plant_to_dict(plant: Plant) -> dict:
    """Plain-Python view of the parameters, for file metadata."""
    out = {}
    for part in (plant.arm, plant.actuator):
        for f in dataclasses.fields(part):
            v = getattr(part, f.name)
            out[f.name] = v if isinstance(v, bool) else jax.device_get(v).tolist()
    out["hydraulics"] = (
        None
        if plant.hydraulics is None
        else {
            "supply_Pa": jax.device_get(plant.hydraulics.supply).tolist(),
            **(
                {"rise_s": jax.device_get(plant.hydraulics.rise).tolist()}
                if jax.device_get(plant.hydraulics.rise).any()
                else {}
            ),
            **(
                {
                    "rod_m": jax.device_get(plant.hydraulics.rod).tolist(),
                    "area_ratio": jax.device_get(area_ratio(plant)).tolist(),
                }
                if plant.hydraulics.rod is not None
                else {}
            ),
        }
    )
    sen = plant.sensors
    out["sensors"] = (
        None
        if sen is None
        else {
            "noise_q_rad": jax.device_get(sen.noise_q).tolist(),
            "noise_p_Pa": jax.device_get(sen.noise_p).tolist(),
            "counts_per_rev": None  # inf: no quantisation
            if not math.isfinite(float(jnp.max(sen.counts)))
            else jax.device_get(sen.counts).tolist(),
            "key": jax.device_get(sen.key).tolist(),
        }
    )
    out["delay_s"] = (
        plant.delay if plant.delay_varied is None else jax.device_get(plant.delay_varied).tolist()
    )
    out["valve"] = (
        None
        if plant.valve is None
        else {
            "hz": jax.device_get(plant.valve.hz).tolist(),
            "zeta": jax.device_get(plant.valve.zeta).tolist(),
        }
    )
    if plant.stops is None:
        out["end_stops"] = None
    else:
        out["end_stops"] = {
            f.name: jax.device_get(getattr(plant.stops, f.name)).tolist()
            for f in dataclasses.fields(plant.stops)
        }
    return out


# ----------------------------------------------------------------------------- geometry
def force_arm(
    act: ActuatorParams, q: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """Force arm l(q) of (4), in the law-of-sines form l = kappa varsigma sin(q+eps) / c.

    Equal to kappa sin(arccos(...)) of (4) but smooth and NaN-safe: c >= kappa - varsigma
    > 0, so the square root never sees zero.
    """
    sin_theta, cos_theta = sincos(q + act.eps)
    return act.kappa * act.varsigma * sin_theta / _length(act, cos_theta)


def _length(act: ActuatorParams, cos_theta):
    return jnp.sqrt(act.kappa**2 + act.varsigma**2 - 2.0 * act.kappa * act.varsigma * cos_theta)


def cylinder_length(
    act: ActuatorParams, q: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """Pin-to-pin length c(q) of each cylinder [m], the side of (4)'s triangle opposite the
    angle q + eps: c^2 = kappa^2 + varsigma^2 - 2 kappa varsigma cos(q + eps)."""
    return _length(act, cos(q + act.eps))


# ----------------------------------------------------------------------------- dynamics
def inertia_coefficients(
    arm: ArmParams,
) -> tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike, ArrayLike]:
    """n1..n5 of (7), corrected (docs/model.md, errata)."""
    n1 = arm.m1 * arm.Lc1**2 + (arm.m2 + arm.mf) * arm.L1**2 + arm.I1
    n2 = arm.m2 * arm.Lc2**2 + arm.mf * arm.L2**2 + arm.I2
    n3 = arm.m2 * arm.L1 * arm.Lc2 + arm.mf * arm.L1 * arm.L2
    n4 = arm.m1 * arm.Lc1 + (arm.m2 + arm.mf) * arm.L1
    n5 = arm.m2 * arm.Lc2 + arm.mf * arm.L2
    return n1, n2, n3, n4, n5


def inertia(arm: ArmParams, q: Float[ArrayLike, "2 *#batch"]) -> Float[ArrayLike, "2 2 *#batch"]:
    """Inertia matrix H(q) of (6)."""
    n1, n2, n3, _, _ = inertia_coefficients(arm)
    c2 = cos(q[1])
    h11 = n1 + n2 + 2.0 * n3 * c2
    h12 = n2 + n3 * c2
    return jnp.stack([jnp.stack([h11, h12]), jnp.stack([h12, jnp.broadcast_to(n2, h12.shape)])])


def coriolis(
    arm: ArmParams, q: Float[ArrayLike, "2 *#batch"], qdot: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 2 *#batch"]:
    """Coriolis matrix C(q, qdot) of (6), corrected so that Hdot - 2C is skew (Property 1)."""
    _, _, n3, _, _ = inertia_coefficients(arm)
    h = n3 * sin(q[1])
    zero = jnp.zeros_like(h)
    return jnp.stack(
        [
            jnp.stack([-h * qdot[1], -h * (qdot[0] + qdot[1])]),
            jnp.stack([h * qdot[0], zero]),
        ]
    )


def gravity(arm: ArmParams, q: Float[ArrayLike, "2 *#batch"]) -> Float[ArrayLike, "2 *#batch"]:
    """Gravity torque G(q) of (7)."""
    _, _, _, n4, n5 = inertia_coefficients(arm)
    c12 = cos(q[0] + q[1])
    return jnp.stack([n4 * arm.g * cos(q[0]) + n5 * arm.g * c12, n5 * arm.g * c12])


def friction(
    arm: ArmParams, qdot: Float[ArrayLike, "2 *#batch"], l: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """Cylinder friction force f_v of (5) [N] for force arm ``l`` [m]: the Coulomb force
    mu sgn(cdot_i), smoothed by a tanh, plus the viscous force ``viscous`` cdot_i.

    cdot_i = l_i qdot_i with l_i > 0 over the joint ranges, so sgn(cdot_i) = sgn(qdot_i).
    """
    sgn = jnp.sign(qdot) if arm.exact_sign else jnp.tanh(qdot / arm.friction_speed)
    return arm.mu * sgn + arm.viscous * l * qdot


def model_torque(
    arm: ArmParams, act: ActuatorParams, q, qdot, qddot_ref, qdot_ref, *, friction_velocity=None
) -> Float[ArrayLike, "2 *#batch"]:
    """H qddot_ref + C(q, qdot) qdot_ref + G + f_v(qdot) l: the left side of (5) and, with
    (qddot_ref, qdot_ref) = (alpha1dot, alpha1), the model term F of (21)/(28).
    ``friction_velocity`` [rad/s] evaluates the friction f_v at that joint velocity instead
    of qdot (the TBC's compensation at alpha1, see :class:`~ehaarm.NominalModel`)."""
    l = force_arm(act, q)
    v = qdot if friction_velocity is None else friction_velocity
    return (
        matvec2(inertia(arm, q), qddot_ref)
        + matvec2(coriolis(arm, q, qdot), qdot_ref)
        + gravity(arm, q)
        + friction(arm, v, l) * l
    )


def matvec2(
    a: Float[ArrayLike, "2 2 *#batch"], b: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """a @ b for a 2x2 matrix, written out, so that under vmap it stays elementwise code
    that XLA can fuse, instead of a batched (batch, 2, 2) x (batch, 2) dot per product."""
    return jnp.stack([a[0, 0] * b[0] + a[0, 1] * b[1], a[1, 0] * b[0] + a[1, 1] * b[1]])


def solve2(
    a: Float[ArrayLike, "2 2 *#batch"], b: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """Closed-form 2x2 solve (Cramer); H is symmetric positive definite, so det > 0."""
    det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    return jnp.stack([a[1, 1] * b[0] - a[0, 1] * b[1], a[0, 0] * b[1] - a[1, 0] * b[0]]) / det


def acceleration(
    arm: ArmParams, act: ActuatorParams, q, qdot, p_L, extra_torque=0.0
) -> Float[ArrayLike, "2 *#batch"]:
    """qddot from (5) / the second row of (8): H^{-1}(p_L l A_p - f_v l - C qdot - G +
    extra_torque), with ``extra_torque`` [N m] an external joint torque (the simulated
    plant's end-stop contact; controllers' models pass none)."""
    l = force_arm(act, q)
    rhs = (
        p_L * l * act.A_p
        - friction(arm, qdot, l) * l
        - matvec2(coriolis(arm, q, qdot), qdot)
        - gravity(arm, q)
        + extra_torque
    )
    return solve2(inertia(arm, q), rhs)


def contact_torque(stops: EndStops | None, q, qdot) -> Float[ArrayLike, "2 *#batch"]:
    """Joint torque of the end stops [N m] (zero inside the joint ranges); see
    :class:`EndStops`. ``stops=None`` gives zero."""
    if stops is None:
        return jnp.zeros_like(q)
    # signed penetration: > 0 below the lower stop, < 0 above the upper one (never both)
    d = jnp.maximum(stops.lower - q, 0.0) + jnp.minimum(stops.upper - q, 0.0)
    damper = stops.damping * jnp.minimum(jnp.abs(d) / stops.engage, 1.0)
    push = stops.stiffness * d - damper * qdot  # spring and damper, pushing into the range
    return jnp.where(d > 0, jnp.maximum(push, 0.0), jnp.minimum(push, 0.0))


def valve_drive(
    act: ActuatorParams, u: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """v = K_sv a0 u [Pa/s] for u in mA: (8) with (41)'s negligible a1 zero dropped."""
    return act.K_sv * act.a0 * u


def current_for_drive(
    act: ActuatorParams, v: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """u = v / (K_sv a0) [mA]: (41), exact to numerical precision (pole a0/a1 = 3.1e7 rad/s)."""
    return v / (act.K_sv * act.a0)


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


def has_chambers(plant: Plant) -> bool:
    """Whether the plant models the two chamber pressures (``Hydraulics.rod``): its state
    then carries p_b beside p_L."""
    return plant.hydraulics is not None and plant.hydraulics.rod is not None


def area_ratio(plant: Plant) -> Float[ArrayLike, "*#batch"]:
    """alpha = A_b / A_p of the chambers' cylinders: 1 - pi rod^2 / (4 A_p)."""
    return 1.0 - jnp.pi * plant.hydraulics.rod**2 / (4.0 * plant.actuator.A_p)


# The smallest area ratio A_b / A_p a rod may leave: chamber b's pressure rate goes as
# 1 / alpha, so thinner annuli are stiff modes (an annulus of a quarter of the bore's area
# already makes it 4 times the bore side's); differential cylinders have 0.5 and more.
MIN_AREA_RATIO = 0.25


def check_rod(rod_mm: float | None, act: ActuatorParams | None = None) -> None:
    """One line if --rod-mm is not a number in [0, the largest rod] (0: no chambers), the
    largest rod leaving an annulus of MIN_AREA_RATIO of the bore's area (the bore from A_p;
    21.7 mm for the paper's 25 mm bore)."""
    if rod_mm is None:
        return
    a_p = float(jnp.max(jnp.asarray((act or ActuatorParams()).A_p)))
    bore_mm = 2e3 * math.sqrt(a_p / math.pi)
    largest = bore_mm * math.sqrt(1.0 - MIN_AREA_RATIO)
    if not (isinstance(rod_mm, (int, float)) and 0 <= rod_mm <= largest):
        raise EhaarmError(
            f"--rod-mm must be a rod diameter in [0, {largest:.1f}] mm (an annulus of at least "
            f"{MIN_AREA_RATIO:g} of the {bore_mm:.1f} mm bore's area, the bore from A_p; 0: the "
            f"symmetric load-pressure model), got {rod_mm}"
        )


def read_pressure(plant: Plant, p_L, p_b=None):
    """The load pressure a controller reads [Pa]: p_L itself or, with chambers, the paper's
    p_L = p_a - p_b of its two transducers (Fig. 20's caption), which is not the force's
    p_a - alpha p_b: p_L - (1 - alpha) p_b."""
    if p_b is None:
        return p_L
    return p_L - (1.0 - area_ratio(plant)) * p_b


def chamber_start(plant: Plant, p_L, t=0.0):
    """p_b at the start of a run with load pressure p_L [Pa]: the valve's null, p_a + p_b =
    P(t), kept >= 0 with p_a = p_L + alpha p_b >= 0 (see :class:`Hydraulics`)."""
    alpha = area_ratio(plant)
    null = (plant.hydraulics.supply_at(t) - p_L) / (1.0 + alpha)
    return jnp.maximum(jnp.maximum(null, -p_L / alpha), 0.0)


def chamber_rates(plant: Plant, u, p_L, p_b, t):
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


def vector_field(
    plant: Plant, q, qdot, p_L, u, t: Float[ArrayLike, "*#batch"] = 0.0, p_b=None
) -> tuple[ArrayLike, ...]:
    """The state-space model (8) with the end stops' contact torque and, if the plant has
    them, the hydraulics of :class:`Hydraulics`: returns (qdot, qddot, p_L dot) for valve
    current u [mA] at time t [s] (which only a supply build-up reads); a plant with chambers
    (:func:`has_chambers`) takes p_b [Pa] and returns p_b dot after them."""
    tau_c = contact_torque(plant.stops, q, qdot)
    qddot = acceleration(plant.arm, plant.actuator, q, qdot, p_L, tau_c)
    if has_chambers(plant):
        if p_b is None:
            raise ValueError("a plant with chambers needs p_b")
        return (qdot, qddot) + chamber_rates(plant, u, p_L, p_b, t)
    drive = valve_drive(plant.actuator, u)
    if plant.hydraulics is not None:
        drive = drive * orifice_factor(plant.hydraulics, u, p_L, t)
    pdot = drive - plant.actuator.b0 * p_L
    return qdot, qddot, pdot


def kinetic_energy(arm: ArmParams, q, qdot) -> Float[ArrayLike, "*#batch"]:
    """qdot' H(q) qdot / 2 [J]."""
    return 0.5 * qdot @ inertia(arm, q) @ qdot


def joint_range_error(q_deg, stops: EndStops | None = None) -> str | None:
    """Why the joint angles ``q_deg`` [deg] lie outside the stops' range (None if inside);
    ``stops=None`` checks against the default joint ranges."""
    stops = EndStops() if stops is None else stops
    lo = jax.device_get(stops.lower) / DEG
    hi = jax.device_get(stops.upper) / DEG
    for i, q in enumerate(q_deg):
        if not (lo[i] - 1e-9 <= q <= hi[i] + 1e-9):
            return (
                f"joint {i + 1} angle {q:g} deg is outside its range {lo[i]:.2f}..{hi[i]:.2f} "
                "deg (the end stops); choose a start inside it"
            )
    return None
