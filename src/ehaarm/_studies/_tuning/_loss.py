"""The tuning cost of one rollout and the objectives over a batch of plants.

The cost of one rollout (all integrals by the rectangle rule on the save grid, divided by the
horizon t1, so the loss is a time average in deg^2):

    L = (1/t1) [ int_{t >= error_from} |e|^2 dt                      (e in deg)
               + w_u   int |u|^2 dt                                  (u applied, mA)
               + w_sat int sum_i relu(|u_cmd,i| - umax)^2 dt         (mA)
               + w_env int (relu(delta - m) / delta)^2 dt ]          (m: envelope margin)

plus, for the backstepping laws under sampled control, a term of the gains alone:

    + w_stab sum_i ln(max(1, |1 - C3_i (1 - exp(-b0 T)) / b0|))

the e-folds by which one period of zero-order hold at least grows the pressure error z3
when the nominal sampled pressure loop is unstable (``Backstepping.sampled_pressure_factor``),
0 when it contracts. It gives a direction from a start whose rollouts all run away, where
the per-plant terms have none (their gradients are dropped), and in CMA-ES's ranking it
works as a constraint: a candidate with an unstable pressure loop ranks behind every one
with a stable loop, whatever its rollouts did.

with m the distance of e to the PPC envelope as a fraction of its half-width
(:func:`ehaarm.envelope_margin`, as :class:`ehaarm.Signals` holds it); the last term is a smooth (C^1) barrier that starts
at m = delta and keeps growing outside the envelope (m < 0), where a log barrier would be
undefined. Rollouts run with ``stop_on_violation=False``: an early stop is a discontinuity
in t1 that gradients cannot see, so the barrier carries that information instead.

The objective over a batch is the mean of the plants' costs, or their CVaR (the mean of the
worst ALPHA fraction, :func:`parse_objective`), over the rollouts that ran.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from ..._errors import EhaarmError, SpecError
from ..._errors import template_text as _text
from ..._units import DEG

# Caps of the per-time cost terms (see rollout_cost): the PPC bound k [deg], and a current
# excess [mA] five times the bench's saturation.
E_CAP_DEG = 100.0
U_CAP_MA = 100.0
# A rollout whose margin went below this (the error beyond the envelope by this many
# half-widths) has run away: its cost counts, its gradient (through a clamped law, often
# astronomically large) does not.
DIVERGED_MARGIN = -1.0


@dataclasses.dataclass(frozen=True)
class LossWeights:
    """Weights of the tuning cost (module docstring).

    Attributes:
        w_u: weight of the integral of u^2 [deg^2/mA^2]: 1e-3 makes a steady 10 mA on both
            joints cost as much as a 0.45 deg RMS error.
        w_sat: weight of the squared excess of the commanded current over umax
            [deg^2/mA^2]; ignored when umax is infinite.
        w_env: weight of the envelope barrier [deg^2]: the cost per second of sitting on
            the envelope (m = 0), relative to 1 deg^2 of squared error.
        delta: margin [-] (fraction of the envelope's half-width) below which the barrier
            acts; in (0, 1].
        error_from: start of the error integral [s]; 0 counts the initial transient.
        w_stab: weight of the sampled pressure loop's instability [deg^2 per e-fold of
            growth per period]: 1e4 makes one e-fold cost about as much as a rollout that
            runs away on the rails (1e4-2e4 deg^2).
    """

    w_u: float = 1e-3
    w_sat: float = 1.0
    w_env: float = 100.0
    delta: float = 0.2
    error_from: float = 0.0
    w_stab: float = 1e4

    def check(self) -> "LossWeights":
        for k in ("w_u", "w_sat", "w_env", "w_stab"):
            v = getattr(self, k)
            if not (v >= 0 and math.isfinite(v)):
                raise EhaarmError(f"loss weight {k} must be a finite number >= 0, got {v}")
        if not (0 < self.delta <= 1):
            raise EhaarmError(f"envelope margin delta must be in (0, 1], got {self.delta}")
        if not (self.error_from >= 0 and math.isfinite(self.error_from)):
            raise EhaarmError(f"error_from must be >= 0 s, got {self.error_from}")
        return self


def rollout_cost(rollout, sig, controller, weights: LossWeights, umax) -> dict:
    """The four terms of the cost of one rollout (time averages, deg^2), and their sum."""
    ts = rollout.ts
    dt = ts[1] - ts[0]
    t1 = ts[-1] - ts[0]
    valid = rollout.valid
    w = jnp.where(valid, dt, 0.0)
    # Caps keep the cost of a rollout that ran away (left the envelope, where the law's
    # transform is clamped) large but finite; inside the caps the cost is the plain one.
    e_deg = jnp.clip(sig.e / DEG, -E_CAP_DEG, E_CAP_DEG)
    err = jnp.sum(jnp.where(ts >= weights.error_from, w, 0.0) * jnp.sum(e_deg**2, axis=1))
    energy = jnp.sum(w * jnp.sum(sig.u**2, axis=1))
    umax = jnp.asarray(umax, dtype=ts.dtype)
    finite_umax = jnp.isfinite(umax)
    excess = jnp.clip(jnp.abs(sig.u_cmd) - jnp.where(finite_umax, umax, 0.0), 0.0, U_CAP_MA)
    sat = jnp.where(finite_umax, jnp.sum(w * jnp.sum(excess**2, axis=1)), 0.0)
    m = sig.margin
    m_valid = jnp.where(valid, m, jnp.inf)
    env = jnp.sum(w * (jax.nn.relu(weights.delta - jnp.maximum(m, -1.0)) / weights.delta) ** 2)
    parts = {
        "error": err / t1,
        "effort": weights.w_u * energy / t1,
        "saturation": weights.w_sat * sat / t1,
        "envelope": weights.w_env * env / t1,
    }
    parts["total"] = parts["error"] + parts["effort"] + parts["saturation"] + parts["envelope"]
    parts["min_margin"] = jnp.min(m_valid)
    return parts


def pressure_instability(controller, period) -> Float[ArrayLike, ""]:
    """sum_i ln(max(1, |rho_i|)) of the sampled pressure loop's per-period factors rho
    (``sampled_pressure_factor``): 0 when every joint's loop contracts, or for continuous
    control, or for a controller without that loop."""
    factor = getattr(controller, "sampled_pressure_factor", None)
    if period is None or factor is None:
        return jnp.zeros(())
    return jnp.sum(jnp.log(jnp.maximum(jnp.abs(factor(period)), 1.0)))


def parse_objective(text: str) -> float | None:
    """``mean`` (None) or ``cvar:ALPHA`` (the mean of the worst ALPHA fraction of the
    plants' costs, ALPHA in (0, 1])."""
    if text == "mean":
        return None
    name, sep, a = text.partition(":")
    try:
        alpha = float(a) if name == "cvar" and sep else math.nan
    except ValueError:
        alpha = math.nan
    if not (0.0 < alpha <= 1.0):
        raise SpecError(
            "objective",
            "{objective} expects mean or cvar:ALPHA with ALPHA in (0, 1] (e.g. cvar:0.2), "
            f"got {_text(repr(text))}",
        )
    return alpha


def plant_weights(total, ok, cvar):
    """Each plant's weight in the objective: 1/n over the rollouts that ran (mean), or 1/k
    over the k = ceil(cvar * n) costliest of them (CVaR); failed rollouts weigh 0."""
    n_ok = jnp.maximum(jnp.sum(ok), 1)
    if cvar is None:
        return jnp.where(ok, 1.0, 0.0) / n_ok
    k = jnp.maximum(jnp.ceil(cvar * n_ok), 1)
    c = jnp.where(ok, total, -jnp.inf)
    rank = jnp.argsort(jnp.argsort(-c))  # 0 = the costliest
    return jnp.where(ok & (rank < k), 1.0 / k, 0.0)


def reduce_costs(parts, ok, cvar=None):
    """The objective (``total``: the mean, or the CVaR, of the plants' costs over the
    rollouts that ran), the mean of each cost term, the worst plant's cost, the smallest
    margin, and the counts of failed and run-away rollouts."""
    n_ok = jnp.maximum(jnp.sum(ok), 1)
    out = {
        k: jnp.sum(jnp.where(ok, v, 0.0)) / n_ok
        for k, v in parts.items()
        if k not in ("ok", "min_margin")
    }
    out["mean"] = out["total"]
    out["total"] = jnp.sum(
        plant_weights(parts["total"], ok, cvar) * jnp.where(ok, parts["total"], 0.0)
    )
    out["worst"] = jnp.max(jnp.where(ok, parts["total"], -jnp.inf))
    # no rollout ran: no cost to report (not a zero one)
    none = ~jnp.any(ok)
    for k in [k for k in out if k not in ("min_margin",)]:
        out[k] = jnp.where(none, jnp.inf, out[k])
    out["min_margin"] = jnp.min(jnp.where(ok, parts["min_margin"], jnp.inf))
    out["failed"] = jnp.sum(~ok)
    out["diverged"] = jnp.sum(ok & (parts["min_margin"] < DIVERGED_MARGIN))
    return out, n_ok


@functools.partial(jax.jit, static_argnames="cvar")
def objectives(parts, cvar=None) -> dict:
    """:func:`reduce_costs` of each of K parameter sets' per-plant terms ((K, B) arrays)."""
    return jax.vmap(lambda p: reduce_costs(p, p["ok"], cvar)[0])(parts)
