"""Controller-side signals on a rollout's save grid, from the law there (re-evaluated, or as
recorded by a sampled run):
:class:`Signals` (demand, error, commanded and applied current, the PPC envelope (10) and
the margin to it, the backstepping's model estimate against the true model term (28), the
end stops' contact torque), :func:`signals` for a :class:`Rollout`, and
:func:`law_signals`, the law's part at one state (also the fast loop's save grid).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._control._controller import AbstractController, ControlOutput
from .._control._ppc import envelope, envelope_margin
from .._model import Plant, contact_torque, model_torque, read_pressure
from ._rollout import Rollout


class Signals(eqx.Module):
    """Controller-side signals on the save grid, from the law's output there.

    u_cmd, u (applied, saturated) [mA]; q_d, e [rad]; bound_lo, bound_hi [rad];
    margin (T,): distance to the envelope as a fraction of its half-width; F_hat, F_true
    [N m] for the backstepping controllers (NaN otherwise), with F_true the model term (28)
    of the simulated plant (which has no end-stop contact: no controller knows the stops);
    tau_contact [N m]: the end stops' contact torque on each joint.
    """

    q_d: Float[ArrayLike, "*T 2"]
    e: Float[ArrayLike, "*T 2"]
    u_cmd: Float[ArrayLike, "*T 2"]
    u: Float[ArrayLike, "*T 2"]
    bound_lo: Float[ArrayLike, "*T 2"]
    bound_hi: Float[ArrayLike, "*T 2"]
    margin: Float[ArrayLike, "*T"]
    F_hat: Float[ArrayLike, "*T 2"]
    F_true: Float[ArrayLike, "*T 2"]
    tau_contact: Float[ArrayLike, "*T 2"]


def signals(
    rollout: Rollout, plant: Plant, controller: AbstractController, demand, umax=jnp.inf
) -> Signals:
    """Evaluate the law and the envelope on the rollout's save grid (jit/vmap-able).

    For a sampled controller the grid is made of sample instants, so these are exactly
    the held currents; where the rollout recorded the law's output there
    (``Rollout.law_output``, the adaptive path's sampled runs), it is used instead of
    evaluating the law again."""

    return _signals(rollout, plant, controller, demand, jnp.asarray(umax, dtype=rollout.q.dtype))


@eqx.filter_jit  # (called outside jit, one program instead of one per operation)
def _signals(rollout, plant, controller, demand, umax) -> Signals:
    if rollout.sample_period is not None:
        controller = controller.sampled(rollout.sample_period)

    def at(t, q, qdot, p_L, c, seen=None, u_applied=None, p_b=None, out=None):
        p_seen = read_pressure(plant, p_L, p_b)  # (with chambers: Hydraulics.reading)
        out, base = law_signals(controller, demand, umax, t, q, qdot, p_seen, c, seen, out)
        if u_applied is not None:
            base["u"] = u_applied
        lo, hi = envelope(controller.ppc, t)
        if "F_hat" in out.aux:
            f_hat = out.aux["F_hat"]
            f_true = model_torque(
                plant.arm, plant.actuator, q, qdot, out.aux["alpha1dot"], out.aux["alpha1"]
            )
        else:
            f_hat = f_true = jnp.full((2,), jnp.nan)
        return Signals(
            **base,
            bound_lo=lo,
            bound_hi=hi,
            F_hat=f_hat,
            F_true=f_true,
            tau_contact=contact_torque(plant.stops, q, qdot),
        )

    return jax.vmap(at)(
        rollout.ts,
        rollout.q,
        rollout.qdot,
        rollout.p_L,
        rollout.ctrl,
        rollout.measured,
        rollout.u_applied,
        rollout.p_b,
        rollout.law_output,
    )


def law_signals(
    controller, demand, umax, t, q, qdot, p_L, c, seen=None, out=None
) -> tuple[ControlOutput, dict]:
    """The law's output at one state and (q_d, e, u_cmd, u, margin) of :class:`Signals`
    from it; ``seen``: what the law reads there (q_m, qdot_m, p_m) when that is not the
    state (sensors); ``out``: the law's output there when it was recorded as the law ran
    (``Rollout.law_output``), else the law is evaluated; works on batch-last arrays too
    (the sweep's save grid). The error and the margin are the true ones."""
    if out is None:
        out = controller(t, *((q, qdot, p_L) if seen is None else seen), c, demand)
    qd = demand(t)
    return out, {
        "q_d": qd,
        "e": q - qd,
        "u_cmd": out.u,
        "u": jnp.clip(out.u, -umax, umax),
        "margin": envelope_margin(controller.ppc, t, q - qd),
    }
