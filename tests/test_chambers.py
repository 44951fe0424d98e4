"""The two chamber pressures of single-rod cylinders (``Hydraulics(rod=...)``, ``--rod-mm``):
the vector field against tests/reference.py's chambers in physical units (piston flow,
stroke-dependent volumes, a valve rated by its flow, leakages), the thin rod at mid-stroke
as the symmetric cylinder's load-pressure model, no flow into a chamber at the supply
pressure, the start at the valve's null, what the law reads (the force's p_a - alpha p_b, or
the transducers' p_a - p_b with ``reading="difference"``), a short closed loop against the
reference's, the closed loop on three integrators, and bad input."""

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import ehaarm as ea
from ehaarm._cli._main import main
from ehaarm._model import area_ratio, chamber_start, read_pressure

from .reference import (
    DEG,
    JOINT_RANGE,
    NOMINAL,
    P_SCALE,
    chamber_null,
    chamber_rhs,
    load_rate,
    numpy_loop_for,
    numpy_params,
    rod_position,
    scipy_rollout,
)

PS = 50e5
ROD = 0.016  # the bench's UG1511R25/16-80


def _plant(rod=ROD, supply=PS, rise=0.0, **kw):
    return ea.Plant(hydraulics=ea.Hydraulics(supply=supply, rise=rise, rod=rod, **kw))


@eqx.filter_jit
def _field_jit(plant, q, qd, pL, u, t, pb):
    return ea.vector_field(plant, q, qd, pL, u, t=t, p_b=pb)[2:]


def _rates(plant, q, qd, pL, u, pb, t=0.0):
    """(p_L', p_b') of the library [Pa/s] (p_L' alone without chambers: pb None)."""
    f = (jnp.asarray(a, dtype=jnp.float64) for a in (q, qd, pL, u, t))
    d = _field_jit(plant, *f, None if pb is None else jnp.asarray(pb, dtype=jnp.float64))
    return tuple(np.asarray(a) for a in d)


def _mid_stroke(p):
    """q [rad] where y = L / 2, joint by joint."""
    lo, hi = JOINT_RANGE
    out = np.array(lo, dtype=float)
    for j in range(2):

        def f(x, j=j):
            qq = out.copy()
            qq[j] = x
            return rod_position(p, qq)[j] - p["stroke"] / 2

        out[j] = brentq(f, lo[j], hi[j], xtol=1e-15)
    return out


def test_area_ratio_is_the_annulus_over_the_bore():
    bore = 2 * math.sqrt(NOMINAL["A_p"] / math.pi)  # 25.0 mm
    np.testing.assert_allclose(bore, 0.025, rtol=1e-3)
    with jax.enable_x64(True):
        got = float(area_ratio(_plant()))
    np.testing.assert_allclose(got, (bore**2 - ROD**2) / bore**2, rtol=1e-12)
    np.testing.assert_allclose(numpy_params(_plant())["alpha"], got, rtol=1e-14)
    assert 0.58 < got < 0.60


@pytest.mark.parametrize("seed", [0, 1])
def test_chamber_rates_match_the_reference_in_physical_units(seed):
    """Random chamber pressures in [0, p_s], currents of both signs, moving joints, with
    and without a supply build-up (and a tank pressure): p_L' = p_a' - alpha p_b' and p_b'
    against the reference's (V / beta) p' = Q -+ C_in (p_a - p_b) - C_ex (p - p_T) -+ A y'
    with its own volumes and coefficients."""
    rng = np.random.default_rng(seed)
    tank = 0.0 if seed == 0 else 1.5e5
    plant = _plant(rise=2.0, tank=tank, leak_ex=1e-13 * seed)
    p = numpy_params(plant)
    alpha = p["alpha"]
    for t in (0.5, 3.0):
        line = tank + (PS - tank) * min(1.0, t / 2.0)
        for _ in range(20):
            q = np.array([rng.uniform(35, 110), rng.uniform(55, 130)]) * DEG
            qd = rng.uniform(-1, 1, 2)
            pa, pb = rng.uniform(0, PS, 2), rng.uniform(0, PS, 2)
            u = rng.uniform(-20, 20, 2)
            d_pl, d_pb = _rates(plant, q, qd, pa - alpha * pb, u, pb, t)
            want_a, want_b = chamber_rhs(p, q, qd, pa, pb, u, line)
            scale = np.abs(want_a) + alpha * np.abs(want_b)
            np.testing.assert_allclose(d_pb, want_b, rtol=1e-9, atol=1e-3)
            assert np.all(np.abs(d_pl - (want_a - alpha * want_b)) <= 1e-9 * scale + 1e-3)


