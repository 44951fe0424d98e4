"""The joints' mechanical end stops, for the simulated plant only (no controller model
contains them): :class:`EndStops` at the ends of the joint ranges of section IV, the
contact torque they add to the joint torque of (5) and (8) (:func:`contact_torque`), and
the check that a start lies inside the ranges (:func:`joint_range_error`)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._errors import EhaarmError
from .._units import DEG
from ._arm import JOINT_RANGE_DEG
from ._fields import array_field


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

    lower: Float[ArrayLike, "2 *#batch"] = array_field(tuple(r[0] * DEG for r in JOINT_RANGE_DEG))
    upper: Float[ArrayLike, "2 *#batch"] = array_field(tuple(r[1] * DEG for r in JOINT_RANGE_DEG))
    stiffness: Float[ArrayLike, "2 *#batch"] = array_field((1.5e5, 1.5e5))
    damping: Float[ArrayLike, "2 *#batch"] = array_field((100.0, 30.0))
    engage: Float[ArrayLike, "*#batch"] = array_field(1e-4)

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


def switched_off_stops() -> EndStops:
    """End stops that no joint reaches, at -inf and +inf: no penetration, so the spring and
    the damper of :func:`contact_torque` give exactly zero, as a plant without stops
    (``Plant.stops=None``) does. A program built for a plant with stops runs one without
    them on these."""
    return EndStops(lower=(-jnp.inf, -jnp.inf), upper=(jnp.inf, jnp.inf))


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
