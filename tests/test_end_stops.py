"""End stops: the contact against the independent NumPy plant, rest on the stops, the
load a 20 mA current pushes into a stop, energy in a drop onto a stop, gradients through a
contact, and controllers that never see it."""

import dataclasses

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm as ea
from ehaarm._model import contact_torque

from .reference import DEG, NOMINAL, STOPS, contact, force_arm, matrices, plant_rhs

RNG = np.random.default_rng(7)
LOWER, UPPER = STOPS["lower"], STOPS["upper"]
PENETRATION_BOUND = 0.5 * DEG  # [rad]


def _states_near_stops(n):
    """States in and up to 1 deg past either stop, moving either way."""
    side = RNG.integers(0, 2, (n, 2))
    past = RNG.uniform(-0.3, 1.0, (n, 2)) * DEG
    # a third within the damper's engagement depth (1e-4 rad) past the stop
    ramp = RNG.uniform(0, 2e-4, (n, 2))
    past = np.where(RNG.uniform(size=(n, 2)) < 1 / 3, ramp, past)
    q = np.where(side == 0, LOWER - past, UPPER + past)
    qd = RNG.normal(0, 1.5, (n, 2))
    pL = RNG.normal(0, 3e6, (n, 2))
    u = RNG.normal(0, 10, (n, 2))
    return q, qd, pL, u


def test_contact_matches_numpy_reference_near_and_past_the_stops():
    plant = ea.Plant()
    vf = jax.jit(lambda q, qd, p, u: ea.vector_field(plant, q, qd, p, u))
    touched = 0
    for q, qd, pL, u in zip(*_states_near_stops(200)):
        got = vf(q, qd, pL, u)[1]
        want = plant_rhs(NOMINAL, q, qd, pL, u)[1]
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
        touched += np.any(np.asarray(contact_torque(plant.stops, q, qd)) != 0)
    assert touched > 50  # the sample really exercises the contact


def test_bad_end_stops_refused():
    with pytest.raises(ea.EhaarmError, match="below upper"):
        ea.EndStops(lower=(1.0, 1.0), upper=(0.5, 2.0))
    with pytest.raises(ea.EhaarmError, match="must be > 0"):
        ea.EndStops(engage=0.0)
    with pytest.raises(ea.EhaarmError, match="damping"):
        ea.EndStops(damping=(-1.0, 30.0))


def test_no_end_stops_is_the_contact_free_plant():
    q = LOWER - 0.5 * DEG
    qd, pL, u = np.array([-1.0, 0.5]), np.array([1e6, -2e6]), np.zeros(2)
    got = ea.vector_field(ea.Plant(stops=None), q, qd, pL, u)[1]
    want = plant_rhs(NOMINAL, q, qd, pL, u, stops=None)[1]
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-10)
    with_stops = ea.vector_field(ea.Plant(), q, qd, pL, u)[1]
    tau = contact(STOPS, q, qd)
    assert np.all(tau > 0)  # both joints pushed back up
    H, _, _ = matrices(NOMINAL, q, qd)
    np.testing.assert_allclose(np.asarray(with_stops - got), np.linalg.solve(H, tau), rtol=1e-9)


def _open_loop(plant, q0, qd0, u, t1, fixed_dt=None, p0=None):
    """The plant alone under a constant current u [mA], from (q0, qd0, p0)."""
    u = jnp.asarray(u, dtype=float)

    def rhs(t, y, args):
        q, qd, p = y
        dq, dqd, dp = ea.vector_field(plant, q, qd, p * 1e6, u)
        return dq, dqd, dp / 1e6

    p0 = jnp.zeros(2) if p0 is None else jnp.asarray(p0) / 1e6
    ts = jnp.linspace(0, t1, 1001)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(rhs),
        diffrax.Tsit5(),
        0.0,
        t1,
        fixed_dt or 1e-4,
        (jnp.asarray(q0, dtype=float), jnp.asarray(qd0, dtype=float), p0),
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.ConstantStepSize()
        if fixed_dt
        else diffrax.PIDController(rtol=1e-8, atol=1e-9),
        max_steps=200_000,
    )
    q, qd, p = sol.ys
    return np.asarray(ts), np.asarray(q), np.asarray(qd), np.asarray(p) * 1e6