def test_a_thin_rod_at_mid_stroke_is_the_load_pressure_model():
    """rod -> 0 (alpha -> 1) at mid-stroke (V_a = V_b = V_t / 2) with p_a, p_b = (P + p_T
    +- p_L) / 2, the joints moving: p_L' is the symmetric cylinder's (4 beta / V_t) (K_v u
    r((P - p_T - sgn(u) p_L) / 2) - C_tl p_L - A_p y'), C_tl = C_in + C_ex / 2 (to alpha's
    1.6e-9 from 1, of the terms that p_L' sums)."""
    extra = dict(tank=2e5, leak_ex=1e-13)
    thin, sym = _plant(rod=1e-6, **extra), _plant(rod=None, **extra)
    p = numpy_params(thin)
    q, qd = _mid_stroke(p), np.array([0.3, -0.4])
    np.testing.assert_allclose(rod_position(p, q), 0.04, rtol=1e-12)
    alpha = p["alpha"]
    for pl in (0.0, -2e6, 3.5e6):
        for u in (5.0, -5.0):
            pa, pb = (PS + 2e5 + pl) / 2, (PS + 2e5 - pl) / 2
            (want,) = _rates(sym, q, qd, np.full(2, pl), np.full(2, u), None)
            np.testing.assert_allclose(
                want, load_rate(numpy_params(sym), q, qd, np.full(2, pl), np.full(2, u)), rtol=1e-9
            )
            got, _ = _rates(thin, q, qd, np.full(2, pa - alpha * pb), np.full(2, u), np.full(2, pb))
            np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-8 * np.max(np.abs(want)))


def test_no_flow_into_a_chamber_at_the_supply_pressure():
    """u > 0 with p_a = p_s and u < 0 with p_b = p_s: the filling land sees no drop, so
    the chamber changes by the leakage alone (the piston at rest): V_a p_a' / beta = -C_in
    (p_a - p_b) - C_ex (p_a - p_T), V_a = V_0 + A_p y; and likewise for b."""
    plant = _plant(leak_ex=1e-13)
    p = numpy_params(plant)
    alpha, beta, c_in, c_ex, a_p = p["alpha"], 6.9e8, 2e-13, 1e-13, p["A_p"]
    q, qd = np.array([0.8, 1.2]), np.zeros(2)
    y = rod_position(p, q)
    v_a, v_b = 1e-5 + a_p * y, 1e-5 + alpha * a_p * (0.08 - y)
    pb = np.full(2, 2e6)
    d_pl, d_pb = _rates(plant, q, qd, PS - alpha * pb, np.full(2, 10.0), pb)
    want = -beta / v_a * (c_in * (PS - pb) + c_ex * PS)
    np.testing.assert_allclose(d_pl + alpha * d_pb, want, rtol=1e-9)  # p_a'
    pa = np.full(2, 1e6)
    d_pl, d_pb = _rates(plant, q, qd, pa - alpha * PS, np.full(2, -10.0), np.full(2, PS))
    np.testing.assert_allclose(d_pb, beta / v_b * (c_in * (pa - PS) - c_ex * PS), rtol=1e-9)


def test_runs_start_at_the_valves_null():
    """p_a + p_b = P(0) + p_T (equal drops over the two open lands), p_a - alpha p_b = p_L(0),
    kept >= 0; at the start of a build-up P(0) = p_T."""
    plant = _plant()
    with jax.enable_x64(True):
        alpha = float(area_ratio(plant))
        pb = np.asarray(chamber_start(plant, jnp.zeros(2)))
        held = np.asarray(chamber_start(plant, jnp.full(2, 1e6)))
        rising = np.asarray(chamber_start(_plant(rise=3.0), jnp.zeros(2)))
        tank = np.asarray(chamber_start(_plant(tank=3e5), jnp.full(2, -1e6)))
        rising_tank = np.asarray(chamber_start(_plant(rise=3.0, tank=3e5), jnp.zeros(2)))
    np.testing.assert_allclose(pb, chamber_null(PS, alpha)[1], rtol=1e-12)
    np.testing.assert_allclose(held + (1e6 + alpha * held), PS, rtol=1e-12)  # p_a + p_b = P
    np.testing.assert_array_equal(rising, 0.0)  # no pressure before the pump's
    np.testing.assert_allclose(tank, chamber_null(PS, alpha, -1e6, 3e5)[1], rtol=1e-12)
    np.testing.assert_allclose(tank + (-1e6 + alpha * tank), PS + 3e5, rtol=1e-12)
    np.testing.assert_allclose(rising_tank, 6e5 / (1 + alpha), rtol=1e-12)


