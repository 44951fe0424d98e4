"""The controller interface shared by PID, TBC and ANNC."""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple

import equinox as eqx
from jaxtyping import ArrayLike, Float, PyTree


class ControlOutput(NamedTuple):
    """What a controller returns at one instant.

    u: commanded valve current [mA] (before saturation), (2,).
    state_dot: time derivative of the controller's own state (same PyTree as its state).
    aux: named signals for outputs and plots (alpha1, alpha1dot, F_hat, z1, z2, z3 where
        they exist); the same keys at every call of one controller.
    """

    u: Float[ArrayLike, "2 *#batch"]
    state_dot: PyTree
    aux: dict[str, Any]


class AbstractController(eqx.Module):
    """A controller maps (t, plant measurement, its own state, demand) to a current.

    It only ever reads its own (nominal) parameters, never the simulated plant's.
    Every controller has a field ``ppc``: the envelope it is scored against; the backstepping
    controllers also design with it.

    Two optional parts of the interface:

    - :meth:`gain_table` names the gains a user may set (``--gains``) or tune;
    - ``batch_last_safe`` (a class attribute, default False) declares that the law also runs
      on the sweep's batch-last layout: every per-joint array may carry trailing batch
      axes, (2,) becoming (2, B) and a per-sample scalar () becoming (B,), so the law must
      index joints on the leading axis (``q[0]``, ``x[:, None]``-free broadcasting), reduce
      only over explicit leading axes (``sum(axis=0)``, never ``axis=-1`` or a bare
      ``sum()``), and stack joints with ``jnp.stack([a, b])`` (axis 0). The sweep runs a
      controller that does not declare it under plain ``vmap`` (slower on a CPU, same
      numbers).
    """

    batch_last_safe: ClassVar[bool] = False

    @abc.abstractmethod
    def init_state(self, t0, q, qdot, p_L) -> PyTree:
        """The controller's initial state (an empty tuple if it has none)."""

    @abc.abstractmethod
    def __call__(self, t, q, qdot, p_L, state, demand) -> ControlOutput:
        """The control law at time t."""

    def sampled(self, period: float) -> "AbstractController":
        """This controller as run digitally at period T: its state then advances by forward
        Euler steps of T, so any internal filter faster than T must be slowed to T."""
        return self

    def gain_table(self) -> dict[str, Callable[[Any], Any]]:
        """The gains of this controller by name, each mapped to a function that selects the
        array field holding it (as for ``eqx.tree_at``). Gains are positive; the tuner
        optimises them as log-gains (the PPC's rho0 and rho_inf through sigmoids). Default:
        no named gains."""
        return {}

    @property
    def uses_ppc(self) -> bool:
        """Whether the law itself is defined only inside the envelope (the backstepping
        laws are; PID is not)."""
        return False
