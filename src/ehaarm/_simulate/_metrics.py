"""Scalar metrics of one rollout, as pure jnp functions (jit- and vmap-able), shared by the
CLI summary, the reproduction report, the sweep and the tuner.

Angles come out in deg, currents in mA, times in s. Only saved times marked valid count;
a rollout that stopped early has its metrics computed over what it ran, and its status says
that it stopped.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import ArrayLike, Bool, Float

from .._units import DEG
from ._rollout import ENVELOPE, Rollout
from ._scenarios import STEADY_FROM_S
from ._signals import Signals


class Metrics(eqx.Module):
    """steady_max_e (2,) [deg]: max |e_i| for t >= 10 s (NaN if the run stopped early or ended before steady_from); rms_e (2,) [deg] over the run;
    peak_u (2,) [mA] applied; peak_u_cmd (2,) [mA] commanded; sat_frac [-]: fraction of
    saved times with either current saturated; u2_int (2,) [mA^2 s]: integral of u^2;
    min_margin [-]: smallest distance to the PPC envelope as a fraction of its half-width;
    envelope_held: the run reached its end (status OK: not stopped for leaving the envelope,
    at the sample instant where it left, which need not be a saved time, nor for a solver
    failure) with the error inside the envelope at every saved time;
    t_violation [s]: first saved time outside the envelope, or the stop time of a run
    stopped for leaving it (inf if neither);
    t_contact (2,) [s]: time each joint spent on an end stop (saved times with a contact
    torque, times the save step)."""

    steady_max_e: Float[ArrayLike, "2"]
    rms_e: Float[ArrayLike, "2"]
    peak_u: Float[ArrayLike, "2"]
    peak_u_cmd: Float[ArrayLike, "2"]
    sat_frac: Float[ArrayLike, ""]
    u2_int: Float[ArrayLike, "2"]
    min_margin: Float[ArrayLike, ""]
    envelope_held: Bool[ArrayLike, ""]
    t_violation: Float[ArrayLike, ""]
    t_contact: Float[ArrayLike, "2"]


def saturated(u_cmd, umax):
    """Per joint, whether the commanded current exceeds the rail: |u_cmd| > umax (to a
    relative 1e-12, so a current clipped exactly at the rail does not count). The one
    definition of saturation: ``Metrics.sat_frac`` is the fraction of saved times with
    either joint saturated, the claims' per-joint fractions count each joint."""
    return abs(u_cmd) > umax * (1 + 1e-12)


def metrics(
    rollout: Rollout, sig: Signals, umax=jnp.inf, steady_from: float = STEADY_FROM_S
) -> Metrics:
    """The scalar :class:`Metrics` of one rollout from its :func:`signals` (angles in deg,
    currents in mA, times in s), over the saved times marked valid only. ``umax`` [mA] is
    the saturation that ``sat_frac`` counts (inf: none); ``steady_from`` [s] starts the
    steady-state window of ``steady_max_e`` (default 10 s). Pure jnp: jit- and
    vmap-able."""
    dtype = rollout.ts.dtype
    return _metrics(
        rollout, sig, jnp.asarray(umax, dtype=dtype), jnp.asarray(steady_from, dtype=dtype)
    )


@eqx.filter_jit  # (called outside jit, one program instead of one per operation)
def _metrics(rollout, sig, umax, steady_from) -> Metrics:
    valid = rollout.valid
    ts = rollout.ts
    v2 = valid[:, None]
    absE = jnp.where(v2, jnp.abs(sig.e), 0.0)
    steady = v2 & (ts[:, None] >= steady_from)
    n_valid = jnp.maximum(jnp.sum(valid), 1)
    dt = ts[1] - ts[0]
    u = jnp.where(v2, sig.u, 0.0)
    either = jnp.any(saturated(sig.u_cmd, umax), axis=1) & valid
    margin = jnp.where(valid, sig.margin, jnp.inf)
    outside = valid & (sig.margin <= 0)
    left = rollout.status == ENVELOPE  # stopped where it left the envelope
    # a run that stopped early has no steady state to speak of
    ran = (rollout.status == 0) & jnp.any(steady)
    return Metrics(
        steady_max_e=jnp.where(ran, jnp.max(jnp.where(steady, absE, 0.0), axis=0) / DEG, jnp.nan),
        rms_e=jnp.sqrt(jnp.sum(absE**2, axis=0) / n_valid) / DEG,
        peak_u=jnp.max(jnp.abs(u), axis=0),
        peak_u_cmd=jnp.max(jnp.where(v2, jnp.abs(sig.u_cmd), 0.0), axis=0),
        sat_frac=jnp.sum(either) / n_valid,
        u2_int=jnp.sum(u**2, axis=0) * dt,
        min_margin=jnp.min(margin),
        envelope_held=~jnp.any(outside) & (rollout.status == 0),
        t_violation=jnp.minimum(
            jnp.min(jnp.where(outside, ts, jnp.inf)), jnp.where(left, rollout.t_stop, jnp.inf)
        ),
        t_contact=jnp.sum(v2 & (sig.tau_contact != 0), axis=0) * dt,
    )