@pytest.mark.parametrize("fixed_dt", [None, 1 / 1200])
def test_arm_rests_on_its_lower_stops_for_5_s(fixed_dt):
    """The default start (rest at the lower limits, p_L = 0) is an equilibrium on the
    stops, adaptively and at the sweep's fixed step."""
    with jax.enable_x64(True):
        _, q, qd, _ = _open_loop(ea.Plant(), LOWER, np.zeros(2), np.zeros(2), 5.0, fixed_dt)
    assert np.all(np.isfinite(q))
    assert np.min(q - LOWER) > -PENETRATION_BOUND
    assert np.max(np.abs(qd[-100:])) < 1e-6  # at rest, not ringing
    # the resting penetration is the static balance k delta = G (no friction at rest)
    _, _, G = matrices(NOMINAL, q[-1], np.zeros(2))
    np.testing.assert_allclose(LOWER - q[-1], G / STOPS["stiffness"], rtol=1e-3)
    # and without stops the arm falls through its range
    with jax.enable_x64(True):
        _, q_free, _, _ = _open_loop(
            ea.Plant(stops=None), LOWER, np.zeros(2), np.zeros(2), 0.5, fixed_dt
        )
    assert np.min(q_free[:, 0] - LOWER[0]) < -5 * DEG


@pytest.mark.parametrize("end", ["lower", "upper"])
def test_stop_holds_the_actuator_pushing_at_20_mA(end):
    """20 mA into a stop (44 bar at steady state): the stop holds it within the bound, at
    the penetration of the static balance computed from the reference plant."""
    q0 = LOWER if end == "lower" else UPPER
    u = np.full(2, -20.0 if end == "lower" else 20.0)
    with jax.enable_x64(True):
        _, q, qd, p = _open_loop(ea.Plant(), q0, np.zeros(2), u, 0.2, p0=u * 2.2e5 * 1.0)
        _, q, qd, p = _open_loop(ea.Plant(), q[-1], qd[-1], u, 0.2, p0=p[-1])
    pen = (LOWER - q) if end == "lower" else (q - UPPER)
    assert np.max(pen) < PENETRATION_BOUND
    l = force_arm(NOMINAL, q[-1])
    _, _, G = matrices(NOMINAL, q[-1], np.zeros(2))
    push = np.abs(p[-1] * l * NOMINAL["A_p"] - G)  # the load on each stop [N m]
    assert np.all(push > 40)  # 55 to 110 N m: the force arm shrinks towards the upper stops
    np.testing.assert_allclose(pen[-1], push / STOPS["stiffness"], rtol=1e-3)


def _energy(arm, q, qd):
    """Kinetic + gravity potential + the stops' spring energy [J], from the reference."""
    e = []
    n4 = arm["m1"] * arm["Lc1"] + (arm["m2"] + arm["mf"]) * arm["L1"]
    n5 = arm["m2"] * arm["Lc2"] + arm["mf"] * arm["L2"]
    for qi, qdi in zip(q, qd):
        H, _, _ = matrices(arm, qi, qdi)
        v = arm["g"] * (n4 * np.sin(qi[0]) + n5 * np.sin(qi[0] + qi[1]))
        d = np.maximum(LOWER - qi, 0) + np.maximum(qi - UPPER, 0)
        e.append(0.5 * qdi @ H @ qdi + v + 0.5 * d @ (STOPS["stiffness"] * d))
    return np.asarray(e)


