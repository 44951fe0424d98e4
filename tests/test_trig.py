"""The vectorizable float32 sin/cos of _trig against NumPy's float64 sin/cos."""

import jax
import jax.numpy as jnp
import numpy as np

from ehaarm._model._trig import cos, sin, sincos


def _ulps(got, exact):
    got = np.asarray(got, np.float64)
    ulp = np.spacing(np.abs(exact).astype(np.float32)).astype(np.float64)
    return np.abs(got - exact) / np.maximum(ulp, 2.0**-24)


def test_float32_sincos_is_within_two_ulp_over_all_quadrants():
    x = np.concatenate(
        [np.linspace(-12.0, 12.0, 400_001), np.linspace(-1e4, 1e4, 100_001), [0.0, -0.0]]
    ).astype(np.float32)
    s, c = jax.jit(sincos)(jnp.asarray(x))
    assert s.dtype == jnp.float32 and c.dtype == jnp.float32
    xs = x.astype(np.float64)
    assert _ulps(s, np.sin(xs)).max() < 2.0
    assert _ulps(c, np.cos(xs)).max() < 2.0
    # odd / even symmetry and the exact values at zero
    assert np.array_equal(np.asarray(s[-2:]), [0.0, 0.0]) and np.all(np.asarray(c[-2:]) == 1.0)


def test_derivatives_are_cos_and_minus_sin():
    x = jnp.linspace(-7.0, 7.0, 1001, dtype=jnp.float32)
    ds = jax.vmap(jax.grad(sin))(x)
    dc = jax.vmap(jax.grad(cos))(x)
    xs = np.asarray(x, np.float64)
    np.testing.assert_allclose(ds, np.cos(xs), atol=2e-7)
    np.testing.assert_allclose(dc, -np.sin(xs), atol=2e-7)
    # second derivative through the custom rule: sin'' = -sin
    d2 = jax.vmap(jax.grad(jax.grad(sin)))(x)
    np.testing.assert_allclose(d2, -np.sin(xs), atol=2e-7)


def test_float64_keeps_the_library_functions():
    with jax.enable_x64(True):
        x = jnp.linspace(-5.0, 5.0, 101, dtype=jnp.float64)
        s, c = sincos(x)
        assert s.dtype == jnp.float64
        np.testing.assert_array_equal(s, jnp.sin(x))
        np.testing.assert_array_equal(c, jnp.cos(x))


def test_non_finite_inputs_give_nan():
    s, c = sincos(jnp.asarray([np.nan, np.inf, -np.inf], jnp.float32))
    assert np.all(np.isnan(np.asarray(s))) and np.all(np.isnan(np.asarray(c)))
