"""The two EHAs' installation geometry and hydraulic constants (Table I), which every
controller may use: :class:`ActuatorParams`, the force arm l(q) of (4) and the cylinder
length c(q) of its triangle.

The cylinder friction of (5) is in ``_arm``: its parameters (mu, viscous) are the arm's,
which a controller does not know exactly. The valve's gain K_sv a0 of (8) and (41) is
applied in ``_valve``."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._units import DEG
from ._fields import array_field
from ._trig import cos, sincos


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

    kappa: Float[ArrayLike, "2 *#batch"] = array_field((0.403, 0.403))
    varsigma: Float[ArrayLike, "2 *#batch"] = array_field((0.055, 0.055))
    eps: Float[ArrayLike, "2 *#batch"] = array_field((6.1 * DEG, 13.8 * DEG))
    A_p: Float[ArrayLike, "*#batch"] = array_field(4.91e-4)
    K_sv: Float[ArrayLike, "*#batch"] = array_field(0.125)
    a0: Float[ArrayLike, "*#batch"] = array_field(2.2e8)
    a1: Float[ArrayLike, "*#batch"] = array_field(7.0)
    b0: Float[ArrayLike, "*#batch"] = array_field(124.0)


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
