"""The readings study: each reading's switch does what its name says."""

import json
import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm as ea
from ehaarm._cli._main import main
from ehaarm._simulate import controller_params, get_scenario
from ehaarm._studies._paper._readings import (
    DECLARED,
    STROKE_M,
    Reading,
    _start,
    reading_controller,
    reading_plant,
    reading_scenario,
    study_readings,
    w0_path,
)

from .reference import DEG, NOMINAL, STOPS, force_arm, friction, matrices, plant_rhs


def _rod_length(q, j):
    """Cylinder length by the law of cosines of (4), written out here."""
    k, s, eps = NOMINAL["kappa"], NOMINAL["varsigma"], NOMINAL["eps"][j]
    return math.sqrt(k * k + s * s - 2 * k * s * math.cos(q + eps))


def test_default_reading_is_the_default_plant_and_controllers():
    p = reading_plant(Reading())
    d = ea.Plant()
    np.testing.assert_array_equal(np.asarray(p.stops.lower), np.asarray(d.stops.lower))
    assert float(p.arm.mu) == 500.0 and float(p.arm.viscous) == 0.0
    assert float(p.arm.friction_speed) == 0.1
    c = reading_controller(Reading(), "annc", None)
    assert float(c.model.gamma) == 20.0 and float(c.model.eta) == 0.02
    assert c.model.leak_to == "zero" and float(c.model.accel_tau) == 2e-3


def test_end_stop_readings():
    assert reading_plant(Reading(end_stops="off")).stops is None
    s = reading_plant(Reading(end_stops="stroke")).stops
    lo, hi = np.asarray(s.lower), np.asarray(s.upper)
    for j in range(2):
        # 80 mm of rod travel between the stops, the joint range's travel centred in it
        assert _rod_length(hi[j], j) - _rod_length(lo[j], j) == pytest.approx(STROKE_M, abs=1e-9)
        below = _rod_length(STOPS["lower"][j], j) - _rod_length(lo[j], j)
        above = _rod_length(hi[j], j) - _rod_length(STOPS["upper"][j], j)
        assert below == pytest.approx(above, abs=1e-9) and below > 1e-3
    assert np.all(lo < STOPS["lower"]) and np.all(hi > STOPS["upper"])


def test_start_readings():
    sc = get_scenario("sim-uncertain")
    plant = sc.plant(base=reading_plant(Reading()))
    q0, p0 = _start(Reading(), sc, plant)
    np.testing.assert_allclose(q0, [29.84, 47.85])
    assert p0 is None
    q0, p0 = _start(Reading(start="demand"), sc, plant)
    np.testing.assert_allclose(q0, [72.8, 91.9])
    q0, p0 = _start(Reading(start="hold"), sc, plant)
    # the held load pressure balances the (perturbed) arm's gravity torque exactly
    ref = dict(NOMINAL)
    for k, f in sc.scales.items():
        ref[k] = ref[k] * f
    q = np.asarray(q0) * DEG
    _, _, G = matrices(ref, q, np.zeros(2))
    np.testing.assert_allclose(np.asarray(p0) * force_arm(ref, q) * ref["A_p"], G, rtol=1e-10)
    # the stroke reading starts on its own, lower stops
    stroke = reading_plant(Reading(end_stops="stroke"))
    q0, _ = _start(Reading(end_stops="stroke"), sc, sc.plant(base=stroke))
    np.testing.assert_allclose(np.asarray(q0) * DEG, np.asarray(stroke.stops.lower))


