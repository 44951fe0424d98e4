"""The array fields of the model's parameter classes (:class:`ArmParams`,
:class:`ActuatorParams`, :class:`EndStops`, :class:`Hydraulics`, :class:`Valve`,
:class:`Sensors`): each converts its value to a float array, so that a parameter may be a
number, a per-joint pair or a batch of either."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp


def as_float_array(x):
    return jnp.asarray(x, dtype=float)


def array_field(default):
    return eqx.field(converter=as_float_array, default=default)
