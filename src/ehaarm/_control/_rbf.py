"""Gaussian RBF networks of (26)-(27): one network per joint, input X = [x1, x2, alpha1,
alpha1dot] (8-D) mapped to [-1, 1]^8 by a fixed affine normalisation stored with the weights.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jaxtyping import ArrayLike, Float

from .._model import JOINT_RANGE_DEG, materialize
from .._units import DEG

INPUT_DIM = 8
DEFAULT_NODES = (68, 57)
# Default input ranges, used until a pretraining run measures the data: the joint ranges of
# section IV for x1 [rad], +-4 rad/s for x2 and alpha1 (the demands peak near 1.8 rad/s),
# +-30 rad/s^2 for alpha1dot.
_Q_LO = np.array([lo for lo, _ in JOINT_RANGE_DEG]) * DEG
_Q_HI = np.array([hi for _, hi in JOINT_RANGE_DEG]) * DEG
DEFAULT_IN_LO = np.concatenate([_Q_LO, [-4.0, -4.0], [-4.0, -4.0], [-30.0, -30.0]])
DEFAULT_IN_HI = np.concatenate([_Q_HI, [4.0, 4.0], [4.0, 4.0], [30.0, 30.0]])


def _arr(x):
    return jnp.asarray(x, dtype=float)


class RBFNet(eqx.Module):
    """S(X) of (27) with centres mu_j in [-1, 1]^8 and widths sigma_j^2.

    Attributes:
        centres: (k, 8) node centres, in normalised input coordinates.
        sigma2: (k,) squared widths sigma_j^2 (the paper: 1).
        in_lo, in_hi: (8,) physical input values mapped to -1 and +1.
    """

    centres: Float[ArrayLike, "k 8 *#batch"] = eqx.field(converter=_arr)
    sigma2: Float[ArrayLike, "k *#batch"] = eqx.field(converter=_arr)
    in_lo: Float[ArrayLike, "8 *#batch"] = eqx.field(converter=_arr)
    in_hi: Float[ArrayLike, "8 *#batch"] = eqx.field(converter=_arr)

    @property
    def nodes(self) -> int:
        """The number of nodes (centres) k."""
        return self.centres.shape[0]

    def normalise(self, x: Float[ArrayLike, "8 *#batch"]) -> Float[ArrayLike, "8 *#batch"]:
        """X mapped linearly from [in_lo, in_hi] to [-1, 1], the centres' box."""
        return 2.0 * (x - self.in_lo) / (self.in_hi - self.in_lo) - 1.0

    def features(self, x: Float[ArrayLike, "8 *#batch"]) -> Float[ArrayLike, "k *#batch"]:
        """S(X), (27): exp(-|Xn - mu_j|^2 / sigma_j^2) on the normalised input Xn (on the
        sweep's batch-last arrays made once per evaluation, with its tangent, and read by
        every node's loop)."""
        return gaussian_features(materialize(self.normalise(x)), self.centres, self.sigma2)


@jax.custom_jvp
def gaussian_features(
    xn: Float[ArrayLike, "8 *#batch"],
    centres: Float[ArrayLike, "k 8 *#batch"],
    sigma2: Float[ArrayLike, "k *#batch"],
) -> Float[ArrayLike, "k *#batch"]:
    """The Gaussian features of (27), S_j = exp(-|xn - mu_j|^2 / sigma_j^2), of a normalised
    input xn: the one implementation used by the controller and by pretraining.

    The squared distances are expanded as |xn|^2 - 2 mu_j . xn + |mu_j|^2 (terms of at most
    8 in [-1, 1]^8, so the cancellation costs a few ulps of 16), and the derivative is given
    in closed form, dS_j = S_j (-2 (xn - mu_j) . (dxn - dmu_j) + sq_j dsigma_j^2 / sigma_j^2)
    / sigma_j^2: over a batch both are matrix products (batch, 8) x (8, k). Differentiating
    the (batch, k, 8) difference array instead made the ANNC's closed-loop vector field
    about twice as slow (``scripts/profile_rhs.py``: 1.4 us against 0.8 us per sample).
    """
    return jnp.exp(-_squared_distances(xn, centres) / sigma2)


