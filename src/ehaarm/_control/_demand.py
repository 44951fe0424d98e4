"""Joint-angle demands x1d(t) and their exact time derivatives (by forward-mode autodiff)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float


def _arr(x):
    return jnp.asarray(x, dtype=float)


class SineDemand(eqx.Module):
    """q_d(t) = amplitude sin(omega t) + offset, per joint (rad, rad/s, rad)."""

    amplitude: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr)
    omega: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr)
    offset: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr)

    def __call__(self, t) -> Float[ArrayLike, "2 *#batch"]:
        return self.amplitude * jnp.sin(self.omega * t) + self.offset


def demand_and_rate(
    demand, t
) -> tuple[Float[ArrayLike, "2 *#batch"], Float[ArrayLike, "2 *#batch"]]:
    """(x1d(t), x1d'(t)); differentiable again in t, so alpha1dot gets x1d'' exactly."""
    t = jnp.asarray(t, dtype=float)
    return jax.jvp(demand, (t,), (jnp.ones_like(t),))
