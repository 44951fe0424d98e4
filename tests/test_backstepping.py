"""The backstepping identity (25), the adaptive law (29), and the ANNC's ignorance of the plant."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.extend.core import jaxprs_in_params

import ehaarm as ea
from ehaarm.sweep import batch_last

from .reference import force_arm as reference_force_arm
from .reference import friction as reference_friction
from .reference import numpy_params

DEG = np.pi / 180
DEMAND = ea.SineDemand(
    amplitude=np.array([33, 34]) * DEG,
    omega=np.array([1.0, 2.0]) * np.pi,
    offset=np.array([72.8, 91.9]) * DEG,
)


def _random_state(rng, ctrl, t):
    # an error strictly inside the envelope (outside it the transform is clamped)
    _, hi = ea.envelope(ctrl.ppc, t)
    q = DEMAND(t) + jnp.asarray(rng.uniform(-0.8, 0.8, 2)) * hi
    qd = jnp.asarray(rng.normal(0, 1.0, 2))
    a2, _ = ctrl.alpha2(t, q, qd, ctrl.init_state(t, q, qd, None), DEMAND)
    # z3 of the order of a few bar, so that every term of (25) matters
    p = a2 + jnp.asarray(rng.normal(0, 1e4, 2))
    return q, qd, p


def _v3dot_and_bound(plant, ctrl):
    """(dV3/dt by autodiff along the closed loop, -(z1'C1z1 + z2'C2z2 + z3'C3z3), z2,
    alpha1), jitted."""
    args = (plant, ctrl, DEMAND, jnp.inf)

    def v3(t, y):
        q, qd, p_mpa, c = y
        return ea.lyapunov_v3(ctrl, plant.arm, t, q, qd, p_mpa * 1e6, c, DEMAND)

    @jax.jit
    def check(t, q, qd, p):
        y = (q, qd, p / 1e6, ctrl.init_state(t, q, qd, p))
        f = ea.closed_loop_rhs(t, y, args)
        _, v3dot = jax.jvp(v3, (t, y), (jnp.ones_like(t), f))
        aux = ctrl(t, q, qd, p, y[3], DEMAND).aux
        z1, z2, z3 = aux["z1"], aux["z2"], aux["z3"]
        bound = -(z1 @ (ctrl.c1 * z1) + z2 @ (ctrl.c2 * z2) + z3 @ (ctrl.c3 * z3))
        return v3dot, bound, z2, aux["alpha1"]

    return check


def _friction_residual(plant, q, qd, a1):
    """z2'((f_v(alpha1) - f_v(x2)) l), computed in NumPy from the reference plant: what
    compensating the friction at alpha1 adds to (25)."""
    p = numpy_params(plant)
    l = reference_force_arm(p, np.asarray(q))
    qd, a1 = np.asarray(qd), np.asarray(a1)
    return float((qd - a1) @ ((reference_friction(p, a1, l) - reference_friction(p, qd, l)) * l))


def test_tbc_lyapunov_identity_eq25():
    """On the exact model, dV3/dt along the closed loop = -(z1'C1z1 + z2'C2z2 + z3'C3z3)
    for the friction compensated at qdot as (21) prints it; compensated at alpha1 (the
    default), it gains z2'((f_v(alpha1) - f_v(x2)) l), never positive (the friction rises
    with the velocity), so (25) holds as an inequality. The random states reach past the
    joint ranges, where the end stops are a torque the model does not know: the exact
    model is the arm without them."""
    plant = ea.Plant(stops=None)
    printed = _v3dot_and_bound(plant, ea.tbc(plant.arm, plant.actuator, friction_at="qdot"))
    default = _v3dot_and_bound(plant, ea.tbc(plant.arm, plant.actuator))
    rng = np.random.default_rng(1)
    residuals = []
    for _ in range(25):
        t = float(rng.uniform(0, 10))
        q, qd, p = _random_state(rng, ea.tbc(), t)
        # half the states near rest, where the tanh of the friction is steep
        qd = qd * (0.05 if rng.uniform() < 0.5 else 1.0)
        v3dot, want, _, _ = printed(jnp.asarray(t), q, qd, p)
        np.testing.assert_allclose(float(v3dot), float(want), rtol=1e-6)
        v3dot, want, z2, a1 = default(jnp.asarray(t), q, qd, p)
        res = _friction_residual(plant, q, qd, a1)
        np.testing.assert_allclose(float(v3dot), float(want) + res, rtol=1e-6)
        assert res <= 1e-12
        residuals.append(res)
    assert min(residuals) < -1e-3  # the residual is not trivially zero


def test_identity_fails_on_a_wrong_model():
    """The same check detects a model mismatch (so the test above can fail)."""
    plant = ea.scale_plant(ea.Plant(stops=None), {"m2": 1.5})
    ctrl = ea.tbc()  # nominal model
    check = _v3dot_and_bound(plant, ctrl)
    q, qd, p = _random_state(np.random.default_rng(2), ctrl, 2.0)
    v3dot, want, _, _ = check(jnp.asarray(2.0), q, qd, p)
    assert abs(float(v3dot) - float(want)) > 1e-4 * abs(float(want))


def test_alpha1dot_matches_finite_difference():
    ctrl = ea.tbc()
    t, h = 1.3, 1e-6
    q = DEMAND(t) + jnp.array([0.05, -0.03])
    qd = jnp.array([0.4, -1.1])
    a1, a1dot, _, _ = ctrl.alpha1_and_rate(t, q, qd, DEMAND)
    ap = ctrl.alpha1(t + h, q + h * qd, DEMAND)[0]
    am = ctrl.alpha1(t - h, q - h * qd, DEMAND)[0]
    np.testing.assert_allclose(np.asarray(a1dot), np.asarray((ap - am) / (2 * h)), rtol=1e-6)


def test_annc_adaptive_law_eq29():
    ctrl = ea.annc()
    m = ctrl.model
    rng = np.random.default_rng(3)
    w1 = jnp.asarray(rng.normal(0, 1, m.net1.nodes))
    w2 = jnp.asarray(rng.normal(0, 1, m.net2.nodes))
    t = 0.7
    q = DEMAND(t) + jnp.array([0.02, 0.04])
    qd = jnp.array([0.3, 0.9])
    state = {"W1": w1, "W2": w2, "qdot_filter": qd - 0.01}
    out = ctrl(t, q, qd, jnp.array([1e6, 2e5]), state, DEMAND)
    a1, a1dot, z2 = out.aux["alpha1"], out.aux["alpha1dot"], out.aux["z2"]
    x = np.concatenate([q, qd, a1, a1dot])
    for net, w, j, key in ((m.net1, w1, 0, "W1"), (m.net2, w2, 1, "W2")):
        xn = 2 * (x - np.asarray(net.in_lo)) / (np.asarray(net.in_hi) - np.asarray(net.in_lo)) - 1
        s = np.exp(
            -np.sum((xn[None, :] - np.asarray(net.centres)) ** 2, 1) / np.asarray(net.sigma2)
        )
        want = -20.0 * (s * float(z2[j]) + 0.02 * np.asarray(w))
        np.testing.assert_allclose(np.asarray(out.state_dot[key]), want, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(float(out.aux["F_hat"][j]), float(np.asarray(w) @ s), rtol=1e-10)


def _exponentials(ctrl, t, q, qd, p, batch):
    """The exp operations in the jaxpr of one evaluation of ``ctrl``'s law: per sample, or
    on ``batch`` samples in the sweep's batch-last layout."""

    def count(jaxpr):
        return sum(
            (eqn.primitive.name == "exp") + sum(count(sub) for sub in jaxprs_in_params(eqn.params))
            for eqn in jaxpr.eqns
        )

    def law(c, demand, t, q, qd, p, state, batch=None):
        return c(t, q, qd, p, state, demand).u

    args = (ctrl, DEMAND, t, q, qd, p, ctrl.init_state(t, q, qd, None))
    if batch is None:
        return count(jax.make_jaxpr(law)(*args).jaxpr)
    stacked = jax.tree_util.tree_map(lambda a: jnp.stack([a] * batch), args[3:])
    fn = jax.vmap(batch_last(law), in_axes=(None, None, None, 0, 0, 0, 0))
    return count(jax.make_jaxpr(fn)(*args[:3], *stacked).jaxpr)


def test_annc_law_evaluates_each_networks_features_once():
    """One evaluation of the ANNC's law computes S(X) of each network once, shared by F_hat
    of (28), the law (29) and alpha2dot's derivative: two exponentials more than the TBC's
    law (whose two are the envelope's), per sample and on the sweep's batch-last arrays.
    Computing S in estimate and again in state_rate gave four more."""
    t, q, qd, p = 0.7, DEMAND(0.7) + jnp.array([0.02, 0.04]), jnp.array([0.3, 0.9]), jnp.ones(2)
    for batch in (None, 3):
        counts = [_exponentials(c, t, q, qd, p, batch) for c in (ea.annc(), ea.tbc())]
        assert counts[0] - counts[1] == 2, counts


class _OldStyleModel(ea.AbstractModelTerm):
    """A model term written without the ``features`` keyword (no :meth:`features`)."""

    inner: ea.AbstractModelTerm

    def init_state(self, q, qdot):
        return self.inner.init_state(q, qdot)

    def estimate(self, q, qdot, alpha1, alpha1dot, state):
        return self.inner.estimate(q, qdot, alpha1, alpha1dot, state)

    def state_rate(self, q, qdot, alpha1, alpha1dot, z2, state):
        return self.inner.state_rate(q, qdot, alpha1, alpha1dot, z2, state)

    def acceleration_estimate(self, q, qdot, p_L, state):
        return self.inner.acceleration_estimate(q, qdot, p_L, state)


def test_a_model_term_without_the_features_keyword_still_runs():
    """The law passes ``features`` on only where the model term has them, so a model term
    written with the earlier signatures gives the TBC's current exactly."""
    ctrl = ea.tbc()
    old = eqx.tree_at(lambda c: c.model, ctrl, _OldStyleModel(ctrl.model))
    t, q, qd, p = 0.7, DEMAND(0.7) + jnp.array([0.02, 0.04]), jnp.array([0.3, 0.9]), jnp.ones(2)
    outs = [c(t, q, qd, p, c.init_state(t, q, qd, None), DEMAND) for c in (ctrl, old)]
    np.testing.assert_array_equal(np.asarray(outs[1].u), np.asarray(outs[0].u))


def test_annc_law_is_independent_of_arm_parameters():
    """The ANNC holds no ArmParams: none of its leaves is a mass, length or inertia."""
    ctrl = ea.annc()
    names = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(ctrl)[0]]
    assert not any(
        k in n for n in names for k in (".m1", ".m2", ".mf", ".I1", ".L1", ".Lc1", ".mu")
    )
    tbc_names = [
        jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(ea.tbc())[0]
    ]
    assert any(".m1" in n for n in tbc_names)