@pytest.mark.parametrize("reading", ["force", "difference"])
def test_what_the_law_reads(reading):
    """On a recorded run with chambers, the command in the file is the law's at the state's
    p_L = p_a - alpha p_b (the default, the force's) or, with reading="difference", at the
    transducers' p_a - p_b = p_L - (1 - alpha) p_b; the two differ."""
    sc = ea.get_scenario("bench-b")
    hyd = ea.Hydraulics(supply=PS, rod=ROD, reading=reading)
    plant = dataclasses.replace(sc.plant(), hydraulics=hyd)
    assert ea.Hydraulics(supply=PS, rod=ROD).reading_name == "force"
    ctrl = ea.tbc()
    with jax.enable_x64(True):
        r = ea.simulate(plant, ctrl, sc.demand(), sc.q0(), t1=0.2, umax=20.0,
                        sample_period=0.005, save_dt=0.01)  # fmt: skip
        s = ea.signals(r, plant, ctrl, sc.demand(), 20.0)
        ctrl_s = ctrl.sampled(0.005)
        i = 7
        alpha = numpy_params(plant)["alpha"]
        p_ab = np.asarray(r.p_L[i]) - (1 - alpha) * np.asarray(r.p_b[i])
        read = p_ab if reading == "difference" else np.asarray(r.p_L[i])
        other = np.asarray(r.p_L[i]) if reading == "difference" else p_ab
        c = jax.tree_util.tree_map(lambda a: a[i], r.ctrl)
        want = ctrl_s(r.ts[i], r.q[i], r.qdot[i], jnp.asarray(read), c, sc.demand()).u
        wrong = ctrl_s(r.ts[i], r.q[i], r.qdot[i], jnp.asarray(other), c, sc.demand()).u
    np.testing.assert_allclose(np.asarray(s.u_cmd[i]), np.asarray(want), rtol=1e-12)
    assert np.max(np.abs(np.asarray(wrong) - np.asarray(want))) > 1e-3
    np.testing.assert_allclose(
        np.asarray(read_pressure(plant, r.p_L[i], r.p_b[i])), read, rtol=1e-12
    )


@pytest.mark.parametrize("reading", ["force", "difference"])
def test_a_short_closed_loop_agrees_with_the_reference(reading):
    """TBC on bench-a's plant with 50 bar and 16 mm rods, continuous control, over 0.2 s:
    the adaptive solve and the reference's SciPy rollout (its chambers in physical units,
    its law reading p_L or p_a - p_b) give the same angles and chamber pressures."""
    sc = ea.get_scenario("bench-a")
    plant = sc.plant(hydraulics=ea.Hydraulics(supply=PS, rod=ROD, reading=reading))
    ctrl, t1, umax = ea.tbc(), 0.2, 20.0
    r = ea.simulate(plant, ctrl, sc.demand(), sc.q0(), t1=t1, umax=umax, save_dt=0.01,
                    solver=ea.SolverOptions(rtol=1e-10, atol=1e-10))  # fmt: skip
    loop, y0 = numpy_loop_for(ctrl, plant, sc.demand(), sc.q0(), umax)
    assert loop.difference == (reading == "difference")
    ref = scipy_rollout(loop, y0, t1, 0.01, rtol=1e-10, atol=1e-12)
    assert int(r.status) == ref.status == 0
    alpha = loop.alpha
    pa, pb = ref.y[:, 4:6] * P_SCALE, ref.y[:, -2:] * P_SCALE
    np.testing.assert_allclose(np.asarray(r.q), ref.y[:, 0:2], rtol=0, atol=1e-8)
    np.testing.assert_allclose(np.asarray(r.p_b), pb, rtol=0, atol=1.0)  # [Pa]
    np.testing.assert_allclose(np.asarray(r.p_L), pa - alpha * pb, rtol=0, atol=1.0)  # [Pa]
    np.testing.assert_allclose(np.asarray(r.p_b[0]), chamber_null(PS, alpha)[1], rtol=1e-12)
    assert np.ptp(pb) > 0.1 * PS  # the chambers did move


