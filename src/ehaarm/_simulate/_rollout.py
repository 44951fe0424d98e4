"""A rollout and how it ended: :class:`Rollout` (one simulated run on a uniform save grid),
its :class:`Status` (OK, SOLVER, NONFINITE, ENVELOPE: the error left the PPC envelope of
(10)) with :data:`STATUS_NAMES`, and the pieces both paths (adaptive and fixed-step) build
one with: :func:`whole_steps` (the check of every time grid), :func:`all_finite`,
:func:`where_advanced` (a step that ends the run freezes its state) and, in the fast loop,
:func:`step_status`.

The solve never returns a failure as plausible numbers: ``Rollout.status`` says OK, SOLVER
(the solver gave up: step limit, step size collapse), NONFINITE, or ENVELOPE (the error left
the PPC envelope, for controllers whose law needs it). Saved values after the stop time are
masked by ``Rollout.valid``.
"""

from __future__ import annotations

import enum
import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Bool, Float, Int, PyTree

from .._errors import EhaarmError


class Status(enum.IntEnum):
    """How a rollout ended (``Rollout.status`` holds the integer value, as diffrax's
    ``RESULTS`` do for a solve)."""

    OK = 0
    """The run reached t1."""
    SOLVER = 1
    """The adaptive solver gave up (step limit, step size collapse); fixed steps never."""
    NONFINITE = 2
    """A step produced a non-finite state."""
    ENVELOPE = 3
    """The error left the PPC envelope (controllers whose law is defined only inside)."""

    @property
    def text(self) -> str:
        """The status in words, as summaries and trajectory files write it
        (:data:`STATUS_NAMES`)."""
        return STATUS_NAMES[self]


OK = Status.OK
"""``Status.OK`` (0): the run reached t1."""
SOLVER = Status.SOLVER
"""``Status.SOLVER`` (1): the adaptive solver gave up (step limit, step size collapse)."""
NONFINITE = Status.NONFINITE
"""``Status.NONFINITE`` (2): a step produced a non-finite state."""
ENVELOPE = Status.ENVELOPE
"""``Status.ENVELOPE`` (3): the error left the PPC envelope of (10)."""
STATUS_NAMES = {
    Status.OK: "ok",
    Status.SOLVER: "solver failure",
    Status.NONFINITE: "non-finite state",
    Status.ENVELOPE: "PPC envelope violated",
}
"""The words used in summaries and trajectory files, per :class:`Status`
(``STATUS_NAMES[int(rollout.status)]``)."""


class Rollout(eqx.Module):
    """One simulated run on a uniform save grid.

    ts (T,) [s]; q, qdot (T, 2) [rad, rad/s]; p_L (T, 2) [Pa] (with chambers, the force's
    p_a - alpha p_b); ctrl: the controller state
    with a leading time axis; valid (T,): saved times up to the stop; status, t_stop,
    num_steps: as described in the module docstring.
    """

    ts: Float[ArrayLike, " T"]
    q: Float[ArrayLike, "T 2"]
    qdot: Float[ArrayLike, "T 2"]
    p_L: Float[ArrayLike, "T 2"]
    ctrl: PyTree
    valid: Bool[ArrayLike, " T"]
    status: Int[ArrayLike, "*#batch"]
    t_stop: Float[ArrayLike, "*#batch"]
    num_steps: Int[ArrayLike, "*#batch"]
    sample_period: float | None = eqx.field(static=True, default=None)
    # sampled control with sensors or a delay (``Plant.sensors``, ``Plant.delay``): what the
    # law read at each saved sample instant, (q_m, qdot_m, p_m) (T, 2) each, and the
    # current the valve got there (T, 2) [mA] (continuous control with a delay: that
    # current alone); None without them
    measured: tuple | None = None
    u_applied: Float[ArrayLike, "T 2"] | None = None
    # a plant with chambers (``Hydraulics.rod``): the annulus' pressure p_b (T, 2) [Pa]
    # (p_a = p_L + alpha p_b); None without them
    p_b: Float[ArrayLike, "T 2"] | None = None
    # sampled control: the law's output at each saved sample instant (u and aux, with
    # leading time axes; state_dot None), recorded as the law ran, so that the signals need
    # not evaluate it again; None under continuous control
    law_output: tuple | None = None


def whole_steps(
    total: float,
    step: float,
    total_name: str = "t1",
    step_name: str = "the save step",
    hint: str = "",
) -> int:
    """The number of steps ``step`` in ``total`` when ``total`` is a positive whole multiple
    of it (to 1e-9 relative), else an :class:`EhaarmError` that names both. The one check of
    every time grid: horizon against save step, save step against sample period or fixed
    step."""
    if not (step > 0 and math.isfinite(step)):
        raise EhaarmError(f"{step_name} must be a positive number of seconds, got {step!r}")
    if not (total > 0 and math.isfinite(total)):
        raise EhaarmError(f"{total_name} must be a positive number of seconds, got {total!r}")
    ratio = total / step
    if not math.isfinite(ratio) or ratio > 2**53:
        raise EhaarmError(
            f"{total_name} = {total:g} s is too many steps of {step_name} {step:g} s; use a "
            "larger step"
        )
    n = int(round(ratio))
    if n < 1 or abs(n * step - total) > 1e-9 * max(1.0, abs(total)):
        raise EhaarmError(
            f"{total_name} = {total:g} s must be a positive multiple of {step_name} {step:g} s{hint}"
        )
    return n


def all_finite(tree, batch_last: bool = False) -> Bool[ArrayLike, "*#batch"]:
    """Whether every entry of the state is finite; with ``batch_last``, per entry of the
    arrays' trailing (batch) axis."""
    leaves = jax.tree_util.tree_leaves(tree)
    per_leaf = [
        jnp.all(jnp.isfinite(x), axis=tuple(range(x.ndim - 1)) if batch_last else None)
        for x in leaves
    ]
    return jnp.all(jnp.stack(per_leaf), axis=0)


def step_status(status, new, t, t_stop):
    """The run's (status, t_stop, advance) after a step from t whose own outcome is ``new``:
    a running sample takes ``new`` and stops at t unless it is OK (``advance``: the step's
    state is kept); a stopped one keeps its status and stop time."""
    running = status == OK
    advance = running & (new == OK)
    t_stop = jnp.where(running & ~advance, t, t_stop)
    return jnp.where(running, new, status).astype(jnp.int32), t_stop, advance


def where_advanced(advance, old, new):
    """``new`` where the step advanced, else ``old`` (per leaf of two like pytrees)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(advance, b, a), old, new)
