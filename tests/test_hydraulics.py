"""The supply pressure (``ehaarm.Hydraulics``): the orifice flow against the exact
square-root law of tests/reference.py, no flow at p_L = p_s, an overrunning load, the static
load pressure against its analytic root, the paper's model as the limit of a large supply,
the closed loop on three integrators (adaptive, the sweep's fast loop, the NumPy/SciPy
reference), and bad input."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import ehaarm as ea
from ehaarm._cli._main import main

from .reference import DEG, NOMINAL, plant_rhs

PS = 50e5  # 50 bar [Pa]
FLOW_20MA = NOMINAL["K_sv"] * NOMINAL["a0"] * 20.0  # [Pa/s]


def _plant(supply=PS):
    return ea.Plant(hydraulics=ea.Hydraulics(supply=supply))


def _states(n, p_frac, seed=0):
    rng = np.random.default_rng(seed)
    q = np.stack([rng.uniform(35, 110, n), rng.uniform(55, 130, n)], axis=1) * DEG
    return (
        q,
        rng.uniform(-1, 1, (n, 2)),
        rng.uniform(-p_frac, p_frac, (n, 2)) * PS,
        rng.uniform(-20, 20, (n, 2)),
    )


def _pdot(plant, q, qd, pL, u, t=0.0):
    with jax.enable_x64(True):
        args = (jnp.asarray(a, dtype=jnp.float64) for a in (q, qd, pL, u))
        return np.asarray(ea.vector_field(plant, *args, t=t)[2])


def test_orifice_flow_follows_the_square_root_law():
    """|p_L| <= p_s / 2: the regularised root is within 1e-4 of the exact one there."""
    for q, qd, pL, u in zip(*_states(40, 0.5)):
        want = plant_rhs(NOMINAL, q, qd, pL, u, supply=PS)[2]
        np.testing.assert_allclose(_pdot(_plant(), q, qd, pL, u), want, atol=1e-4 * FLOW_20MA)
    # and the paper's model differs from it by far more than that
    q, qd, pL, u = (a[0] for a in _states(1, 0.5, seed=3))
    paper = plant_rhs(NOMINAL, q, qd, pL, u)[2]
    assert np.max(np.abs(_pdot(_plant(), q, qd, pL, u) - paper)) > 100 * 1e-4 * FLOW_20MA


def test_no_flow_at_the_supply_pressure_and_reverse_flow_beyond_it():
    q, qd = np.array([60.0, 90.0]) * DEG, np.zeros(2)
    b0 = NOMINAL["b0"]
    for u in ([5.0, -5.0], [20.0, -20.0]):
        u = np.asarray(u)
        at = np.array([PS, -PS])  # each valve pushing towards the supply pressure
        np.testing.assert_array_equal(_pdot(_plant(), q, qd, at, u), -b0 * at)
        over = 1.2 * at  # an overrunning load: oil flows back through the valve
        flow = _pdot(_plant(), q, qd, over, u) + b0 * over
        want = plant_rhs(NOMINAL, q, qd, over, u, supply=PS)[2] + b0 * over
        assert np.all(np.sign(flow) == -np.sign(u))
        np.testing.assert_allclose(flow, want, rtol=1e-3)


def test_static_load_pressure_is_the_root_of_flow_equals_leakage():
    """A held 20 mA: the load pressure settles where K_sv a0 u sqrt(1 - p / p_s) = b0 p
    (28.8 bar at 50 bar supply, against K_sv a0 u / b0 = 44.4 bar in the paper's model)."""
    b0 = NOMINAL["b0"]
    root = brentq(lambda p: FLOW_20MA * math.sqrt(1 - p / PS) - b0 * p, 0.0, PS)
    q, qd, u = np.array([60.0, 90.0]) * DEG, np.zeros(2), np.full(2, 20.0)
    sol = solve_ivp(
        lambda t, p: _pdot(_plant(), q, qd, p, u), (0, 0.3), np.zeros(2), rtol=1e-10, atol=1.0
    )
    np.testing.assert_allclose(sol.y[:, -1], root, rtol=2e-4)
    assert 28.8e5 < root < 28.9e5 < FLOW_20MA / b0


def test_a_large_supply_is_the_papers_model():
    """The flow factor is 1 - sgn(u) p_L / (2 p_s) + ...: 1e-7 of the flow at p_s = 1e13 Pa."""
    for q, qd, pL, u in zip(*_states(10, 0.5, seed=1)):
        np.testing.assert_allclose(
            _pdot(_plant(1e13), q, qd, pL, u),
            _pdot(ea.Plant(), q, qd, pL, u),
            rtol=0,
            atol=1e-6 * FLOW_20MA,
        )


def test_supply_builds_up_linearly_from_tank_pressure():
    """Hydraulics(rise=R): the flow of the orifices at the line pressure P(t) = p_s min(1,
    t / R), against the reference's orifice law at that line pressure; no flow at t = 0 on
    p_L = 0; the exact square root sqrt(P / p_s) at p_L = 0; the constant supply after R."""
    rise = 2.0
    plant = ea.Plant(hydraulics=ea.Hydraulics(supply=PS, rise=rise))
    for t in (0.0, 0.3, 1.0, 2.0, 5.0):
        line = PS * min(1.0, t / rise)
        for q, qd, pL, u in zip(*_states(6, 0.3, seed=3)):
            want = plant_rhs(NOMINAL, q, qd, pL, u, supply=PS, delta=1e-2, line=line)[2]
            got = _pdot(plant, q, qd, pL, u, t)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9 * FLOW_20MA)
    q, qd, zero, u = np.full(2, 1.0), np.zeros(2), np.zeros(2), np.array([20.0, -20.0])
    assert np.all(_pdot(plant, q, qd, zero, u, 0.0) == 0.0)  # no pressure, no flow
    ratio = _pdot(plant, q, qd, zero, u, 1.0) / (FLOW_20MA * np.sign(u))
    np.testing.assert_allclose(ratio, math.sqrt(0.5), rtol=1e-4)  # sqrt(P / p_s), P = p_s / 2
    np.testing.assert_array_equal(
        _pdot(plant, q, qd, zero + 1e5, u, 3.0), _pdot(_plant(), q, qd, zero + 1e5, u)
    )