@pytest.mark.parametrize("eps", [0.03, 0.01])
def test_friction_readings(eps):
    qd = np.array([0.02, -0.5])
    q = np.array([60.0, 90.0]) * DEG
    l = force_arm(NOMINAL, q)
    r = Reading(friction_speed=eps)
    arm = reading_plant(r).arm
    got = ea.friction(arm, jnp.asarray(qd), jnp.asarray(l))
    np.testing.assert_allclose(got, friction(dict(NOMINAL, friction_speed=eps), qd, l), rtol=1e-12)
    viscous = reading_plant(Reading(friction="viscous")).arm
    got = ea.friction(viscous, jnp.asarray(qd), jnp.asarray(l))
    np.testing.assert_allclose(got, 500.0 * l * qd, rtol=1e-12)  # N s/m times rod velocity
    # the TBC's nominal model follows the reading
    tbc = reading_controller(Reading(friction="viscous"), "tbc", None)
    assert float(tbc.model.arm.mu) == 0.0 and float(tbc.model.arm.viscous) == 500.0


def test_z2_in_degrees_scales_the_adaptive_law():
    """(29) with z2 in deg/s: Wdot = -Gamma (S z2_deg + eta W), i.e. the rad/s law at
    Gamma x 180/pi and eta x pi/180."""
    rad = reading_controller(Reading(), "annc", None)
    deg = reading_controller(Reading(z2_units="deg"), "annc", None)
    assert float(deg.model.gamma) == pytest.approx(20.0 * 180 / math.pi)
    assert float(deg.model.eta) == pytest.approx(0.02 * math.pi / 180)
    q, qd = jnp.array([1.0, 1.5]), jnp.array([0.3, -0.2])
    a1, a1d, z2 = jnp.array([0.2, -0.1]), jnp.array([0.5, 0.4]), jnp.array([0.01, -0.03])
    state = rad.init_state(0.0, q, qd, None)
    w_rate_deg = deg.model.state_rate(q, qd, a1, a1d, z2, state)
    # the law evaluated by hand: Gaussian features (27) of the normalised input in NumPy
    x = np.concatenate([q, qd, a1, a1d])
    for i, (net, key) in enumerate(((rad.model.net1, "W1"), (rad.model.net2, "W2"))):
        lo, hi = np.asarray(net.in_lo), np.asarray(net.in_hi)
        xn = 2 * (x - lo) / (hi - lo) - 1
        d = xn[None, :] - np.asarray(net.centres)
        s = np.exp(-np.sum(d * d, axis=1) / np.asarray(net.sigma2))
        w = np.asarray(state[key])
        want = -20.0 * (s * float(z2[i]) * 180 / math.pi + 0.02 * w)
        np.testing.assert_allclose(np.asarray(w_rate_deg[key]), want, rtol=1e-10, atol=1e-12)


def test_leak_w0_and_accel_tau_readings():
    assert reading_controller(Reading(leak_to="prior"), "annc", None).model.leak_to == "prior"
    c = reading_controller(Reading(accel_tau=1e-2), "annc", None)
    assert float(c.model.accel_tau) == 1e-2
    fixed = reading_controller(Reading(w0="fixed"), "annc", None)
    np.testing.assert_array_equal(np.asarray(fixed.model.net1.sigma2), 1.0)
    np.testing.assert_array_equal(np.asarray(fixed.model.net2.sigma2), 1.0)
    trained = reading_controller(Reading(), "annc", None)
    assert not np.allclose(np.asarray(trained.model.net1.sigma2), 1.0)
    # the incremental (newrb-like) design: sigma^2 = 1, as many nodes as it grew
    grown = reading_controller(Reading(w0="incremental"), "annc", None)
    _, _, meta = ea.load_weights(w0_path(Reading(w0="incremental")))
    assert [grown.model.net1.nodes, grown.model.net2.nodes] == meta["nodes"]
    np.testing.assert_array_equal(np.asarray(grown.model.net2.sigma2), 1.0)


