"""Plant: Property 1, energy, agreement with an independent NumPy implementation, units."""

import dataclasses

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm as ea
from ehaarm._model import acceleration, check_scale

from .reference import DEG, NOMINAL, plant_rhs

RNG = np.random.default_rng(0)


def random_states(n):
    q = np.stack([RNG.uniform(29.84, 115.76, n), RNG.uniform(47.85, 135.92, n)], 1) * DEG
    qd = RNG.normal(0, 2.0, (n, 2))
    pL = RNG.normal(0, 3e6, (n, 2))
    u = RNG.normal(0, 10, (n, 2))
    return q, qd, pL, u


def test_property1_skew_symmetry():
    arm = ea.ArmParams()
    for q, qd, _, _ in zip(*random_states(20)):
        q, qd = jnp.asarray(q), jnp.asarray(qd)
        _, hdot = jax.jvp(lambda x: ea.inertia(arm, x), (q,), (qd,))
        n = hdot - 2 * ea.coriolis(arm, q, qd)
        np.testing.assert_allclose(n + n.T, 0.0, atol=1e-12)
        # and the skew part is not trivially zero
        assert abs(float(n[0, 1])) > 1e-6 or abs(float(qd[1])) < 1e-3


def test_vector_field_matches_numpy_reference():
    plant = ea.Plant()
    vf = jax.jit(lambda q, qd, p, u: ea.vector_field(plant, q, qd, p, u))
    for q, qd, pL, u in zip(*random_states(100)):
        got = vf(q, qd, pL, u)
        want = plant_rhs(NOMINAL, q, qd, pL, u)
        for g, w in zip(got, want):
            np.testing.assert_allclose(np.asarray(g), w, rtol=1e-10, atol=1e-10 * np.abs(w).max())


def test_vector_field_matches_reference_on_scaled_plant():
    factors = {
        "m1": 1.5,
        "m2": 1.5,
        "mf": 1.5,
        "L1": 1.3,
        "L2": 0.7,
        "I1": 0.7,
        "I2": 1.3,
        "mu": 1.5,
    }
    plant = ea.scale_plant(ea.Plant(), factors)
    ref = dict(NOMINAL)
    for k, f in factors.items():
        ref[k] = ref[k] * f
    for q, qd, pL, u in zip(*random_states(20)):
        got = ea.vector_field(plant, q, qd, pL, u)[1]
        np.testing.assert_allclose(np.asarray(got), plant_rhs(ref, q, qd, pL, u)[1], rtol=1e-10)


def _free_motion(arm, t1=2.0):
    act = ea.ActuatorParams()
    p0 = jnp.zeros(2)

    def rhs(t, y, args):
        q, qd = y
        return qd, acceleration(arm, act, q, qd, p0)

    y0 = (jnp.array([60.0, 90.0]) * DEG, jnp.array([1.5, -2.0]))
    ts = jnp.linspace(0, t1, 201)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(rhs),
        diffrax.Dopri8(),
        0.0,
        t1,
        1e-3,
        y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=1e-13, atol=1e-13),
        max_steps=100_000,
    )
    q, qd = sol.ys
    return np.asarray(jax.vmap(lambda a, b: ea.kinetic_energy(arm, a, b))(q, qd))


def test_energy_conserved_without_friction_and_gravity():
    arm = dataclasses.replace(ea.ArmParams(), mu=jnp.asarray(0.0), g=jnp.asarray(0.0))
    ke = _free_motion(arm)
    assert ke[0] > 0.1
    np.testing.assert_allclose(ke, ke[0], rtol=1e-8)


def test_energy_decreases_with_friction():
    arm = dataclasses.replace(ea.ArmParams(), g=jnp.asarray(0.0))
    ke = _free_motion(arm, t1=0.5)
    assert np.all(np.diff(ke) <= 1e-12 * ke[0])
    assert ke[-1] < 0.9 * ke[0]


def test_force_arm_gradient_finite_and_positive_over_range():
    act = ea.ActuatorParams()
    q = jnp.array([29.84, 47.85]) * DEG
    l, dl = jax.jvp(lambda x: ea.force_arm(act, x), (q,), (jnp.ones(2),))
    assert np.all(np.isfinite(np.asarray(dl)))
    for q1 in np.linspace(29.84, 115.76, 7):
        for q2 in np.linspace(47.85, 135.92, 7):
            assert np.all(np.asarray(ea.force_arm(act, jnp.array([q1, q2]) * DEG)) > 0)


def test_units_load_pressure_per_mA():
    act = ea.ActuatorParams()
    per_mA = float(act.K_sv * act.a0 / act.b0)  # steady p_L for 1 mA [Pa]
    assert per_mA == pytest.approx(2.2e5, rel=0.01)  # 2.2 bar per mA
    assert 20 * per_mA / 1e5 == pytest.approx(44.4, rel=0.01)  # 20 mA -> 44 bar < 50 bar supply


@pytest.mark.parametrize(
    "name,factor,msg",
    [
        ("m9", 1.0, "unknown plant parameter"),
        ("m1", -1.0, r"> 0 \(m1 must stay positive\), got -1"),
        ("mu", -1.0, r">= 0 \(mu must stay >= 0\), got -1"),
        ("m1", float("nan"), "finite"),
        ("L2", 0.0, "must stay positive"),
        ("I1", float("inf"), "finite"),
    ],
)
def test_bad_scale_refused(name, factor, msg):
    with pytest.raises(ea.EhaarmError, match=msg):
        check_scale(name, factor)


def test_zero_payload_and_friction_allowed():
    p = ea.scale_plant(ea.Plant(), {"mf": 0.0, "mu": 0.0})
    assert float(p.arm.mf) == 0.0 and float(p.arm.mu) == 0.0
