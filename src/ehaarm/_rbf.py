"""Gaussian RBF networks of (26)-(27): one network per joint, input X = [x1, x2, alpha1,
alpha1dot] (8-D) mapped to [-1, 1]^8 by a fixed affine normalisation stored with the weights.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

INPUT_DIM = 8
DEFAULT_NODES = (68, 57)
# Default input ranges, used until a pretraining run measures the data: the joint ranges of
# section IV for x1 [rad], +-4 rad/s for x2 and alpha1 (the demands peak near 1.8 rad/s),
# +-30 rad/s^2 for alpha1dot.
_Q_LO = np.deg2rad([29.84, 47.85])
_Q_HI = np.deg2rad([115.76, 135.92])
DEFAULT_IN_LO = np.concatenate([_Q_LO, [-4.0, -4.0], [-4.0, -4.0], [-30.0, -30.0]])
DEFAULT_IN_HI = np.concatenate([_Q_HI, [4.0, 4.0], [4.0, 4.0], [30.0, 30.0]])


def _arr(x):
    return jnp.asarray(x, dtype=float)


class RBFNet(eqx.Module):
    """S(X) of (27) with centres mu_j in [-1, 1]^8 and widths sigma_j^2.

    Attributes:
        centres: (k, 8) node centres, in normalised input coordinates.
        sigma2: (k,) squared widths sigma_j^2 (SPEC: 1).
        in_lo, in_hi: (8,) physical input values mapped to -1 and +1.
    """

    centres: Float[ArrayLike, "k 8"] = eqx.field(converter=_arr)
    sigma2: Float[ArrayLike, " k"] = eqx.field(converter=_arr)
    in_lo: Float[ArrayLike, "8"] = eqx.field(converter=_arr)
    in_hi: Float[ArrayLike, "8"] = eqx.field(converter=_arr)

    @property
    def nodes(self) -> int:
        return self.centres.shape[0]

    def normalise(self, x: Float[ArrayLike, "8"]) -> Float[ArrayLike, "8"]:
        return 2.0 * (x - self.in_lo) / (self.in_hi - self.in_lo) - 1.0

    def features(self, x: Float[ArrayLike, "8"]) -> Float[ArrayLike, " k"]:
        """S(X), (27): exp(-|Xn - mu_j|^2 / sigma_j^2) on the normalised input Xn."""
        d = self.normalise(x)[None, :] - self.centres
        return jnp.exp(-jnp.sum(d * d, axis=-1) / self.sigma2)


def halton_centres(nodes: int, seed: int = 0, dim: int = INPUT_DIM) -> np.ndarray:
    """Centres in [-1, 1]^dim from a scrambled Halton sequence (scipy.stats.qmc, seeded).

    A low-discrepancy set spreads a few dozen nodes evenly over an 8-D cube, where a full
    grid would need 2^8 = 256 nodes at two levels per axis; the paper's "8-D grids" of 68
    and 57 nodes cannot be full grids.
    """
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


def rbf_input(q, qdot, alpha1, alpha1dot) -> Float[ArrayLike, "8"]:
    """X = [x1, x2, alpha1, alpha1dot] of section III-C."""
    return jnp.concatenate([q, qdot, alpha1, alpha1dot])