def test_supply_reading():
    """The supply reading: the plant's valves fed at 50 bar (the symmetric cylinder of
    tests/reference.py), every controller's runs affected; the default has none."""
    assert reading_plant(Reading()).hydraulics is None
    plant = reading_plant(Reading(supply="50bar"))
    assert float(plant.hydraulics.supply) == 50e5
    assert ("supply", "50bar") in Reading(supply="50bar").affects("pid")
    # the build-up: the bench's pressure preparation, on the bench runs only
    rise = Reading(supply="50bar-rise")
    assert reading_plant(rise.for_scenario("bench-a")).hydraulics.rise == 3.5
    assert rise.for_scenario("sim-tbc") == Reading()
    assert Reading(supply="50bar").for_scenario("sim-tbc") == Reading(supply="50bar")
    q, qd, pL, u = (
        np.array([1.0, 1.5]),
        np.zeros(2),
        np.array([20e5, -10e5]),
        np.array([10.0, 10.0]),
    )
    want = plant_rhs(NOMINAL, q, qd, pL, u, supply=50e5, delta=1e-2)[2]
    got = ea.vector_field(plant, *(jnp.asarray(a) for a in (q, qd, pL, u)))[2]
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-9)


def test_real_bench_reading():
    """bench=real: the bench runs take their -real twins (supply, chambers, valve, delay,
    sensors), every controller's runs are affected, the sim-* runs keep the default."""
    real = Reading(bench="real")
    assert ("bench", "real") in real.affects("pid")
    assert real.for_scenario("sim-tbc") == Reading()
    assert reading_scenario(real, "sim-tbc").name == "sim-tbc"
    assert reading_scenario(Reading(), "bench-b").name == "bench-b"
    sc = reading_scenario(real, "bench-b")
    plant = sc.plant(base=reading_plant(real))
    assert sc.name == "bench-b-real" and plant.delay == 0.005 and plant.valve is not None
    assert float(plant.hydraulics.rod) == 0.016 and plant.sensors is not None


def test_real_bench_difference_reading_reaches_the_runs():
    """bench=real-difference: the bench runs take their -real twins and their laws read
    p_a - p_b (``RunSpec.pressure_reading``): the run is asked for it, and the RunSpec's
    plant then gives the law p_L - (1 - alpha) p_b, alpha = 1 - (pi 16^2 / 4 mm^2) / A_p
    (the 16 mm rod in Table I's piston area A_p = 4.91e-4 m^2)."""
    from ehaarm._model import read_pressure
    from ehaarm._studies._paper import _readings

    r = Reading(bench="real-difference")
    assert r.for_scenario("sim-tbc") == Reading()
    assert reading_scenario(r, "bench-a").name == "bench-a-real"
    asked = [
        (a[0].name, kw["pressure_reading"])
        for _, _, (a, kw), _ in _readings.reading_runs(r, t1=0.1, steady_from=0.0, bench_gains={})
    ]
    assert ("bench-b-real", "difference") in asked and ("sim-tbc", None) in asked
    assert all((reading == "difference") == name.endswith("-real") for name, reading in asked)
    plant = ea.RunSpec(scenario="bench-b-real", pressure_reading="difference").plant()
    alpha = 1 - np.pi * 0.016**2 / 4 / 4.91e-4
    p_L, p_b = jnp.asarray([3e6, -1e6]), jnp.asarray([2e6, 4e6])
    np.testing.assert_allclose(
        np.asarray(read_pressure(plant, p_L, p_b)), np.asarray(p_L - (1 - alpha) * p_b),
        rtol=1e-12,
    )  # fmt: skip


def test_tbc_friction_reading():
    """tbc_friction=qdot: the TBC's F compensates the friction at the measured velocity, as
    (21) prints it; the default at alpha1. F checked in NumPy against the reference model;
    only the TBC's runs are affected."""
    r = Reading(tbc_friction="qdot")
    assert ("tbc_friction", "qdot") in r.affects("tbc")
    assert all(f != "tbc_friction" for f, _ in r.affects("annc") + r.affects("pid"))
    q, qd = np.array([1.0, 1.5]), np.array([0.03, -0.4])
    a1, a1d = np.array([0.2, -0.1]), np.array([0.5, 0.4])
    l = force_arm(NOMINAL, q)
    H, C, G = matrices(NOMINAL, q, qd)
    for reading, v in ((Reading(), a1), (r, qd)):
        ctrl = reading_controller(reading, "tbc", None)
        got = ctrl.model.estimate(*(jnp.asarray(x) for x in (q, qd, a1, a1d)), None)
        want = H @ a1d + C @ a1 + G + friction(NOMINAL, v, l) * l
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12)
    with pytest.raises(ea.EhaarmError, match="friction_at"):
        ea.tbc(friction_at="alpha2")
    # the run's metadata says which law ran
    assert controller_params(ctrl)["friction_at"] == "qdot"
    assert controller_params(ea.tbc())["friction_at"] == "alpha1"
    assert "friction_at" not in controller_params(ea.PID())


