"""The valve-controlled cylinder (issue 31) against tests/reference.py's NumPy re-derivation in
physical units: the vector field at random states (symmetric and single-rod cylinders,
currents of both signs, moving joints, a supply build-up, default and non-default
parameters), the rod's position in its stroke, the linearisation at mid-stroke with the piston
blocked (jax.jacfwd of the vector field, and ``ehaarm.valve_linearisation``, against the
closed form K_q, K_c), and the piston flow at constant velocity (the closed valve's
compression, the current that balances it)."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import ehaarm as ea
from ehaarm._model._hydraulics import cavitation_throttle

from .reference import (
    DEG,
    JOINT_RANGE,
    chamber_rhs,
    load_rate,
    numpy_params,
    pin_length,
    plant_rhs,
    rod_position,
    signed_root,
)

PS = 50e5  # [Pa]
ROD = 0.016  # [m]
# non-default values of every field the cylinder reads (a tank pressure, leakage to it)
CUSTOM = dict(tank=2e5, beta=1.2e9, stroke=0.09, dead=2.5e-5, rated_flow=6e-3 / 60,
              rated_current=15.0, rated_drop=50e5, leak_in=5e-13, leak_ex=3e-13)  # fmt: skip


@eqx.filter_jit
def _fields(plant, q, qd, pL, u, t, pb):
    """ehaarm.vector_field on rows of states: one program per plant structure and size."""

    def one(q, qd, pL, u, t, pb):
        return ea.vector_field(plant, q, qd, pL, u, t=t, p_b=pb)

    return jax.vmap(one)(q, qd, pL, u, t, pb)


def _field(plant, q, qd, pL, u, t=0.0, pb=None):
    """ehaarm.vector_field at one state (each (2,)), as NumPy (through :func:`_fields`)."""
    rows = [None if a is None else jnp.asarray(a, dtype=jnp.float64)[None] for a in (q, qd, pL, u)]
    tt = jnp.full((1,), t, dtype=jnp.float64)
    pbb = None if pb is None else jnp.asarray(pb, dtype=jnp.float64)[None]
    return [np.asarray(a[0]) for a in _fields(plant, *rows, tt, pbb)]


def _plant(rod=None, **kw):
    return ea.Plant(hydraulics=ea.Hydraulics(supply=kw.pop("supply", PS), rod=rod, **kw))


def _random_states(rng, n, chambers, supply=PS):
    q = np.stack([rng.uniform(31, 114, n), rng.uniform(49, 134, n)], axis=1) * DEG
    qd = rng.uniform(-1.5, 1.5, (n, 2))
    u = rng.uniform(-20, 20, (n, 2))
    u[:3] = [[0.0, -0.0], [1e-3, -1e-3], [20.0, -20.0]]  # the null and the rails
    if chambers:
        return q, qd, rng.uniform(0, supply, (n, 2)), rng.uniform(0, supply, (n, 2)), u
    return q, qd, rng.uniform(-0.95, 0.95, (n, 2)) * supply, None, u


@pytest.mark.parametrize("rod", [None, ROD], ids=["symmetric", "chambers"])
@pytest.mark.parametrize("custom", [False, True], ids=["defaults", "custom"])
def test_vector_field_matches_the_reference(rod, custom):
    """40 random states at each of t = 0.3, 1.0 and 2.5 s of a 1.2 s supply rise (and the
    defaults' constant supply): qddot and the pressure rates against the reference's, to
    1e-9 of the terms they sum (p_L' = p_a' - alpha p_b' of the chambers)."""
    extra = CUSTOM if custom else {}
    plants = [(_plant(rod, rise=1.2, **extra), (0.3, 1.0, 2.5))]
    if not custom:
        plants.append((_plant(rod), (0.0,)))
    rng = np.random.default_rng(7 + custom + 2 * (rod is not None))
    n = 40
    for plant, times in plants:
        p = numpy_params(plant)
        if custom:  # the reference reads the plant's fields, not its own defaults
            assert all(p[k] == v for k, v in CUSTOM.items())
        for t in times:
            q, qd, pa, pb, u = _random_states(rng, n, rod is not None)
            pL = pa if rod is None else pa - p["alpha"] * pb
            got = _fields(plant, *(jnp.asarray(a) for a in (q, qd, pL, u)), jnp.full(n, t),
                          None if pb is None else jnp.asarray(pb))  # fmt: skip
            got = [np.asarray(g) for g in got]
            line = p["tank"] + (PS - p["tank"]) * min(1.0, t / 1.2) if t else PS
            for i in range(n):
                _, qdd, _ = plant_rhs(p, q[i], qd[i], pL[i], u[i], stops=p["stops"])
                np.testing.assert_array_equal(got[0][i], qd[i])
                np.testing.assert_allclose(got[1][i], qdd, rtol=1e-9, atol=1e-9)
                if rod is None:
                    want = load_rate(p, q[i], qd[i], pL[i], u[i], line=line)
                    terms = np.abs(want) + 1.0
                    assert np.all(np.abs(got[2][i] - want) <= 1e-9 * terms), (i, got[2][i], want)
                    continue
                dpa, dpb = chamber_rhs(p, q[i], qd[i], pa[i], pb[i], u[i], line=line)
                terms = np.abs(dpa) + p["alpha"] * np.abs(dpb) + 1.0
                want = dpa - p["alpha"] * dpb
                assert np.all(np.abs(got[2][i] - want) <= 1e-9 * terms), (i, got[2][i], want)
                np.testing.assert_allclose(got[3][i], dpb, rtol=1e-9, atol=1e-9 * terms.max())


def test_rod_position_in_the_stroke():
    """stroke_position against the reference's c(q) - c_0; the joint range's travel (74.6
    and 71.4 mm) is centred in the 80 mm stroke, 2.7 and 4.3 mm from each end."""
    p = numpy_params(_plant())
    q = np.array([[0.7, 1.1], [1.5, 2.0], [2.0, 2.3]])
    lo, hi = JOINT_RANGE
    for hyd in (ea.Hydraulics(supply=PS), ea.Hydraulics(supply=PS, stroke=0.1)):
        stroke = float(hyd.stroke)
        pp = {**p, "stroke": stroke}
        for qi in (*q, lo, hi):
            got = np.asarray(ea.stroke_position(ea.ActuatorParams(), hyd, jnp.asarray(qi)))
            np.testing.assert_allclose(got, rod_position(pp, qi), rtol=1e-12, atol=1e-15)
        travel = pin_length(p, hi) - pin_length(p, lo)
        np.testing.assert_allclose(travel, [0.0746, 0.0714], atol=1e-4)
        np.testing.assert_allclose(rod_position(pp, lo), (stroke - travel) / 2, rtol=1e-12)
        np.testing.assert_allclose(rod_position(pp, hi), (stroke + travel) / 2, rtol=1e-12)


# --------------------------------------------------------------------- linearisation
def _mid_stroke(p):
    """q [rad] where y = L / 2 (c(q) = c_0 + L / 2), joint by joint."""
    lo, hi = JOINT_RANGE
    out = np.empty(2)
    for j in range(2):

        def f(x, j=j):
            qq = np.array(lo, dtype=float)
            qq[j] = x
            return rod_position(p, qq)[j] - p["stroke"] / 2

        out[j] = brentq(f, lo[j], hi[j], xtol=1e-15)
    return out


def _closed_form(p, u0, pL0, regularised):
    """(K_q, K_c, d p_L'/du, -d p_L'/dp_L) of the symmetric cylinder, piston blocked, by hand
    from the closed form: 4 beta K_q / V_t and 4 beta (K_c + C_tl) / V_t, K_q = K_v
    sqrt(D), K_c = K_v |u0| / (2 sqrt(2 (2 D))), D = (p_s - sgn(u0) p_L0) / 2 the drop per
    land; ``regularised``: with the orifice root's regularisation r(D) and r'(D) for sqrt(D)
    and 1 / (2 sqrt(D))."""
    beta, dead, stroke = 6.9e8, 1.0e-5, 0.08
    k_v = (4e-3 / 60) / (20.0 * math.sqrt(70e5 / 2))
    v_t = 2 * dead + p["A_p"] * stroke
    s = 1.0 if u0 >= 0 else -1.0
    drop = (PS - s * pL0) / 2
    k_q = k_v * math.sqrt(drop)
    k_c = k_v * abs(u0) / (2 * math.sqrt(2 * (PS - s * pL0)))
    if regularised:  # r(D) = sqrt(p_s) g(z), z = D / p_s; r'(D) = g'(z) / sqrt(p_s)
        z, d2 = drop / PS, 1e-4
        g = z * (z * z + d2) ** -0.25 * (1 + d2) ** 0.25
        dg = (z * z / 2 + d2) * (z * z + d2) ** -1.25 * (1 + d2) ** 0.25
        k_q = k_v * math.sqrt(PS) * g
        k_c = k_v * abs(u0) * dg / math.sqrt(PS) / 2
    return k_q, k_c, 4 * beta * k_q / v_t, 4 * beta * (k_c + 2e-13) / v_t


OPERATING_POINTS = [(5.0, 10e5), (0.0, 0.0), (-8.0, 15e5), (12.0, -20e5)]


def test_linearisation_at_mid_stroke_with_the_piston_blocked():
    """jax.jacfwd of vector_field in u and p_L at mid-stroke, qdot = 0: the closed form's
    4 beta K_q / V_t and 4 beta (K_c + C_tl) / V_t, to 1e-9 with the regularised root's
    r(D), r'(D), and within the regularisation's own error of the exact root's (z = D / p_s
    in [0.4, 0.7] here: K_q's d^2 (1 - 1/z^2) / 4, below 1.4e-4; K_c's d^2 (3 / (4 z^2) +
    1/4), below 5e-4). At the null, K_c = 0: b0 is the leakage's, 4 beta C_tl / V_t = 9.3
    1/s."""
    plant = _plant()
    p = numpy_params(plant)
    q = _mid_stroke(p)
    np.testing.assert_allclose(rod_position(p, q), 0.04, rtol=1e-12)

    @jax.jit
    def jac(q, pL, u):
        def pdot(pL, u):
            return ea.vector_field(plant, q, jnp.zeros(2), pL, u)[2]

        return jax.jacfwd(pdot, argnums=(0, 1))(pL, u)

    for u0, pL0 in OPERATING_POINTS:
        d_pl, d_u = (np.asarray(j) for j in jac(jnp.asarray(q), jnp.full(2, pL0), jnp.full(2, u0)))
        for d in (d_pl, d_u):
            np.testing.assert_array_equal(d - np.diag(np.diag(d)), 0.0)  # joint by joint
        gain, decay = np.diag(d_u), -np.diag(d_pl)
        _, _, want_gain, want_decay = _closed_form(p, u0, pL0, regularised=True)
        np.testing.assert_allclose(gain, want_gain, rtol=1e-9, err_msg=f"{u0, pL0}")
        np.testing.assert_allclose(decay, want_decay, rtol=1e-9, err_msg=f"{u0, pL0}")
        _, _, exact_gain, exact_decay = _closed_form(p, u0, pL0, regularised=False)
        np.testing.assert_allclose(gain, exact_gain, rtol=2e-4)
        np.testing.assert_allclose(decay, exact_decay, rtol=6e-4)
        if u0 == 0.0:
            np.testing.assert_allclose(decay, 4 * 6.9e8 * 2e-13 / 5.928e-5, rtol=1e-3)


def test_valve_linearisation_is_the_closed_form():
    """ehaarm.valve_linearisation: K_q, K_c, a0 = 4 beta K_q / (V_t K_sv) [Pa/(mm s)] and
    b0 against the closed form with the exact root (where the regularised one differs by
    more than 1e-6, the helper's is the exact)."""
    if not hasattr(ea, "valve_linearisation"):
        pytest.skip("ehaarm has no valve_linearisation")
    plant = _plant()
    p = numpy_params(plant)
    for u0, pL0 in OPERATING_POINTS:
        lin = ea.valve_linearisation(plant, u0, pL0)
        k_q, k_c, gain, decay = _closed_form(p, u0, pL0, regularised=False)
        np.testing.assert_allclose(lin["K_q"], k_q, rtol=1e-12, err_msg=f"{u0, pL0}")
        np.testing.assert_allclose(lin["K_c"], k_c, rtol=1e-12, err_msg=f"{u0, pL0}")
        np.testing.assert_allclose(lin["a0"], gain / p["K_sv"], rtol=1e-12)
        np.testing.assert_allclose(lin["b0"], decay, rtol=1e-12)
    # the null's, in numbers: a0 = 1.05e9 Pa/(mm s) (the paper's 2.2e8), b0 = 9.3 1/s
    lin = ea.valve_linearisation(plant)
    np.testing.assert_allclose(lin["a0"], 1.05e9, rtol=5e-3)
    np.testing.assert_allclose(lin["b0"], 9.31, rtol=5e-3)


# ----------------------------------------------------------------------- piston flow
def _arm_rate(q, qd):
    """(l(q), y' = l qdot): dc/dq = kappa varsigma sin(q + eps) / c(q), by hand."""
    k, s, eps = 0.403, 0.055, np.array([6.1, 13.8]) * DEG
    c = np.sqrt(k * k + s * s - 2 * k * s * np.cos(q + eps))
    lever = k * s * np.sin(q + eps) / c
    return lever, lever * qd


QS = [np.array([30.5, 48.5]) * DEG, np.array([72.0, 92.0]) * DEG, np.array([115.0, 135.0]) * DEG]


def test_a_closed_valve_compresses_the_chambers_with_the_piston():
    """u = 0, no leakage, the joints moving: p_a' = -beta A_p y' / V_a and p_b' = beta A_b y'
    / V_b with V_a = V_0 + A_p y and V_b = V_0 + A_b (L - y), near both ends of the range
    and mid-way, to 1e-9; the symmetric cylinder's p_L' = -(4 beta / V_t) A_p y'."""
    chambers, sym = (_plant(rod, leak_in=0.0, leak_ex=0.0) for rod in (ROD, None))
    p = numpy_params(chambers)
    a_p, alpha, beta = p["A_p"], p["alpha"], 6.9e8
    assert alpha == pytest.approx(1 - math.pi * ROD**2 / 4 / a_p, rel=1e-15)
    qd = np.array([0.4, -0.7])
    pa, pb = np.array([30e5, 12e5]), np.array([8e5, 25e5])
    for q in QS:
        _, yd = _arm_rate(q, qd)
        y = rod_position(p, q)
        assert np.all((y > 0.002) & (y < 0.078))
        v_a, v_b = 1e-5 + a_p * y, 1e-5 + alpha * a_p * (0.08 - y)
        want_a, want_b = -beta * a_p * yd / v_a, beta * alpha * a_p * yd / v_b
        _, _, d_pl, d_pb = _field(chambers, q, qd, pa - alpha * pb, np.zeros(2), pb=pb)
        np.testing.assert_allclose(d_pb, want_b, rtol=1e-9)
        np.testing.assert_allclose(d_pl + alpha * d_pb, want_a, rtol=1e-9)  # p_a'
        _, _, d_sym = _field(sym, q, qd, pa - pb, np.zeros(2))
        np.testing.assert_allclose(d_sym, -4 * beta * a_p * yd / (2e-5 + a_p * 0.08), rtol=1e-9)


def test_the_current_that_balances_the_piston_holds_the_pressure():
    """The joints moving at qdot, the current from the closed form that makes the bore
    side's valve flow the piston's A_p y' plus the leakage (Q_a = K_v u r(P - p_a) for
    y' > 0, K_v u r(p_a - p_T) for y' < 0): the library's p_a' is 0 (to 1e-9 of the piston
    term); for the symmetric cylinder, Q_L = C_tl p_L + A_p y' holds p_L."""
    extra = dict(tank=1e5, leak_ex=1e-13)
    chambers, sym = _plant(ROD, **extra), _plant(**extra)
    p = numpy_params(chambers)
    a_p, alpha, beta, k_v = p["A_p"], p["alpha"], 6.9e8, 4e-3 / 60 / (20 * math.sqrt(35e5))
    c_in, c_ex, p_t = 2e-13, 1e-13, 1e5
    pa, pb, pL = np.array([28e5, 20e5]), np.array([15e5, 22e5]), np.array([12e5, -9e5])
    for q in QS:
        for qd in (np.array([0.3, -0.5]), np.array([-0.6, 0.2])):
            _, yd = _arm_rate(q, qd)
            q_a = a_p * yd + c_in * (pa - pb) + c_ex * (pa - p_t)
            u = q_a / (k_v * signed_root(np.where(q_a >= 0, PS - pa, pa - p_t), PS))
            assert np.all(np.sign(u) == np.sign(yd)) and np.all(np.abs(u) < 20)
            _, _, d_pl, d_pb = _field(chambers, q, qd, pa - alpha * pb, u, pb=pb)
            piston = beta * a_p * np.abs(yd) / (1e-5 + a_p * rod_position(p, q))
            assert np.all(np.abs(d_pl + alpha * d_pb) < 1e-9 * piston), d_pl + alpha * d_pb
            # the symmetric cylinder: Q_L = K_v u r((P - p_T - sgn(u) p_L) / 2)
            q_l = a_p * yd + (c_in + c_ex / 2) * pL
            drop = (PS - p_t - np.where(q_l >= 0, pL, -pL)) / 2
            u = q_l / (k_v * signed_root(drop, PS))
            _, _, d_sym = _field(sym, q, qd, pL, u)
            v_t = 2e-5 + a_p * 0.08
            assert np.all(np.abs(d_sym) < 1e-9 * 4 * beta * a_p * np.abs(yd) / v_t), d_sym


def test_the_fixed_step_follows_the_cylinder():
    """Under continuous control a plant with a supply takes the fixed engine's step of
    1/4800 s (a coarser one given is refused before any work); sampled control and the
    paper's plant keep 1/1200 s; a sweep's default solver takes the step its runs need."""
    from ehaarm._simulate import FastSolver
    from ehaarm.sweep import SweepConfig

    assert ea.RunSpec(scenario="sim-uncertain", engine="fixed", supply_bar=50).step == 1 / 4800
    assert ea.RunSpec(scenario="sim-uncertain", engine="fixed").step == 1 / 1200
    assert ea.RunSpec(scenario="bench-b-real", engine="fixed").step == 1 / 1200
    assert ea.RunSpec(scenario="bench-b", engine="fixed", supply_bar=50).step == 1 / 1200
    assert ea.RunSpec(scenario="bench-b", engine="fixed", supply_bar=50,
                      sample_period=None).step == 1 / 4800  # fmt: skip
    with pytest.raises(ea.EhaarmError, match="too coarse for the valve-controlled cylinder"):
        ea.RunSpec(scenario="sim-uncertain", engine="fixed", supply_bar=50, dt=1 / 1200)
    ea.RunSpec(scenario="sim-uncertain", engine="fixed", supply_bar=50, dt=1 / 9600)
    cfg = SweepConfig(scenario="sim-uncertain", controllers=("tbc",), samples=2, t1=0.5)
    assert cfg.solver.dt == 1 / 1200
    cfg = SweepConfig(
        scenario="sim-uncertain", controllers=("tbc",), samples=2, t1=0.5, supply_bar=50.0
    )
    assert cfg.solver.dt == 1 / 4800 and cfg.spec.step == 1 / 4800
    # a step given is the step taken: 1/1200 s with a supply is refused, not replaced
    with pytest.raises(ea.EhaarmError, match="too coarse for the valve-controlled cylinder"):
        SweepConfig(scenario="sim-uncertain", controllers=("tbc",), samples=2, t1=0.5,
                    supply_bar=50.0, solver=FastSolver(dt=1 / 1200))  # fmt: skip


@pytest.mark.parametrize("rod", [None, 0.016])
@pytest.mark.parametrize("extend", [True, False])
def test_deliverable_speed_is_the_steady_flow_of_the_open_valve(rod, extend):
    """At the speed ``deliverable_speed`` gives, the valve open at its rated current and the
    chambers at the pressures that pass that flow hold still: the vector field's pressure
    rates vanish (leakage off) to the orifice root's regularisation, against the piston
    term they balance."""
    hyd = ea.Hydraulics(supply=50e5, rod=rod, leak_in=0.0, tank=2e5)
    plant = ea.Plant(hydraulics=hyd, stops=None)
    act = plant.actuator
    q = jnp.asarray([70.0, 90.0]) * np.pi / 180
    p_L = jnp.asarray([8e5, -6e5])
    v = ea.deliverable_speed(plant, p_L, jnp.asarray([extend, extend]))
    assert np.all(np.asarray(v) > 0.05)  # (tens of mm/s: a real flow)
    l = np.asarray(ea.force_arm(act, q))
    sign = 1.0 if extend else -1.0
    qdot = jnp.asarray(sign * np.asarray(v) / l)
    u = jnp.full(2, sign * 20.0)
    k = 4e-3 / 60 / (20.0 * np.sqrt(70e5 / 2)) * 20.0  # K_v i_n from the rating, by hand
    a_p = 4.91e-4
    alpha = 1.0 if rod is None else 1 - np.pi * rod**2 / (4 * a_p)
    a_b = alpha * a_p
    vv = np.asarray(v)
    if rod is None:  # the load-pressure model: A_p v = K sqrt((p_s - p_T -+ p_L) / 2)
        rates = ea.vector_field(plant, q, qdot, p_L, u)[2]
        scale = 4 * 6.9e8 / (2e-5 + a_p * 0.08) * a_p * vv
    else:
        if extend:  # A_p v = K sqrt(p_s - p_a), A_b v = K sqrt(p_b - p_T)
            p_a, p_b = 50e5 - (a_p * vv / k) ** 2, 2e5 + (a_b * vv / k) ** 2
        else:  # A_p v = K sqrt(p_a - p_T), A_b v = K sqrt(p_s - p_b)
            p_a, p_b = 2e5 + (a_p * vv / k) ** 2, 50e5 - (a_b * vv / k) ** 2
        np.testing.assert_allclose(p_a - alpha * p_b, np.asarray(p_L), rtol=1e-9, atol=1e-3)
        out = ea.vector_field(plant, q, qdot, p_L, u, 0.0, jnp.asarray(p_b))
        rates = np.abs(np.asarray(out[2])) + np.abs(np.asarray(out[3]))  # p_L' and p_b'
        scale = 6.9e8 / 1e-5 * a_b * vv
    assert np.max(np.abs(np.asarray(rates)) / scale) < 2e-3


def test_a_chamber_cavitates_instead_of_stretching_the_oil():
    """With the valve closed and no leakage, a rod drawn out at constant speed expands the
    bore side: its pressure falls as beta A_p y' / V_a (by hand) down to cavitation + 0.5
    bar and then stops at the cavitation pressure (-1 bar) instead of falling on, while the
    annulus, compressed, rises as the oil alone would. The throttle's smoothstep by hand."""
    from scipy.integrate import solve_ivp

    hyd = ea.Hydraulics(supply=50e5, rod=0.016, leak_in=0.0)
    plant = ea.Plant(hydraulics=hyd, stops=None)
    q = jnp.asarray([70.0, 90.0]) * np.pi / 180
    qdot = jnp.asarray([0.2, 0.0])
    rates = jax.jit(lambda x: ea.vector_field(plant, q, qdot, x[0], jnp.zeros(2), 0.0, x[1]))
    alpha = 1 - np.pi * 0.016**2 / (4 * 4.91e-4)

    def rhs(t, x):  # x = (p_a, p_b) of joint 1, the other joint at rest at 10 / 10 bar
        p_a, p_b = jnp.asarray([x[0], 10e5]), jnp.asarray([x[1], 10e5])
        d = rates(jnp.stack([p_a - alpha * p_b, p_b]))
        dpb = float(d[3][0])
        return [float(d[2][0]) + alpha * dpb, dpb]

    # the bore side's rate well above the cavitation band, against the closed form
    y = float(ea.stroke_position(plant.actuator, hyd, q)[0])
    l = float(ea.force_arm(plant.actuator, q)[0])
    want = -6.9e8 * 4.91e-4 * l * 0.2 / (1e-5 + 4.91e-4 * y)
    np.testing.assert_allclose(rhs(0.0, [20e5, 20e5])[0], want, rtol=1e-9)
    sol = solve_ivp(rhs, (0.0, 0.05), [5e5, 20e5], rtol=1e-9, atol=1.0, max_step=1e-4)
    p_a = sol.y[0]
    assert p_a.min() >= -1e5 - 1.0  # never below the cavitation pressure
    assert p_a[-1] < -1e5 + 0.02e5  # and it got there (within 0.02 bar)
    assert sol.y[1][-1] > 20e5 + 10e5  # the annulus compressed meanwhile
    # the throttle: half the rate half-way through the band, none at its foot, a rise free
    for p, scale in ((-0.75e5, 0.5), (-1e5, 0.0), (-0.5e5, 1.0), (-0.9e5, 0.104)):
        x = (p + 1e5) / 0.5e5
        assert 3 * x**2 - 2 * x**3 == pytest.approx(scale, abs=1e-12)
        assert float(cavitation_throttle(hyd, p, -7.0)) == pytest.approx(-7.0 * scale, rel=1e-12)
        assert float(cavitation_throttle(hyd, p, 7.0)) == 7.0


@pytest.mark.parametrize(
    "make, needle",
    [
        (
            lambda: ea.Plant(hydraulics=ea.Hydraulics(stroke=0.05, rod=0.016)),
            "shorter than the travel",
        ),
        (lambda: ea.Hydraulics(supply=np.inf, rise=1.0), "needs a finite supply"),
        (lambda: ea.Hydraulics(reading="difference"), "give the single-rod cylinders their rod"),
        (lambda: ea.Hydraulics(rod=0.016, reading="sum"), "reading must be one of"),
        (lambda: ea.Hydraulics(rod=0.016, reading=0.5), r"or its index, 0 or 1\), got 0.5"),
        (lambda: ea.Hydraulics(reading=1.0), "give the single-rod cylinders their rod"),
        (lambda: ea.Hydraulics(rated_current=0.0), "rated_current must be a finite number > 0"),
        (lambda: ea.Hydraulics(cavitation=0.0), "cavitation must be a finite pressure"),
        (lambda: ea.deliverable_speed(ea.Plant(), 0.0, True), "needs Plant.hydraulics"),
    ],
)
def test_a_cylinder_that_cannot_be_is_refused(make, needle):
    with pytest.raises(ea.EhaarmError, match=needle):
        make()