def test_sampled_annc_filter_is_stable_backward_difference():
    """At T = 5 ms the 2 ms dirty derivative would be unstable under Euler steps
    (|1 - T/tau| = 1.5); the sampled ANNC uses tau = T: the backward difference."""
    ctrl = ea.annc().sampled(5e-3)
    assert float(ctrl.model.accel_tau) == 5e-3
    assert float(ea.annc(accel_tau=0.02).sampled(5e-3).model.accel_tau) == 0.02
    m = ctrl.model
    qd_prev, qd_now = jnp.array([0.3, -0.2]), jnp.array([0.31, -0.18])
    state = {"W1": m.w1_0, "W2": m.w2_0, "qdot_filter": qd_prev}
    est = m.acceleration_estimate(None, qd_now, None, state)
    np.testing.assert_allclose(np.asarray(est), np.asarray((qd_now - qd_prev) / 5e-3), rtol=1e-12)


def test_leak_to_prior_returns_to_w0():
    """leak_to="prior": with z2 = 0 the law relaxes W towards W(0), not towards zero."""
    base = ea.annc()
    w0 = jnp.ones(base.model.net1.nodes)
    prior = ea.annc(
        base.model.net1, base.model.net2, w0, jnp.zeros(base.model.net2.nodes), leak_to="prior"
    )
    zero = ea.annc(base.model.net1, base.model.net2, w0, jnp.zeros(base.model.net2.nodes))
    state = prior.init_state(0.0, jnp.ones(2), jnp.zeros(2), None)
    args = (jnp.ones(2), jnp.zeros(2), jnp.zeros(2), jnp.zeros(2), jnp.zeros(2), state)
    np.testing.assert_allclose(np.asarray(prior.model.state_rate(*args)["W1"]), 0.0, atol=1e-15)
    np.testing.assert_allclose(
        np.asarray(zero.model.state_rate(*args)["W1"]), -20 * 0.02 * np.ones(68)
    )