def test_study_changes_one_choice_at_a_time_and_declares_one_combination():
    rows = study_readings()
    assert rows[0] == ("default", Reading()) and rows[-1][1] == DECLARED
    names = [n for n, _ in rows]
    assert len(set(names)) == len(names)
    for _, r in rows[1:-1]:
        assert len(r.changed()) == 1
    assert len(DECLARED.changed()) > 1
    with pytest.raises(ea.EhaarmError, match="reading start"):
        Reading(start="elsewhere")


@pytest.mark.slow
def test_quick_study_writes_the_tables(tmp_path):
    """``ehaarm reproduce --readings --quick``: one row per reading, every claim's
    statements scored in each, the tables written; nothing else in the folder but the
    manifest of what the command wrote."""
    out = tmp_path / "r"
    assert main(["reproduce", "--readings", "--quick", "--out", str(out)]) == 0
    doc = json.loads((out / "readings.json").read_text())
    names = [n for n, _ in study_readings()]
    assert [r["name"] for r in doc["readings"]] == names
    default = doc["readings"][0]["claims"]
    assert [c["id"] for c in default] == [1, 2, 3, 4, 5, 6]
    for row in doc["readings"]:
        for c, d in zip(row["claims"], default):
            assert len(c["statements"]) == len(d["statements"])
            assert all(s["holds"] in (True, False, None) for s in c["statements"])
    text = (out / "READINGS.md").read_text()
    assert "declared combination" in text and "Readings that move it" in text
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["READINGS.md", "readings.json", ea.MANIFEST]
    )


def test_exact_qddot_reading_gives_the_plants_own_acceleration():
    """The upper-bound reading: the ANNC's qddot is the simulated plant's, contact included,
    instead of its dirty derivative."""
    plant = get_scenario("sim-uncertain").plant()
    ctrl = reading_controller(Reading(qddot="exact"), "annc", None)
    ctrl = eqx.tree_at(lambda c: c.model.oracle, ctrl, plant, is_leaf=lambda x: x is None)
    q = jnp.asarray(STOPS["lower"] - 0.1 * DEG)  # on the stops: the contact counts
    qd, pL = jnp.array([-0.3, 0.2]), jnp.array([1e6, -5e5])
    got = ctrl.model.acceleration_estimate(q, qd, pL, ctrl.init_state(0.0, q, qd, pL))
    want = ea.vector_field(plant, q, qd, pL, jnp.zeros(2))[1]
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-12)
    filt = reading_controller(Reading(), "annc", None)
    assert filt.model.oracle is None


def test_a_study_over_an_earlier_one_says_so_once_its_checks_pass(tmp_path, monkeypatch):
    """Over a folder of an earlier readings study, the study says that it replaces that
    study's files after the folder's checks and before its runs (the runs are cut short
    here)."""
    from ehaarm._studies._paper import _readings

    out = tmp_path / "r"
    ea.OutputFolder(out, "reproduce", _readings.READINGS_FILES).record()
    (out / "READINGS.md").write_text("an earlier study\n")
    logged = []

    def no_runs(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(_readings, "run_many", no_runs)
    with pytest.raises(KeyboardInterrupt):
        _readings.readings_study(out, quick=True, log=logged.append)
    assert logged[0] == f"note: {out} holds an earlier readings study; its files are replaced"
    assert (out / "READINGS.md").read_text() == "an earlier study\n"