def test_a_drop_onto_the_stops_creates_no_energy():
    """Without friction and pressure the only dissipation is the contact's: the total
    energy never rises through impacts of both joints at 4 rad/s."""
    plant = ea.Plant(arm=dataclasses.replace(ea.ArmParams(), mu=jnp.asarray(0.0)))
    ref = dict(NOMINAL, mu=0.0)
    q0 = LOWER + np.array([3.0, 3.0]) * DEG
    with jax.enable_x64(True):
        _, q, qd, _ = _open_loop(plant, q0, np.array([-4.0, -4.0]), np.zeros(2), 0.6)
    e = _energy(ref, q, qd)
    assert np.all(np.diff(e) <= 1e-7 * abs(e[0]) + 1e-9)
    assert e[-1] < e[0] - 1.0  # the impacts dissipated
    assert np.min(q - LOWER) < -0.05 * DEG  # it did hit


# The fastest approach to a stop in the scenarios' runs (ehaarm reproduce): the elbow at
# 3.4 rad/s (sim-tbc, ANNC leaking to W(0)), the shoulder at 0.9 rad/s (sim-tbc, TBC).
FASTEST_APPROACH = np.array([0.9, 3.4])  # [rad/s]


def test_the_fastest_approach_of_the_scenarios_stays_within_the_bound():
    """Both joints hit their lower stops at 1.5 x the fastest approach of the scenarios."""
    q0 = LOWER + np.array([1.0, 1.0]) * DEG
    with jax.enable_x64(True):
        _, q, _, _ = _open_loop(ea.Plant(), q0, -1.5 * FASTEST_APPROACH, np.zeros(2), 0.3)
    assert np.min(q - LOWER) > -PENETRATION_BOUND
    assert np.min(q[:, 1] - LOWER[1]) < -0.05 * DEG  # it did hit


def test_gradient_through_a_contact_matches_central_differences():
    """d q(t1) / d qdot(0) in the middle of an impact on the elbow's stop, by reverse mode
    through a fixed-step solve, against central differences of the same solve
    (frictionless, so that the impact is the contact's alone)."""
    plant = ea.Plant(arm=dataclasses.replace(ea.ArmParams(), mu=jnp.asarray(0.0)))
    q0 = LOWER + np.array([5.0, 0.5]) * DEG

    def final_q(v):
        def rhs(t, y, args):
            q, qd = y
            return qd, ea.vector_field(plant, q, qd, jnp.zeros(2), jnp.zeros(2))[1]

        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(rhs),
            diffrax.Tsit5(),
            0.0,
            0.0055,
            1e-5,
            (jnp.asarray(q0), jnp.stack([jnp.asarray(0.0), v])),
            max_steps=1_000,
        )
        return sol.ys[0][-1, 1]

    with jax.enable_x64(True):
        final_q = jax.jit(final_q)
        v = jnp.asarray(-2.0)
        g = float(jax.grad(final_q)(v))
        h = 1e-6
        fd = (float(final_q(v + h)) - float(final_q(v - h))) / (2 * h)
        hit = float(final_q(v))
    assert hit < LOWER[1] - 0.02 * DEG  # t1 is inside the impact
    assert abs(g) > 1e-4
    np.testing.assert_allclose(g, fd, rtol=1e-5)