@pytest.mark.slow  # three integrators over 2 s (about a minute): with the slow tests (CI runs them)
def test_closed_loop_with_chambers_on_three_integrators():
    """sim-uncertain, PID at 20 mA, 50 bar supply and 16 mm rods over 2 s: the adaptive
    solve, the sweep's fixed-step loop and the NumPy/SciPy reference (its chambers in
    physical units) agree; the chamber pressures stay within [0, p_s] up to the roots'
    regularisation, and the chambers change the run. (PID reads no pressure; the
    backstepping laws, which take the transducers' p_a - p_b for the force's, leave the
    envelope within a second on this plant, where integrators part exponentially.)"""
    from ehaarm._registry import make_controller

    from .loops import adaptive_metrics, three_integrators

    sc = ea.get_scenario("sim-uncertain")
    ctrl, dem, q0 = make_controller("pid"), sc.demand(), sc.q0()
    hyd = ea.Hydraulics(supply=PS)
    plant = sc.plant(hydraulics=dataclasses.replace(hyd, rod=jnp.asarray(ROD)))
    t1, umax = 2.0, 20.0
    ref, m, (fast, status), (want, ref_status) = three_integrators(plant, ctrl, dem, q0, umax, t1)
    m_free = adaptive_metrics(sc.plant(hydraulics=hyd), ctrl, dem, q0, umax, t1)
    assert int(ref.status) == status == ref_status == 0
    with jax.enable_x64(True):
        alpha = float(area_ratio(plant))
    pb = np.asarray(ref.p_b)
    pa = np.asarray(ref.p_L) + alpha * pb
    for p in (pa, pb):
        assert p.min() > -0.01 * PS and p.max() < 1.01 * PS
    assert np.max(np.abs(np.asarray(m.rms_e) - np.asarray(m_free.rms_e))) > 0.05
    np.testing.assert_allclose(np.asarray(fast.rms_e), np.asarray(m.rms_e), rtol=5e-4)
    np.testing.assert_allclose(np.asarray(fast.u2_int), np.asarray(m.u2_int), rtol=5e-4)
    np.testing.assert_allclose(np.asarray(m.rms_e), want["rms_e"], rtol=2e-4)
    np.testing.assert_allclose(np.asarray(m.u2_int), want["u2_int"], rtol=2e-4)