@pytest.mark.slow  # three integrators over 2 s (about a minute): with the slow tests (CI runs them)
@pytest.mark.parametrize("rise", [0.0, 0.5])
def test_closed_loop_with_supply_on_three_integrators(rise):
    """sim-uncertain, TBC at 20 mA with a 100 bar supply (at 50 bar it leaves the
    envelope), constant or built up over the first 0.5 s: the adaptive solve, the sweep's
    fixed-step loop and the NumPy/SciPy reference agree; the load pressure stays below the
    supply pressure, and the supply changes the run."""
    from ehaarm._registry import make_controller

    from .loops import adaptive_metrics, three_integrators

    sc = ea.get_scenario("sim-uncertain")
    ctrl, dem, q0 = make_controller("tbc"), sc.demand(), sc.q0()
    plant = sc.plant(hydraulics=ea.Hydraulics(supply=2 * PS, rise=rise))
    t1, umax = 2.0, 20.0
    ref, m, (fast, status), (want, ref_status) = three_integrators(plant, ctrl, dem, q0, umax, t1)
    m_free = adaptive_metrics(sc.plant(), ctrl, dem, q0, umax, t1)
    assert int(ref.status) == status == ref_status == 0
    assert np.max(np.abs(np.asarray(ref.p_L))) < 2 * PS
    assert np.max(np.abs(np.asarray(m.rms_e) - np.asarray(m_free.rms_e))) > 0.05
    np.testing.assert_allclose(np.asarray(fast.rms_e), np.asarray(m.rms_e), atol=2e-3)
    np.testing.assert_allclose(np.asarray(fast.peak_u), np.asarray(m.peak_u), atol=1e-3)
    np.testing.assert_allclose(np.asarray(m.rms_e), want["rms_e"], atol=2e-3)