def test_controllers_never_see_the_contact():
    """The TBC's nominal qddot and the ANNC's training target F_true are contact-free:
    identical with and without stops at a state past a stop, where the plant's own
    acceleration differs."""
    from ehaarm._registry import make_controller
    from ehaarm._simulate import get_scenario

    sc = get_scenario("sim-tbc")
    dem = sc.demand()
    q = jnp.asarray(LOWER - 0.3 * DEG)
    qd, pL = jnp.array([-0.5, 0.2]), jnp.array([1e6, 5e5])
    ctrl = make_controller("annc")
    c0 = ctrl.init_state(0.0, q, qd, pL)
    roll = ea.Rollout(
        ts=jnp.array([0.5]),
        q=q[None],
        qdot=qd[None],
        p_L=pL[None],
        ctrl=jax.tree_util.tree_map(lambda a: a[None], c0),
        valid=jnp.array([True]),
        status=jnp.asarray(0),
        t_stop=jnp.asarray(1.0),
        num_steps=jnp.asarray(0),
    )
    with_stops = ea.signals(roll, ea.Plant(), ctrl, dem)
    without = ea.signals(roll, ea.Plant(stops=None), ctrl, dem)
    np.testing.assert_array_equal(np.asarray(with_stops.F_true), np.asarray(without.F_true))
    np.testing.assert_array_equal(np.asarray(with_stops.u_cmd), np.asarray(without.u_cmd))
    assert np.all(np.asarray(with_stops.tau_contact) > 0)
    assert np.all(np.asarray(without.tau_contact) == 0)
    tbc = make_controller("tbc")
    free = ea.vector_field(ea.Plant(stops=None), q, qd, pL, jnp.zeros(2))[1]
    est = tbc.model.acceleration_estimate(q, qd, pL, None)
    np.testing.assert_array_equal(np.asarray(est), np.asarray(free))
    plant_qdd = ea.vector_field(ea.Plant(), q, qd, pL, jnp.zeros(2))[1]
    assert np.max(np.abs(np.asarray(plant_qdd - free))) > 100.0


def test_the_numpy_closed_loop_runs_on_the_reference_plant_and_its_model_has_no_stops():
    """The NumPy closed loop of tests/reference.py reads this file's NOMINAL and STOPS from
    ea.Plant(), integrates the reference plant with the stops (plant_rhs, with the current
    it applies), and its TBC's model, like the package's, knows no stops."""
    from ehaarm._simulate import get_scenario

    from .reference import P_SCALE, numpy_loop_for, numpy_params

    p = numpy_params(ea.Plant())
    for k, v in NOMINAL.items():
        np.testing.assert_allclose(p[k], v, rtol=1e-15, err_msg=k)
    for k, v in STOPS.items():
        np.testing.assert_allclose(p["stops"][k], v, rtol=1e-15, err_msg=k)
    assert p["viscous"] == 0.0 and numpy_params(ea.Plant(stops=None))["stops"] is None
    sc = get_scenario("sim-tbc")
    loop, _ = numpy_loop_for(ea.tbc(), ea.Plant(), sc.demand(), sc.q0(), 20.0)
    free, _ = numpy_loop_for(ea.tbc(), ea.Plant(stops=None), sc.demand(), sc.q0(), 20.0)
    assert "stops" not in loop.law["model"]
    # (early times: every state near a stop is then inside the envelope)
    for (q, qd, pL, _), t in zip(zip(*_states_near_stops(50)), np.linspace(0, 0.2, 50)):
        y = np.concatenate([q, qd, pL / P_SCALE])
        u = np.clip(loop.control(t, y)[0], -20.0, 20.0)
        np.testing.assert_array_equal(u, np.clip(free.control(t, y)[0], -20.0, 20.0))
        ydot = loop.rhs(t, y)
        _, qdd, pdot = plant_rhs(NOMINAL, q, qd, pL, u)
        np.testing.assert_allclose(ydot[2:4], qdd, rtol=1e-12)
        np.testing.assert_allclose(ydot[4:6] * P_SCALE, pdot, rtol=1e-12)
        touching = np.any(contact(STOPS, q, qd) != 0)
        assert np.any(ydot[2:4] != free.rhs(t, y)[2:4]) == touching