def test_simulate_records_the_chambers(tmp_path, capsys):
    out = tmp_path / "r.npz"
    argv = ["simulate", "--scenario", "bench-b-real", "--controller", "pid", "--t1", "0.2"]
    assert main([*argv, "--out", str(out)]) == 0
    arrays, meta = ea.load_trajectory(out)
    hyd = meta["plant"]["hydraulics"]
    assert hyd["rod_m"] == pytest.approx(ROD)
    np.testing.assert_allclose(arrays["p_a"], arrays["p_L"] + hyd["area_ratio"] * arrays["p_b"])
    np.testing.assert_allclose(arrays["p_b"][0], PS / (1 + hyd["area_ratio"]), rtol=1e-9)
    assert main([*argv, "--rod-mm", "0", "--out", str(tmp_path / "s.npz")]) == 0
    arrays, meta = ea.load_trajectory(tmp_path / "s.npz")
    assert "p_b" not in arrays and "rod_m" not in meta["plant"]["hydraulics"]


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["simulate", "--scenario", "sim-tbc", "--rod-mm", "16"], "give a supply pressure"),
        (["simulate", "--scenario", "bench-b-real", "--rod-mm", "25.1"], "[0, 21.7] mm"),
        (["simulate", "--scenario", "bench-b-real", "--rod-mm", "21.8"], "annulus of at least"),
        (["simulate", "--scenario", "bench-b-real", "--rod-mm", "-1"], "--rod-mm"),
        (["simulate", "--scenario", "bench-b-real", "--rod-mm", "nan"], "--rod-mm"),
        (["sweep", "--scenario", "bench-b", "--vary", "rod_mm=10:20"], "give a supply"),
        (["sweep", "--scenario", "bench-b-real", "--vary", "rod_mm=0:20"], "LO must be > 0"),
        (["sweep", "--scenario", "bench-b-real", "--vary", "rod_mm=10:30"], "--rod-mm"),
        (["tune", "--scenario", "bench-b", "--rod-mm", "16", "--steps", "1"], "give a supply"),
    ],
)
def test_bad_rod_input_exits_2(argv, needle, tmp_path, capsys):
    out = tmp_path / ("sw" if argv[0] == "sweep" else "r.json" if argv[0] == "tune" else "r.npz")
    extra = ["--samples", "4"] if argv[0] == "sweep" else []
    rc = main([*argv, "--controller", "tbc", *extra, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and len(err.splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.slow  # a sweep and adaptive replays: about a minute on 2 cores
def test_sweep_varies_the_rod_and_the_encoder_and_agrees_with_the_adaptive_path(tmp_path):
    """bench-b-real (every option on) with --vary rod_mm=10:20 --vary encoder_counts=2000:
    20000 --vary noise_deg=0.01:0.05: each sample's plant has its own rod, whole counts and
    angle noise (the readings of the fixed loop scatter by them), and the adaptive replay of
    each sample agrees with the fast loop."""
    import ehaarm.sweep as sw

    vary = sw.VarySpec(names=("m1", "rod_mm", "encoder_counts", "noise_deg"),
                       lo=(0.8, 10.0, 2000.0, 0.01), hi=(1.2, 20.0, 20000.0, 0.05),
                       paper_sample0=False)  # fmt: skip
    cfg = sw.SweepConfig(scenario="bench-b-real", controllers=("tbc",), samples=3, t1=0.5,
                         block=3, chunk=3, vary=vary, gains="bench")  # fmt: skip
    from .loops import sweep_and_replays

    out = tmp_path / "sw"
    # (float32 against float64 on a law that differentiates noisy, quantised angles: a
    # reading that rounds to the neighbouring count moves the command)
    reps = sweep_and_replays(cfg, out, rtol=1e-2)
    rods = set()
    for i, rep in enumerate(reps):
        rods.add(round(rep.factors["rod_mm"], 6))
        assert 10.0 <= rep.factors["rod_mm"] <= 20.0
        # both engines record the sample's plant and its chamber pressures
        fixed = sw.replay_sample(out, i)
        assert fixed.equal()
        for r in (rep, fixed):
            hyd = r.plant["hydraulics"]
            assert hyd["rod_m"] == pytest.approx(rep.factors["rod_mm"] * 1e-3)
            assert r.plant["sensors"]["counts_per_rev"] == round(rep.factors["encoder_counts"])
            np.testing.assert_allclose(
                r.arrays["p_a"], r.arrays["p_L"] + hyd["area_ratio"] * r.arrays["p_b"], rtol=1e-6
            )
        np.testing.assert_allclose(fixed.arrays["p_b"][0], rep.arrays["p_b"][0], rtol=1e-6)
        # the sample's own noise and counts: the reading's scatter about the truth
        step = 360.0 / round(rep.factors["encoder_counts"])
        want = math.hypot(rep.factors["noise_deg"], step / math.sqrt(12.0))
        got = np.std(np.degrees(fixed.arrays["q_meas"] - fixed.arrays["q"]))
        np.testing.assert_allclose(got, want, rtol=0.35)
    assert len(rods) == 3


@pytest.mark.parametrize(
    "value,needle", [("abc", "malformed settings"), (30.0, "no sweep can have")]
)
def test_a_damaged_sweep_json_is_one_line(tmp_path, value, needle):
    """A replay of a folder whose sweep.json holds a rod no sweep can have, or one of the
    wrong type: one line that names the file, not the user's --rod-mm."""
    import json

    import ehaarm.sweep as sw
    from ehaarm._studies._robustness._replay import config_from_folder

    cfg = sw.SweepConfig(scenario="bench-b-real", controllers=("tbc",), samples=2, gains="bench")
    st = json.loads(json.dumps(cfg.to_dict()))
    st["rod_mm"] = value
    (tmp_path / "sweep.json").write_text(json.dumps({"schema_version": 3, "settings": st}))
    with pytest.raises(ea.EhaarmError, match=needle) as err:
        config_from_folder(tmp_path)
    assert "sweep.json" in str(err.value) and "\n" not in str(err.value)
