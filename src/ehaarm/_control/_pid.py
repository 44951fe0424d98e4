"""The PID comparison controller of section IV."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from ._controller import AbstractController, ControlOutput
from ._demand import demand_and_rate
from ._ppc import PPC


def _arr(x):
    return jnp.asarray(x, dtype=float)


class PID(AbstractController):
    """u = kp (q_d - q) + ki int (q_d - q) dt + kd (qdot_d - qdot), per joint.

    Gains act on errors in rad and give mA: kp [mA/rad], ki [mA/(rad s)], kd [mA s/rad].
    The state is the integral of the error [rad s]. ``ppc`` is only the envelope the run
    is scored against; PID does not use it.
    """

    kp: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr, default=(140.0, 140.0))
    ki: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr, default=(17.0, 17.0))
    kd: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr, default=(7.0, 7.0))
    ppc: PPC = eqx.field(default_factory=PPC)

    batch_last_safe = True

    def gain_table(self):
        """The named gains kp, ki, kd."""
        return {"kp": lambda c: c.kp, "ki": lambda c: c.ki, "kd": lambda c: c.kd}

    def init_state(self, t0, q, qdot, p_L):
        """The error's integral [rad s], zero at the start."""
        return jnp.zeros_like(q)

    def __call__(self, t, q, qdot, p_L, state, demand) -> ControlOutput:
        qd, qd_dot = demand_and_rate(demand, t)
        err = qd - q
        u = self.kp * err + self.ki * state + self.kd * (qd_dot - qdot)
        return ControlOutput(u=u, state_dot=err, aux={})
