"""Prescribed performance constraint: the performance function of Definition 2, the
transform (12)-(14) and the gain r_i of (17).

All functions work per joint on arrays of shape (2,). Errors e are in rad; the bounds
k_lo < 0 < k_hi are in rad too (the paper's -100 deg, +100 deg), and rho is dimensionless,
so the envelope is k rho(t) in rad.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from .._errors import EhaarmError
from .._units import DEG

# How close to the envelope the transform is evaluated before it is clamped, as a fraction
# of the envelope's width: keeps (12) finite so that a violation is reported by the
# simulation's status instead of surfacing as NaN.
_CLAMP = 1e-9


def _arr(x):
    return jnp.asarray(x, dtype=float)


class PPC(eqx.Module):
    """Prescribed performance envelope k_lo rho(t) < e(t) < k_hi rho(t).

    Attributes:
        k_lo, k_hi: bounds of (10) [rad], per joint; k_lo < 0 < k_hi.
        rho0, rho_inf: rho(0) and rho(inf) of Definition 2 (dimensionless),
            rho_inf < rho0 < 1 (errata: Definition 2's limit is t -> inf).
        lam: decay rate lambda [1/s].
    """

    k_lo: Float[ArrayLike, "2 *#batch"] = eqx.field(
        converter=_arr, default=(-100 * DEG, -100 * DEG)
    )
    k_hi: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr, default=(100 * DEG, 100 * DEG))
    rho0: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr, default=(0.95, 0.95))
    rho_inf: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr, default=(0.02, 0.02))
    lam: Float[ArrayLike, "*#batch"] = eqx.field(converter=_arr, default=0.5)

    def check(self) -> "PPC":
        """Raise :class:`EhaarmError` unless the parameters satisfy Definition 2 and (10).

        Kept out of ``__check_init__`` so that traced copies (inside jit or grad) pass."""

        k_lo, k_hi = np.asarray(self.k_lo), np.asarray(self.k_hi)
        r0, ri, lam = np.asarray(self.rho0), np.asarray(self.rho_inf), np.asarray(self.lam)
        if not (np.all(k_lo < 0) and np.all(k_hi > 0)):
            raise EhaarmError("PPC bounds need k_lo < 0 < k_hi")
        if not (np.all(ri > 0) and np.all(ri < r0) and np.all(r0 <= 1)):
            raise EhaarmError("PPC needs 0 < rho_inf < rho0 <= 1 (Definition 2)")
        if not lam > 0:
            raise EhaarmError("PPC decay rate lambda must be > 0")
        return self


def rho(ppc: PPC, t) -> Float[ArrayLike, "2 *#batch"]:
    """Performance function of Definition 2: (rho0 - rho_inf) exp(-lam t) + rho_inf."""
    return (ppc.rho0 - ppc.rho_inf) * jnp.exp(-ppc.lam * t) + ppc.rho_inf


def envelope(ppc: PPC, t) -> tuple[Float[ArrayLike, "2 *#batch"], Float[ArrayLike, "2 *#batch"]]:
    """The error envelope (k_lo rho(t), k_hi rho(t)) in rad."""
    r = rho(ppc, t)
    return ppc.k_lo * r, ppc.k_hi * r


def margin_within(e, lo, hi, axis: int = 0):
    """Smallest distance of e to the bounds (lo, hi) over the joint ``axis``, as a fraction
    of the half-width (hi - lo) / 2: > 0 inside, <= 0 on or outside. The one definition of
    the envelope margin (saved trajectories hold e and the bounds, so the claims use it
    there too)."""
    half = 0.5 * (hi - lo)
    return jnp.min(jnp.minimum(e - lo, hi - e) / half, axis=axis)


def envelope_margin(ppc: PPC, t, e) -> Float[ArrayLike, "*#batch"]:
    """Smallest distance of e to the envelope, as a fraction of the envelope's half-width;
    > 0 inside, <= 0 on or outside. Finite for any finite e."""
    lo, hi = envelope(ppc, t)
    return margin_within(e, lo, hi)


def _clamp(ppc: PPC, s):
    width = ppc.k_hi - ppc.k_lo
    return jnp.clip(s, ppc.k_lo + _CLAMP * width, ppc.k_hi - _CLAMP * width)


def transform_inv(ppc: PPC, s: Float[ArrayLike, "2 *#batch"]) -> Float[ArrayLike, "2 *#batch"]:
    """z = T^{-1}(s) of (12), s = e / rho, in the form log(1 - s/k_lo) - log(1 - s/k_hi).

    Outside (k_lo, k_hi) the argument is clamped just inside, so the value stays finite;
    :func:`envelope_margin` is how a caller learns of the violation.
    """
    s = _clamp(ppc, s)
    return jnp.log1p(-s / ppc.k_lo) - jnp.log1p(-s / ppc.k_hi)


def transform(ppc: PPC, z: Float[ArrayLike, "2 *#batch"]) -> Float[ArrayLike, "2 *#batch"]:
    """s = T(z) of (13): k_lo k_hi (e^z - 1) / (k_lo e^z - k_hi), overflow-free for any z."""
    k_lo, k_hi = ppc.k_lo, ppc.k_hi
    pos = z > 0
    zn = jnp.where(pos, 0.0, z)  # branch for z <= 0: e^z <= 1
    zp = jnp.where(pos, z, 0.0)  # branch for z > 0: divide through by e^z
    neg_branch = k_lo * k_hi * jnp.expm1(zn) / (k_lo * jnp.exp(zn) - k_hi)
    pos_branch = k_lo * k_hi * (-jnp.expm1(-zp)) / (k_lo - k_hi * jnp.exp(-zp))
    return jnp.where(pos, pos_branch, neg_branch)


def transform_slope(ppc: PPC, z: Float[ArrayLike, "2 *#batch"]) -> Float[ArrayLike, "2 *#batch"]:
    """dT/dz of (14): k_lo (k_lo - k_hi) e^z / (k_hi (k_lo e^z / k_hi - 1)^2)."""
    k_lo, k_hi = ppc.k_lo, ppc.k_hi
    ez = jnp.exp(jnp.minimum(z, 700.0))
    return k_lo * (k_lo - k_hi) * ez / (k_hi * (k_lo * ez / k_hi - 1.0) ** 2)


def r_gain(
    ppc: PPC, s: Float[ArrayLike, "2 *#batch"], rho_t: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """r_i of (17): (k_hi - k_lo) / ((k_hi - s)(s - k_lo) rho), i.e. dT^{-1}/ds / rho."""
    s = _clamp(ppc, s)
    return (ppc.k_hi - ppc.k_lo) / ((ppc.k_hi - s) * (s - ppc.k_lo) * rho_t)


def error_state(
    ppc: PPC, t, e
) -> tuple[Float[ArrayLike, "2 *#batch"], Float[ArrayLike, "2 *#batch"]]:
    """(z1, r) for tracking error e at time t: (12) and (17)."""
    r_t = rho(ppc, t)
    s = e / r_t
    return transform_inv(ppc, s), r_gain(ppc, s, r_t)
