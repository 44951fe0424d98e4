"""The Gaussian RBF features (27) and their closed-form derivative against the textbook
difference form, forward and reverse mode, and central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ehaarm._rbf import default_net, gaussian_features


def _numpy_features(xn, centres, sigma2):
    d = xn[None, :] - centres
    return np.exp(-np.sum(d * d, axis=-1) / sigma2)


@pytest.fixture
def point():
    rng = np.random.default_rng(7)
    return rng.uniform(-1, 1, 8), rng.uniform(-1, 1, (6, 8)), rng.uniform(0.4, 2.0, 6)


def test_features_match_difference_form(point):
    xn, c, s2 = point
    np.testing.assert_allclose(gaussian_features(xn, c, s2), _numpy_features(xn, c, s2), rtol=1e-13)
    # at a centre the feature is exactly 1 (the expansion never goes negative)
    assert float(gaussian_features(jnp.asarray(c[2]), c, s2)[2]) == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize("arg", [0, 1, 2])
def test_derivatives_match_finite_differences(point, arg):
    args = [np.array(a) for a in point]
    h = 1e-6
    fd = np.zeros((6,) + args[arg].shape)
    for idx in np.ndindex(args[arg].shape):
        up = [a.copy() for a in args]
        dn = [a.copy() for a in args]
        up[arg][idx] += h
        dn[arg][idx] -= h
        fd[(slice(None),) + idx] = (_numpy_features(*up) - _numpy_features(*dn)) / (2 * h)
    fwd = jax.jacfwd(gaussian_features, arg)(*args)
    rev = jax.jacrev(gaussian_features, arg)(*args)
    np.testing.assert_allclose(fwd, fd, atol=1e-8)
    np.testing.assert_allclose(rev, fd, atol=1e-8)


def test_net_features_use_the_normalised_input():
    net = default_net(5, seed=3)
    x = np.asarray(net.in_lo) + 0.3 * (np.asarray(net.in_hi) - np.asarray(net.in_lo))
    xn = 2 * 0.3 - 1.0
    want = _numpy_features(np.full(8, xn), np.asarray(net.centres), np.asarray(net.sigma2))
    np.testing.assert_allclose(net.features(jnp.asarray(x)), want, rtol=1e-12)
