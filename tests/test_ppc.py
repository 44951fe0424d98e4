"""PPC transform (12)-(14), r_i (17), NaN safety."""

import jax
import jax.numpy as jnp
import numpy as np

import ehaarm as ea

DEG = np.pi / 180
PPC = ea.PPC()


def test_round_trip_and_monotone():
    s = jnp.linspace(-99.9, 99.9, 401) * DEG
    pair = jnp.stack([s, 0.5 * s], 1)
    z = jax.vmap(lambda x: ea.transform_inv(PPC, x))(pair)
    back = jax.vmap(lambda x: ea.transform(PPC, x))(z)
    np.testing.assert_allclose(np.asarray(back), np.asarray(pair), rtol=1e-10, atol=1e-13)
    assert np.all(np.diff(np.asarray(z[:, 0])) > 0)
    np.testing.assert_allclose(np.asarray(ea.transform_inv(PPC, jnp.zeros(2))), 0.0, atol=1e-15)


def test_closed_form_matches_paper_eq12():
    k_lo, k_hi = -100 * DEG, 100 * DEG
    for s in np.linspace(-1.7, 1.7, 9):
        paper = np.log(k_hi * (k_lo - s) / (k_lo * (k_hi - s)))
        got = float(ea.transform_inv(PPC, jnp.array([s, s]))[0])
        assert abs(got - paper) < 1e-12


def test_slope_is_eq14():
    z = jnp.linspace(-20, 20, 81)
    for zi in z:
        zz = jnp.array([zi, -zi])
        auto = jax.jacfwd(lambda x: ea.transform(PPC, x))(zz)
        np.testing.assert_allclose(
            np.diag(np.asarray(auto)),
            np.asarray(ea.transform_slope(PPC, zz)),
            rtol=1e-7,
            atol=1e-300,
        )
    assert np.all(np.asarray(ea.transform_slope(PPC, z[:2])) > 0)


def test_r_gain_is_derivative_over_rho():
    rho_t = jnp.array([0.3, 0.7])
    for s in np.linspace(-1.6, 1.6, 11):
        ss = jnp.array([s, -0.5 * s])
        d = jnp.diag(jax.jacfwd(lambda x: ea.transform_inv(PPC, x))(ss))
        np.testing.assert_allclose(
            np.asarray(ea.r_gain(PPC, ss, rho_t)), np.asarray(d / rho_t), rtol=1e-10
        )


def test_finite_near_and_outside_envelope():
    k = 100 * DEG
    for s in (k * (1 - 1e-12), k, 1.01 * k, 10 * k, -k, -5 * k):
        ss = jnp.array([s, 0.0])
        assert np.all(np.isfinite(np.asarray(ea.transform_inv(PPC, ss))))
        g = jax.grad(lambda x: jnp.sum(ea.transform_inv(PPC, x)))(ss)
        assert np.all(np.isfinite(np.asarray(g)))
    # extreme z: no overflow in T or dT/dz
    for z in (-800.0, 800.0):
        v = ea.transform(PPC, jnp.array([z, z]))
        assert np.all(np.isfinite(np.asarray(v)))
        g = jax.grad(lambda x: jnp.sum(ea.transform(PPC, x)))(jnp.array([z, z]))
        assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_allclose(float(ea.transform(PPC, jnp.array([800.0, 0]))[0]), k, rtol=1e-12)


def test_envelope_margin_sign():
    t = 3.0
    lo, hi = ea.envelope(PPC, t)
    assert float(ea.envelope_margin(PPC, t, 0.5 * hi)) > 0
    assert float(ea.envelope_margin(PPC, t, jnp.array([hi[0] * 1.01, 0.0]))) < 0
    assert float(ea.envelope_margin(PPC, t, jnp.array([0.0, lo[1] * 1.01]))) < 0
    # +-95 deg at t = 0, shrinking to +-2 deg (docs/model.md, units)
    np.testing.assert_allclose(np.asarray(ea.envelope(PPC, 0.0)[1]) / DEG, 95.0, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(ea.envelope(PPC, 1e3)[1]) / DEG, 2.0, rtol=1e-9)
