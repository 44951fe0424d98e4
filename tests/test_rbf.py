"""The Gaussian RBF features (27) and their closed-form derivative against the textbook
difference form, forward and reverse mode, and central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ehaarm._control._rbf import default_net, gaussian_features, rbf_input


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


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_batch_last_input_is_the_concatenation(dtype):
    """With a trailing batch axis X is assembled by selection products: bit for bit the
    rows [q, qdot, alpha1, alpha1dot] of NumPy's concatenation, the JVP included, and a
    non-finite part poisons only its own sample."""
    rng = np.random.default_rng(3)
    parts = [
        (rng.normal(size=(2, 5)) * 10.0 ** rng.integers(-3, 4)).astype(dtype) for _ in range(4)
    ]
    want = np.concatenate(parts)
    got = np.asarray(rbf_input(*map(jnp.asarray, parts)))
    assert got.dtype == dtype and got.shape == (8, 5)
    np.testing.assert_array_equal(got, want)
    tangents = [rng.normal(size=(2, 5)).astype(dtype) for _ in range(4)]
    _, dx = jax.jvp(rbf_input, tuple(map(jnp.asarray, parts)), tuple(map(jnp.asarray, tangents)))
    np.testing.assert_array_equal(np.asarray(dx), np.concatenate(tangents))
    per_sample = np.asarray(rbf_input(*(jnp.asarray(p[:, 2]) for p in parts)))
    np.testing.assert_array_equal(per_sample, want[:, 2])
    parts[3][1, 4] = np.inf
    bad = np.asarray(rbf_input(*map(jnp.asarray, parts)))
    np.testing.assert_array_equal(bad[:, :4], want[:, :4])
    assert not np.isfinite(bad[:, 4]).any()
