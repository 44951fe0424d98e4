"""The vectorizable float32 sin/cos of _trig against NumPy's float64 sin/cos."""

import jax
import jax.numpy as jnp
import numpy as np

from ehaarm._model._trig import cos, materialize, sin, sincos, stack_rows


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


def test_stack_rows_is_the_stack_on_both_layouts_and_under_jvp():
    """stack_rows equals jnp.stack bitwise: per sample (0-d rows), on batch-last rows of
    shape (batch,) with non-finite entries, for rows that broadcast ((1,) against (batch,)),
    nested into a 2x2 matrix, and for the forward derivative."""
    rng = np.random.default_rng(0)
    a, b = (jnp.asarray(rng.normal(size=9), jnp.float32) for _ in range(2))
    a = a.at[2].set(jnp.inf).at[5].set(jnp.nan)
    b = b.at[2].set(-jnp.inf)
    np.testing.assert_array_equal(stack_rows(a, b), jnp.stack([a, b]))
    np.testing.assert_array_equal(stack_rows(a[0], b[0]), jnp.stack([a[0], b[0]]))
    c = jnp.asarray([3.0], jnp.float32)  # an unbatched constant of the batch-last layout
    np.testing.assert_array_equal(
        stack_rows(a, c, b), jnp.stack([a, jnp.broadcast_to(c, a.shape), b])
    )
    m = stack_rows(stack_rows(a, b), stack_rows(b, c))
    np.testing.assert_array_equal(
        m, jnp.stack([jnp.stack([a, b]), jnp.stack([b, jnp.broadcast_to(c, b.shape)])])
    )
    got = jax.jit(jax.jvp, static_argnums=0)(lambda x: stack_rows(x * x, 3 * x), (a,), (b,))
    want = jax.jvp(lambda x: jnp.stack([x * x, 3 * x]), (a,), (b,))
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)


def test_materialize_is_the_value_on_both_layouts_and_under_jvp():
    """materialize(x) is x bitwise: batch-last (rows, batch) arrays whose first entry is
    NaN or inf (its predicate must hold for every value, or the block's features would be
    NaN), its forward derivative, and per sample (an 8-vector) unchanged."""
    rng = np.random.default_rng(1)
    x = rng.normal(size=(8, 5)).astype(np.float32)
    f = jax.jit(materialize)
    for first in (np.nan, np.inf, -np.inf, 0.0, -0.0):
        y = x.copy()
        y[0, 0] = first
        np.testing.assert_array_equal(np.asarray(f(jnp.asarray(y))), y)
    dx = rng.normal(size=(8, 5)).astype(np.float32)
    p, t = jax.jit(lambda a, b: jax.jvp(materialize, (a,), (b,)))(jnp.asarray(x), jnp.asarray(dx))
    np.testing.assert_array_equal(np.asarray(p), x)
    np.testing.assert_array_equal(np.asarray(t), dx)
    v = jnp.asarray(x[:, 0])
    assert materialize(v) is v
    # the batch-last value goes through a conditional, the one thing XLA's CPU backend
    # does not fuse into the loops that read it
    assert "conditional" in jax.jit(materialize).lower(jnp.asarray(x)).as_text("hlo")