@pytest.mark.parametrize(
    "scenario, umax, t1, joint, held_s, rms_atol, peak_tol",
    [
        # at 20 mA the shoulder cannot lift the heavier arm at first and rests on its stop
        ("sim-uncertain", 20.0, 2.0, 0, 0.2, 2e-3, dict(atol=1e-3, rtol=0)),
        # without saturation the elbow meets its stop near t = 1 s, held with some 200 mA
        pytest.param(
            "sim-tbc", np.inf, 1.5, 1, 0.05, 2e-2, dict(rtol=1e-4), marks=pytest.mark.slow
        ),
    ],
)
def test_fast_loop_agrees_with_the_adaptive_path_on_a_run_held_on_a_stop(
    scenario, umax, t1, joint, held_s, rms_atol, peak_tol
):
    """A TBC run that one joint's stop holds for a while: the sweep's fixed-step loop
    (default method and step) and the adaptive solve agree on the time in contact and the
    tracking; so does the independent NumPy/SciPy closed loop."""
    from .loops import three_integrators

    sc = ea.get_scenario(scenario)
    ref, m, (fast, status), (want, ref_status) = three_integrators(
        sc.plant(), ea.tbc(), sc.demand(), sc.q0(), umax, t1
    )
    assert int(ref.status) == status == ref_status == 0
    assert float(m.t_contact[joint]) > held_s  # the run really is held on that stop
    q = np.asarray(ref.q)
    assert np.all(LOWER - q.min(axis=0) < PENETRATION_BOUND)
    np.testing.assert_allclose(np.asarray(fast.t_contact), np.asarray(m.t_contact), atol=0.011)
    np.testing.assert_allclose(np.asarray(fast.rms_e), np.asarray(m.rms_e), atol=rms_atol)
    np.testing.assert_allclose(np.asarray(fast.peak_u), np.asarray(m.peak_u), **peak_tol)
    np.testing.assert_allclose(np.asarray(m.rms_e), want["rms_e"], atol=2e-3)
    np.testing.assert_allclose(np.asarray(m.t_contact), want["t_contact"], atol=0.011)


@pytest.mark.slow
def test_sim_tbc_stays_within_the_bound_and_the_printed_friction_does_not():
    """The unsaturated TBC of sim-tbc, which the elbow's lower stop blocks near t = 1 s:
    with the friction compensated at alpha1 (the default) both joints stay within the
    0.5 deg bound; compensated at qdot as (21) prints it, alpha2dot carries the nominal
    qddot times the friction tanh's slope, and on the blocked elbow the law drives p_L
    against the stop, more than 1.2 deg deep, with some 900 mA."""
    sc = ea.get_scenario("sim-tbc")
    depth, peak = {}, {}
    for at in ("alpha1", "qdot"):
        r = ea.run_scenario(sc, "tbc", controller=ea.tbc(friction_at=at), t1=1.3, save_dt=0.002)
        q = np.asarray(r.rollout.q)
        depth[at] = np.maximum(LOWER - q.min(axis=0), q.max(axis=0) - UPPER) / DEG
        peak[at] = np.abs(np.asarray(r.trajectory()["u"])).max(axis=0)
    assert np.all(depth["alpha1"] < PENETRATION_BOUND / DEG)
    assert depth["qdot"][1] > 1.2
    assert peak["qdot"][1] > 3 * peak["alpha1"][1]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", sorted(ea.SCENARIOS))
def test_every_scenario_keeps_the_joints_within_the_bound(scenario):
    """From each scenario's default start, each of its controllers (the bench runs on the
    shipped gain sets) keeps both joints within the stops' penetration bound over the
    whole run (or until the run leaves the envelope)."""
    from ehaarm._control._gains import bench_gains

    sc = ea.get_scenario(scenario)
    for ctrl in ("pid", "tbc", "annc"):
        gains = bench_gains(ctrl) if scenario.startswith("bench") and ctrl != "pid" else None
        r = ea.run_scenario(sc, ctrl, gains=gains)
        q = np.asarray(r.rollout.q)[np.asarray(r.rollout.valid)]
        depth = np.maximum(LOWER - q.min(axis=0), q.max(axis=0) - UPPER)
        assert np.all(depth < PENETRATION_BOUND), (ctrl, depth / DEG)