def _dot_centres(centres, x):
    """centres @ x as a sum over the 8 inputs, also for batch-last arrays (x (8, batch),
    centres (k, 8, 1)): elementwise products that XLA fuses with the features' exponential,
    where a (k, 8) x (8, batch) matrix product was a library call per evaluation (ANNC,
    one core, per sample and stage, with the sweep's CPU compiler options: 733 -> 675 ns)."""
    return sum(centres[:, d] * x[d] for d in range(centres.shape[1]))


def _squared_distances(xn, centres):
    sq = (
        jnp.sum(xn * xn, axis=0)
        - 2.0 * _dot_centres(centres, xn)
        + jnp.sum(centres * centres, axis=1)
    )
    return jnp.maximum(sq, 0.0)


@functools.partial(gaussian_features.defjvp, symbolic_zeros=True)
def _gaussian_features_jvp(primals, tangents):
    xn, centres, sigma2 = primals
    dxn, dcentres, dsigma2 = tangents
    sq = _squared_distances(xn, centres)
    s = jnp.exp(-sq / sigma2)
    # d sq_j = 2 (xn - mu_j) . (dxn - dmu_j), written without the (k, 8) difference array
    dsq = jnp.zeros_like(sq)
    if not isinstance(dxn, SymbolicZero):
        dsq = dsq + 2.0 * (jnp.sum(xn * dxn, axis=0) - _dot_centres(centres, dxn))
    if not isinstance(dcentres, SymbolicZero):
        dsq = dsq + 2.0 * (jnp.sum(centres * dcentres, axis=1) - _dot_centres(dcentres, xn))
    dlog = -dsq / sigma2
    if not isinstance(dsigma2, SymbolicZero):
        dlog = dlog + sq * dsigma2 / sigma2**2
    return s, s * dlog


def halton_centres(nodes: int, seed: int = 0, dim: int = INPUT_DIM) -> np.ndarray:
    """Centres in [-1, 1]^dim from a scrambled Halton sequence (scipy.stats.qmc, seeded).

    A low-discrepancy set spreads a few dozen nodes evenly over an 8-D cube, where a full
    grid would need 2^8 = 256 nodes at two levels per axis; the paper's "8-D grids" of 68
    and 57 nodes cannot be full grids.
    """
    # scipy.stats adds about 3.5 s to the package's import; only the Halton centres need it
    from scipy.stats import qmc

    pts = qmc.Halton(d=dim, scramble=True, seed=seed).random(nodes)
    return 2.0 * pts - 1.0


def default_net(nodes: int, seed: int = 0) -> RBFNet:
    """An untrained network: Halton centres, sigma^2 = 1, the default input ranges."""
    return RBFNet(
        centres=halton_centres(nodes, seed),
        sigma2=np.ones(nodes),
        in_lo=DEFAULT_IN_LO,
        in_hi=DEFAULT_IN_HI,
    )


def rbf_input(q, qdot, alpha1, alpha1dot) -> Float[ArrayLike, "8 *batch"]:
    """X = [x1, x2, alpha1, alpha1dot] of section III-C.

    Per sample, a concatenation. With a trailing batch axis (the sweep's batch-last loop,
    :func:`ehaarm.sweep.batch_last`: each part (2, batch)), X is assembled as a sum of products with
    the (8, 2) selection matrices instead. XLA's CPU backend emitted the fused loops that
    ended in the concatenation (X, and its tangent along the loop, which holds alpha1's
    second derivative) as scalar code, about a third of the ANNC's time; a product's
    operands are materialized by their own vectorized loops and its result is read by the
    feature loops without recomputing the parts. The ANNC's stage ran at 436-440 against
    479-486 ns per sample (one pinned core each, both cores busy). The entries are those of
    the concatenation (a one-hot row times the parts is exact; HIGHEST precision, so that
    no accelerator rounds the products to TF32 or bfloat16), except that a non-finite part
    makes the other entries of its sample NaN (0 * inf), where the loop's state is already
    non-finite.
    """
    parts = (q, qdot, alpha1, alpha1dot)
    if q.ndim == 1:
        return jnp.concatenate(parts)
    select = np.eye(2 * len(parts))
    return sum(
        jnp.matmul(
            jnp.asarray(select[:, 2 * i : 2 * i + 2], q.dtype),
            part,
            precision=jax.lax.Precision.HIGHEST,
        )
        for i, part in enumerate(parts)
    )
