"""The arm: its parameters (Table I, :class:`ArmParams`), its joint ranges, and its
equation of motion (5) with the inertia, Coriolis and gravity terms H, C, G of (6)-(7)
(n1..n5 of (7) corrected, docs/model.md), the cylinder friction f_v of (5), the model
term of (21)/(28) and the joint acceleration, the second row of (8).

The actuators' torque p_L A_p l(q) of (3) takes the force arm l(q) of (4) from
``_actuator``; the end stops' contact torque that the simulated plant adds is in
``_end_stops``."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from ._actuator import ActuatorParams, force_arm
from ._fields import array_field
from ._trig import cos, sin, stack_rows

# Joint ranges of section IV [deg]: the rod travel of the cylinders between their stops.
JOINT_RANGE_DEG = ((29.84, 115.76), (47.85, 135.92))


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

    m1: Float[ArrayLike, "*#batch"] = array_field(6.012)
    m2: Float[ArrayLike, "*#batch"] = array_field(1.479)
    mf: Float[ArrayLike, "*#batch"] = array_field(1.068)
    I1: Float[ArrayLike, "*#batch"] = array_field(0.118)
    I2: Float[ArrayLike, "*#batch"] = array_field(0.017)
    Lc1: Float[ArrayLike, "*#batch"] = array_field(0.177)
    Lc2: Float[ArrayLike, "*#batch"] = array_field(0.114)
    L1: Float[ArrayLike, "*#batch"] = array_field(0.438)
    L2: Float[ArrayLike, "*#batch"] = array_field(0.345)
    g: Float[ArrayLike, "*#batch"] = array_field(9.81)
    mu: Float[ArrayLike, "*#batch"] = array_field(500.0)
    viscous: Float[ArrayLike, "*#batch"] = array_field(0.0)
    friction_speed: Float[ArrayLike, "*#batch"] = array_field(0.1)
    exact_sign: bool = eqx.field(static=True, default=False)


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
    return stack_rows(stack_rows(h11, h12), stack_rows(h12, jnp.broadcast_to(n2, h12.shape)))


def coriolis(
    arm: ArmParams, q: Float[ArrayLike, "2 *#batch"], qdot: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 2 *#batch"]:
    """Coriolis matrix C(q, qdot) of (6), corrected so that Hdot - 2C is skew (Property 1)."""
    _, _, n3, _, _ = inertia_coefficients(arm)
    h = n3 * sin(q[1])
    zero = jnp.zeros_like(h)
    return stack_rows(
        stack_rows(-h * qdot[1], -h * (qdot[0] + qdot[1])), stack_rows(h * qdot[0], zero)
    )


def gravity(arm: ArmParams, q: Float[ArrayLike, "2 *#batch"]) -> Float[ArrayLike, "2 *#batch"]:
    """Gravity torque G(q) of (7)."""
    _, _, _, n4, n5 = inertia_coefficients(arm)
    c12 = cos(q[0] + q[1])
    return stack_rows(n4 * arm.g * cos(q[0]) + n5 * arm.g * c12, n5 * arm.g * c12)


def kinetic_energy(arm: ArmParams, q, qdot) -> Float[ArrayLike, "*#batch"]:
    """qdot' H(q) qdot / 2 [J]."""
    return 0.5 * qdot @ inertia(arm, q) @ qdot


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
    return stack_rows(a[0, 0] * b[0] + a[0, 1] * b[1], a[1, 0] * b[0] + a[1, 1] * b[1])


def solve2(
    a: Float[ArrayLike, "2 2 *#batch"], b: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """Closed-form 2x2 solve (Cramer); H is symmetric positive definite, so det > 0."""
    det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    return stack_rows(a[1, 1] * b[0] - a[0, 1] * b[1], a[0, 0] * b[1] - a[1, 0] * b[0]) / det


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