def test_simulate_records_the_supply(tmp_path, capsys):
    out = tmp_path / "r.npz"
    argv = ["simulate", "--scenario", "sim-tbc", "--controller", "pid", "--t1", "0.2"]
    assert main([*argv, "--supply-bar", "50", "--out", str(out)]) == 0
    _, meta = ea.load_trajectory(out)
    assert meta["plant"]["hydraulics"] == {"supply_Pa": 5e6}
    assert main([*argv, "--supply-bar", "50", "--supply-rise", "2", "--out", str(out)]) == 0
    arrays, meta = ea.load_trajectory(out)
    assert meta["plant"]["hydraulics"] == {"supply_Pa": 5e6, "rise_s": 2.0}
    # a rise alone builds up a -real scenario's own supply (and keeps its chambers)
    real = ["simulate", "--scenario", "bench-a-real", "--controller", "pid", "--t1", "0.05"]
    assert main([*real, "--supply-rise", "2", "--out", str(out)]) == 0
    _, meta = ea.load_trajectory(out)
    hyd = meta["plant"]["hydraulics"]
    assert (hyd["supply_Pa"], hyd["rise_s"], hyd["rod_m"]) == (5e6, 2.0, 0.016)
    assert main([*real, "--supply-bar", "60", "--out", str(out)]) == 0  # the rod stays too
    _, meta = ea.load_trajectory(out)
    assert meta["plant"]["hydraulics"]["rod_m"] == 0.016
    import ehaarm.sweep as sw

    cfg = sw.SweepConfig(scenario="bench-b-real", controllers=("tbc",), samples=2, supply_rise=2.0)
    hyd = cfg.nominal_plant().hydraulics
    assert float(hyd.supply) == 5e6 and float(hyd.rise) == 2.0
    capsys.readouterr()


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["simulate", "--scenario", "sim-tbc", "--controller", "pid", "--supply-bar", "0"], "--supply-bar must be"),
        (["simulate", "--scenario", "sim-tbc", "--controller", "pid", "--supply-bar", "nan"], "--supply-bar must be"),
        (["tune", "--scenario", "bench-b", "--controller", "tbc", "--supply-bar", "-5"], "--supply-bar must be"),
        (["sweep", "--samples", "4", "--supply-bar", "inf"], "--supply-bar must be"),
        (["sweep", "--samples", "4", "--vary", "supply=0.5:1.5"], "give it a value with --supply-bar"),
        (["simulate", "--scenario", "sim-tbc", "--controller", "pid", "--supply-bar", "50", "--supply-rise", "-1"], "--supply-rise must be"),
        (["simulate", "--scenario", "bench-b", "--controller", "pid", "--supply-rise", "2"], "give it with --supply-bar"),
        (["sweep", "--samples", "4", "--supply-bar", "50", "--supply-rise", "nan"], "--supply-rise must be"),
        (["sweep", "--samples", "4", "--vary", "supply_rise=1:3"], "give it with --supply-bar"),
        (["sweep", "--samples", "4", "--supply-bar", "50", "--vary", "supply_rise=-1:3"], "absolute range"),
        (["tune", "--scenario", "bench-b", "--controller", "tbc", "--supply-rise", "3"], "give it with --supply-bar"),
    ],
)  # fmt: skip
def test_bad_supply_input(tmp_path, capsys, argv, needle):
    out = tmp_path / (
        "sweep" if argv[0] == "sweep" else "o.npz" if argv[0] == "simulate" else "g.json"
    )
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not any(tmp_path.iterdir())


@pytest.mark.slow  # a sweep and an adaptive replay: with the slow tests (CI runs them)
def test_sweep_varies_the_supply_and_agrees_with_the_adaptive_path(tmp_path):
    """--supply-bar 100 --vary supply=0.5:1.5 --vary supply_rise=0:0.5 (with m1): each
    sample's plant has its own supply pressure and build-up, and the adaptive replay of the
    samples agrees with the fast loop."""
    import ehaarm.sweep as sw

    vary = sw.VarySpec(names=("m1", "supply", "supply_rise"), lo=(0.8, 0.5, 0.0),
                       hi=(1.2, 1.5, 0.5), paper_sample0=False)  # fmt: skip
    cfg = sw.SweepConfig(
        controllers=("tbc",), samples=3, t1=1.0, block=3, chunk=3, vary=vary, supply_bar=100.0
    )
    from .loops import sweep_and_replays

    reps = sweep_and_replays(cfg, tmp_path / "sw")
    assert all(0.0 <= rep.factors["supply_rise"] <= 0.5 for rep in reps)
    assert len({round(rep.factors["supply"], 6) for rep in reps}) == 3
