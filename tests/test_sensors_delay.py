"""Sampled control beyond the paper's ideal loop: the servo valve's dynamics, the transport
delay of the valve command and the sensors the law reads (noise, encoder), against closed
forms and re-derivations: the valve's transition against scipy's matrix exponential and its
step response against the textbook formula, the load pressure behind the valve against
scipy, a fast valve against the static one; the delayed step response of the load
pressure, the applied current against the command m periods earlier, the noise against the
keyed draws, the encoder's grid; the fast loop against the adaptive path with all of them
on; and the bad input."""

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm as ea
from ehaarm import EhaarmError
from ehaarm._cli._main import main
from ehaarm._control._gains import bench_gains
from ehaarm._simulate import FastSolver, fast_signals

T = 0.005  # the bench's sample period


class Constant(ea.AbstractController):
    """A constant command [mA] on both joints: the valve's input alone."""

    u: jnp.ndarray = eqx.field(converter=jnp.asarray, default=(3.0, -2.0))
    ppc: ea.PPC = eqx.field(default_factory=ea.PPC)
    batch_last_safe = True

    def init_state(self, t0, q, qdot, p_L):
        return ()

    def __call__(self, t, q, qdot, p_L, state, demand):
        return ea.ControlOutput(u=self.u + 0.0 * q, state_dot=(), aux={})


def _bench(**plant_kw):
    sc = ea.get_scenario("bench-b")
    return sc, dataclasses.replace(sc.plant(), **plant_kw)


@pytest.mark.parametrize("zeta", [0.3, 1.0, 2.5])
def test_valve_transition_against_scipy_expm(zeta):
    from scipy.linalg import expm

    v = ea.Valve(hz=15.0, zeta=zeta)
    w = 2 * np.pi * 15.0
    a = np.array([[0.0, 1.0], [-(w**2), -2 * zeta * w]])
    for s in (0.0, 1e-7, 0.003, 0.05):
        got = np.array(v.transition(jnp.asarray(s))).reshape(2, 2)
        np.testing.assert_allclose(got, expm(a * s), rtol=1e-10, atol=1e-12)


def test_valve_transition_gradient_is_finite_and_matches_differences():
    """d Phi / d hz by jax.grad against a central difference, at s = 0 (every hold's first
    stage), near the series' switch and beyond it."""
    for s in (0.0, 1e-6, 0.004):

        def phi11(hz, s=s):
            return ea.Valve(hz=hz, zeta=0.6).transition(jnp.asarray(s))[0]

        g = float(jax.grad(phi11)(jnp.asarray(40.0)))
        fd = (float(phi11(40.0 + 1e-4)) - float(phi11(40.0 - 1e-4))) / 2e-4
        assert np.isfinite(g)
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-9)


def test_valve_step_response_is_the_second_order_formula():
    """From rest, a held 1 mA: u_v(t) = 1 - exp(-zeta w t)(cos w_d t + zeta / sqrt(1 - zeta^2)
    sin w_d t), at 15 Hz, zeta 0.4."""
    zeta, w = 0.4, 2 * np.pi * 15.0
    wd = w * np.sqrt(1 - zeta**2)
    ts = np.linspace(0.0, 0.3, 61)
    want = 1 - np.exp(-zeta * w * ts) * (
        np.cos(wd * ts) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * ts)
    )
    v = ea.Valve(hz=15.0, zeta=zeta)
    e0 = (jnp.asarray(-1.0), jnp.asarray(0.0))  # u_v - u = -1, at rest
    got = np.array([float(v.advance(jnp.asarray(1.0), e0, jnp.asarray(t))[1]) for t in ts])
    np.testing.assert_allclose(got, want, atol=1e-12)


def _valve_reference(plant, ctrl, ts):
    """p_L (T, 2) of the constant command ``ctrl.u`` through ``plant.valve`` and (2)-(3),
    by scipy's integration of the third-order linear system (valve, then load pressure)."""
    from scipy.integrate import solve_ivp

    act, zeta = plant.actuator, float(plant.valve.zeta)
    k, b0, w = float(act.K_sv * act.a0), float(act.b0), 2 * np.pi * float(plant.valve.hz)
    u = np.asarray(ctrl.u)

    def rhs(t, y):
        uv, uvd, p = y[:2], y[2:4], y[4:]
        return np.concatenate([uvd, w**2 * (u - uv) - 2 * zeta * w * uvd, k * uv - b0 * p])

    sol = solve_ivp(rhs, (0, ts[-1]), np.zeros(6), t_eval=ts, rtol=1e-11, atol=1e-9)
    return sol.y[4:].T


def test_load_pressure_behind_a_slow_valve_against_scipy():
    """A constant command through a 15 Hz valve: p_L of the sampled loops against scipy's
    integration of the third-order linear system (valve, then (2)-(3)), which does not see
    the arm."""
    zeta, hz = 0.5, 15.0
    sc, plant = _bench(valve=ea.Valve(hz=hz, zeta=zeta))
    ctrl = Constant()
    ts = np.arange(0, 0.2 + 1e-12, T)
    ref = _valve_reference(plant, ctrl, ts)
    r = ea.simulate(plant, ctrl, sc.demand(), sc.q0(), t1=0.2, sample_period=T, save_dt=T,
                    solver=ea.SolverOptions(rtol=1e-10, atol=1e-10))  # fmt: skip
    np.testing.assert_allclose(r.p_L, ref, rtol=1e-6, atol=1.0)
    rf, _ = fast_signals(plant, ctrl, sc.demand(), sc.q0(), jnp.inf, 0.2,
                         FastSolver(save_dt=T, dt=T / 24, dtype="float64"), sample_period=T)  # fmt: skip
    np.testing.assert_allclose(rf.p_L, ref, rtol=1e-6, atol=1.0)


def test_a_fast_valve_converges_to_the_static_one():
    """bench-b, TBC, 2 s: from rest on the demand the angles behind a 1 kHz valve stay
    within 0.05 deg of the static valve's over the whole run (0.011 deg); from the default
    start too after the first 0.5 s (in the saturated start-up off the stops the gap peaks
    at 0.17 deg, at 0.13 s); the gap falls as 1 / frequency (3 kHz: a third)."""
    sc = ea.get_scenario("bench-b")
    g = bench_gains("tbc")
    on_demand = np.degrees(np.asarray(sc.demand()(0.0))).tolist()
    for kw in ({"q0_deg": on_demand}, {}):
        ref = np.asarray(ea.run_scenario(sc, "tbc", gains=g, t1=2.0, **kw).rollout.q)
        gaps = []
        for hz in (1000.0, 3000.0):
            res = ea.run_scenario(sc, "tbc", gains=g, t1=2.0, valve_hz=hz, valve_zeta=0.7, **kw)
            gaps.append(np.degrees(np.abs(np.asarray(res.rollout.q) - ref)).max(axis=1))
        after = 0 if kw else 50  # (the default start: after its saturated start-up)
        assert gaps[0][after:].max() < 0.05, gaps[0][after:].max()
        assert 2.5 < gaps[0].max() / gaps[1].max() < 3.6
    assert res.meta["plant"]["valve"] == {"hz": 3000.0, "zeta": 0.7}


def test_continuous_load_pressure_behind_a_slow_valve_against_scipy():
    """Under continuous control the spool is a state of the solver: a constant command
    through a 15 Hz valve, p_L of the adaptive path and of the fast loop against scipy's
    integration of the third-order linear system (valve, then (2)-(3))."""
    t1 = 0.2
    sc = ea.get_scenario("sim-tbc")
    plant = dataclasses.replace(sc.plant(), valve=ea.Valve(hz=15.0, zeta=0.5))
    ctrl = Constant()
    ts = np.arange(0, t1 + 1e-12, 0.01)
    ref = _valve_reference(plant, ctrl, ts)
    with jax.enable_x64(True):
        r = ea.simulate(plant, ctrl, sc.demand(), sc.q0(), t1=t1, save_dt=0.01,
                        solver=ea.SolverOptions(rtol=1e-10, atol=1e-10))  # fmt: skip
    np.testing.assert_allclose(r.p_L, ref, rtol=1e-6, atol=1.0)
    rf, _ = fast_signals(plant, ctrl, sc.demand(), sc.q0(), jnp.inf, t1,
                         FastSolver(save_dt=0.01, dt=1 / 4800, dtype="float64"))  # fmt: skip
    np.testing.assert_allclose(rf.p_L, ref, rtol=1e-6, atol=1.0)


def test_continuous_fast_valve_converges_to_the_static_one():
    """sim-tbc's TBC under continuous control over 0.3 s: behind a 3 kHz and a 10 kHz valve
    the angles approach the static valve's as 1 / frequency; both runs reach t1."""
    spec = ea.RunSpec(scenario="sim-tbc", controller="tbc", t1=0.3)
    ref = np.asarray(ea.run_scenario(spec).rollout.q)
    gaps = []
    for hz in (3000.0, 10000.0):
        res = ea.run_scenario(dataclasses.replace(spec, valve_hz=hz))
        assert int(res.rollout.status) == 0
        gaps.append(np.degrees(np.abs(np.asarray(res.rollout.q) - ref)).max())
    assert gaps[0] < 0.05, gaps
    assert 2.5 < gaps[0] / gaps[1] < 4.5, gaps


@pytest.mark.parametrize("hz", [300.0, 1000.0])
def test_continuous_valve_in_the_pressure_loop_against_routh_hurwitz(hz):
    """The backstepping law closes its pressure error at C3 (z3' = -C3 z3 on its model);
    behind the valve's lag G(s) = omega^2 / (s^2 + 2 zeta omega s + omega^2) the pressure
    loop's characteristic polynomial is s^3 + 2 zeta omega s^2 + omega^2 s + C3 omega^2,
    stable (Routh-Hurwitz) only for 2 zeta omega > C3: above 2000 / (4 pi 0.7) = 227 Hz. The
    fast eigenvalues of the closed loop's Jacobian (jax.jacfwd of closed_loop_rhs, sim-tbc's
    TBC on the demand, both joints) are the polynomial's roots to 5 % (the arm's coupling
    moves them: near the boundary, at 200 Hz, it moves their real parts by 50 1/s, docs/model.md)."""
    from jax.flatten_util import ravel_pytree

    from ehaarm._registry import make_controller
    from ehaarm._simulate._rhs import closed_loop_rhs, plant_extras

    sc = ea.get_scenario("sim-tbc")
    ctrl, dem = make_controller("tbc"), sc.demand()
    plant = dataclasses.replace(sc.plant(), valve=ea.Valve(hz=hz, zeta=0.7))
    with jax.enable_x64(True):
        q0, z = dem(0.0), jnp.zeros(2)
        c0 = ctrl.init_state(0.0, q0, z, z)
        y = (q0, z, z, c0, plant_extras(plant, ctrl, dem, jnp.inf, q0, z, z, c0))
        flat, unravel = ravel_pytree(y)

        def f(v):
            return ravel_pytree(closed_loop_rhs(0.0, unravel(v), (plant, ctrl, dem, jnp.inf)))[0]

        ev = np.linalg.eigvals(np.asarray(jax.jacfwd(f)(flat)))
    w, c3 = 2 * np.pi * hz, float(np.asarray(ctrl.c3)[0])
    assert np.all(np.asarray(ctrl.c3) == 2000.0)
    want = np.roots([1.0, 2 * 0.7 * w, w * w, c3 * w * w])
    fast = ev[np.abs(ev) > 500.0]  # (with one more real mode of the law's near -1900)
    for root in want:  # each root, on both joints
        near = np.sort(np.abs(fast - root))
        assert near[1] < 0.05 * abs(root), (root, fast)
    assert fast.real.max() < 0


def test_continuous_valve_step_follows_its_frequency():
    """The fixed engine's default step halves until 2 pi hz dt <= 0.5, a coarser step given is
    refused with one that resolves it, and the adaptive budget grows with the valve."""
    from ehaarm._simulate import check_valve_step

    def step(hz, **kw):
        return ea.RunSpec(scenario="sim-tbc", valve_hz=hz, engine="fixed", **kw).step

    assert step(None) == 1 / 1200
    assert step(50.0) == 1 / 1200  # 2 pi 50 / 1200 = 0.26
    assert step(100.0) == 1 / 2400  # 0.52 at 1/1200
    assert step(300.0) == 1 / 4800
    assert step(300.0, supply_bar=50.0) == 1 / 4800  # (the cylinder's own step)
    assert ea.RunSpec(scenario="bench-b", valve_hz=300.0, engine="fixed").step == 1 / 1200
    with pytest.raises(EhaarmError, match=r"0\.01/13"):  # ceil(0.01 * 2 pi 100 / 0.5)
        check_valve_step(100.0, 1 / 1200)
    check_valve_step(100.0, 0.01 / 13)
    spec = ea.RunSpec(scenario="sim-tbc", valve_hz=100.0, t1=20.0)
    assert spec.step_budget == int(20 * 2 * np.pi * 100.0 * 20.0)
    cfg = ea.sweep.SweepConfig(scenario="sim-uncertain", controllers=("tbc",), samples=2,
                               vary=ea.sweep.VarySpec(("valve_hz",), (40.0,), (400.0,),
                                                      paper_sample0=False))  # fmt: skip
    assert cfg.solver.dt == 1 / 9600  # for the fastest valve: 2 pi 400 / 4800 = 0.52


def test_delayed_step_of_the_load_pressure_against_the_closed_form():
    """p_L' = K_sv a0 u - b0 p_L (2)-(3) does not see the arm, so with the command reaching
    the valve d = 10 ms late p_L = (K_sv a0 u / b0)(1 - exp(-b0 (t - d))) for t >= d and 0
    before, on the adaptive path and in the fast loop."""
    sc, plant = _bench(delay=0.01)
    ctrl = Constant()
    act = plant.actuator
    ts = np.arange(0, 0.2 + 1e-12, T)
    lag = np.clip(ts - 0.01, 0.0, None)
    want = (
        (float(act.K_sv * act.a0) / float(act.b0))
        * np.asarray(ctrl.u)[None, :]
        * (-np.expm1(-float(act.b0) * lag))[:, None]
    )
    r = ea.simulate(plant, ctrl, sc.demand(), sc.q0(), t1=0.2, sample_period=T, save_dt=T,
                    solver=ea.SolverOptions(rtol=1e-10, atol=1e-10))  # fmt: skip
    np.testing.assert_allclose(r.p_L, want, rtol=1e-6, atol=1.0)
    assert np.all(np.asarray(r.p_L)[:3] == 0.0)  # nothing reaches the valve before t = d
    np.testing.assert_allclose(r.u_applied[2:], np.broadcast_to(ctrl.u, (len(ts) - 2, 2)))
    rf, _ = fast_signals(plant, ctrl, sc.demand(), sc.q0(), jnp.inf, 0.2,
                         FastSolver(save_dt=T, dt=T / 24, dtype="float64"), sample_period=T)  # fmt: skip
    np.testing.assert_allclose(rf.p_L, want, rtol=1e-6, atol=1.0)


def test_applied_current_is_the_saturated_command_one_delay_earlier():
    """``ehaarm.run`` with --delay 0.01 on bench-b: every applied current in the trajectory
    file equals the saturated command saved 10 ms (one save step) earlier, 0 at t = 0."""
    sc = ea.get_scenario("bench-b")
    res = ea.run_scenario(sc, "tbc", gains=bench_gains("tbc"), t1=0.3, delay=0.01)
    tr = res.trajectory()
    np.testing.assert_array_equal(tr["u"][0], [0.0, 0.0])
    # (u_cmd is the law re-evaluated on the save grid: equal to rounding)
    np.testing.assert_allclose(
        tr["u"][1:], np.clip(tr["u_cmd"][:-1], -sc.umax, sc.umax), rtol=1e-12, atol=1e-12
    )
    assert res.meta["plant"]["delay_s"] == 0.01


def test_noise_is_the_keyed_draw_and_the_velocity_its_backward_difference():
    """q_m - q at sample k is sigma_q times the first two of normal(fold_in(key, k), (4,)),
    p_m - p_L sigma_p times the last two; qdot_m the backward difference of q_m; and the
    noise has the size asked for."""
    sig_q, sig_p = math.radians(0.05), 2e4
    key = jax.random.key_data(jax.random.PRNGKey(7))
    sc, plant = _bench(sensors=ea.Sensors(noise_q=sig_q, noise_p=sig_p, key=key))
    ctrl = ea.set_gains(ea.tbc(), bench_gains("tbc"))
    r = ea.simulate(plant, ctrl, sc.demand(), sc.q0(), t1=1.0, umax=sc.umax, sample_period=T,
                    save_dt=T)  # fmt: skip
    q_m, qdot_m, p_m = (np.asarray(a) for a in r.measured)
    n = np.stack(
        [
            np.asarray(jax.random.normal(jax.random.fold_in(jax.random.PRNGKey(7), k), (4,)))
            for k in range(len(r.ts))
        ]  # fmt: skip
    )
    np.testing.assert_allclose(q_m - np.asarray(r.q), sig_q * n[:, :2], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(p_m - np.asarray(r.p_L), sig_p * n[:, 2:], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(qdot_m[1:], np.diff(q_m, axis=0) / T, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(qdot_m[0], [0.0, 0.0])
    std = np.std(np.degrees(q_m - np.asarray(r.q)))
    assert 0.045 < std < 0.055  # 402 draws: the standard error of the std is 3.5 %
    # the signals are the law's on what it read: re-evaluated at the measurement
    s = ea.signals(r, plant, ctrl, sc.demand(), sc.umax)
    k = 40
    out = ctrl.sampled(T)(r.ts[k], *(a[k] for a in r.measured),
                          jax.tree_util.tree_map(lambda a: a[k], r.ctrl), sc.demand())  # fmt: skip
    np.testing.assert_allclose(s.u_cmd[k], out.u, rtol=1e-12)


def test_encoder_rounds_the_angle_to_its_counts():
    counts = 4096
    sc, plant = _bench(sensors=ea.Sensors(counts=counts))
    ctrl = ea.set_gains(ea.tbc(), bench_gains("tbc"))
    r = ea.simulate(plant, ctrl, sc.demand(), sc.q0(), t1=0.5, umax=sc.umax, sample_period=T,
                    save_dt=T)  # fmt: skip
    step = 2 * np.pi / counts
    q_m, q = np.asarray(r.measured[0]), np.asarray(r.q)
    np.testing.assert_allclose(q_m / step, np.round(q / step), atol=1e-9)
    assert np.max(np.abs(q_m - q)) <= step / 2 + 1e-12


@pytest.mark.slow  # two compilations of each loop with the options on
def test_fast_loop_agrees_with_adaptive_path_with_every_option():
    """Both sampled loops with a 60 Hz valve, a 10 ms delay, 0.02 deg and 0.1 bar of noise,
    a 2^16-count encoder, a 50 bar supply and 16 mm rods (the two chambers): the same
    readings, currents and states, within the integrators' errors."""
    sen = ea.Sensors(noise_q=math.radians(0.02), noise_p=1e4, counts=2**16,
                     key=jax.random.key_data(jax.random.PRNGKey(1)))  # fmt: skip
    sc, plant = _bench(sensors=sen, delay=0.01, valve=ea.Valve(hz=60.0, zeta=0.7),
                       hydraulics=ea.Hydraulics(supply=50e5, rod=0.016))  # fmt: skip
    ctrl = ea.set_gains(ea.tbc(), bench_gains("tbc"))
    t1 = 0.3
    r = ea.simulate(plant, ctrl, sc.demand(), sc.q0(), t1=t1, umax=sc.umax, sample_period=T,
                    save_dt=0.01, solver=ea.SolverOptions(rtol=1e-10, atol=1e-10))  # fmt: skip
    s = ea.signals(r, plant, ctrl, sc.demand(), sc.umax)
    rf, sf = fast_signals(plant, ctrl, sc.demand(), sc.q0(), sc.umax, t1,
                          FastSolver(save_dt=0.01, dt=T / 24, dtype="float64"), sample_period=T)  # fmt: skip
    assert int(r.status) == int(rf.status) == 0
    # (1.7e-4 deg at this step, 1.2e-5 at a quarter of it: the chambers' orifices switch
    # their roots where the valve's current crosses zero inside a hold)
    np.testing.assert_allclose(np.degrees(rf.q), np.degrees(r.q), atol=5e-4)
    # a reading may round to the neighbouring count where the states differ by 1e-9
    np.testing.assert_allclose(rf.measured[0], r.measured[0], atol=1.001 * 2 * np.pi / 2**16)
    # where both loops read the same counts, the law gives the same command (a count's
    # flip moves the backward-difference velocity by 0.02 rad/s: mA of command)
    same = np.all(np.abs(np.asarray(rf.measured[0]) - np.asarray(r.measured[0])) < 1e-9, axis=1)
    assert same.mean() > 0.9
    np.testing.assert_allclose(np.asarray(sf.u_cmd)[same], np.asarray(s.u_cmd)[same], atol=1e-3)
    np.testing.assert_allclose(sf.u[1:], s.u[1:], atol=1e-3)  # the delayed ones: 10 ms older


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--scenario", "sim-tbc", "--noise-deg", "0.1"], "need sampled control"),
        (["--scenario", "bench-b", "--delay", "0.003"], "multiple of the sample period"),
        (["--scenario", "bench-b", "--delay", "-1"], "--delay"),
        (["--scenario", "bench-b", "--encoder-counts", "0"], "--encoder-counts"),
        (["--scenario", "bench-b", "--noise-deg", "-0.1"], "--noise-deg"),
        (["--scenario", "bench-b", "--noise-bar", "nan"], "--noise-bar"),
        (["--scenario", "sim-tbc", "--valve-hz", "1e6"], "sampled control (--sample-period)"),
        (["--scenario", "bench-b", "--valve-hz", "0"], "--valve-hz"),
        (["--scenario", "bench-b", "--valve-hz", "100", "--valve-zeta", "-1"], "--valve-zeta"),
    ],
)
def test_bad_delay_and_sensor_options_exit_2(extra, needle, tmp_path, capsys):
    out = tmp_path / "t.npz"
    rc = main(["simulate", "--controller", "tbc", "--t1", "0.1", "--out", str(out), *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and len(err.splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--scenario", "sim-tbc", "--noise-bar", "0.1"], "need sampled control"),
        (["--scenario", "bench-b", "--encoder-counts", "-5"], "--encoder-counts"),
        (["--scenario", "bench-b-real", "--noise-deg", "inf"], "--noise-deg"),
        (["--scenario", "bench-b", "--encoder-counts", "0.5"], "whole number of counts"),
        (["--scenario", "bench-b-real", "--sensor-seed", "99999999999999999999"], "[0, 2^32)"),
        (["--scenario", "bench-b-real", "--sensor-seed", "-1"], "[0, 2^32)"),
        (["--scenario", "sim-uncertain", "--delay", "0.001"], "or --engine adaptive"),
        (
            [
                "--scenario",
                "sim-uncertain",
                "--delay",
                "0.0001",
                "--engine",
                "adaptive",
                "--fixed-dt",
                "0.001",
            ],
            "use --fixed-dt 5e-05 or less",
        ),
        (["--scenario", "sim-uncertain", "--delay", "30"], "not shorter than the run"),
    ],
)
def test_tune_checks_its_sensor_options(extra, needle, tmp_path, capsys):
    out = tmp_path / "g.json"
    rc = main(["tune", "--controller", "tbc", "--steps", "1", "--out", str(out), *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_library_checks_the_sensors():
    with pytest.raises(EhaarmError, match="standard deviation"):
        ea.Sensors(noise_q=-1.0)


class Sine(ea.AbstractController):
    """An open-loop command u = a sin(w t) [mA] on both joints."""

    a: float = 2.0
    w: float = 2 * math.pi * 5.0
    ppc: ea.PPC = eqx.field(default_factory=ea.PPC)
    batch_last_safe = True

    def init_state(self, t0, q, qdot, p_L):
        return ()

    def __call__(self, t, q, qdot, p_L, state, demand):
        return ea.ControlOutput(u=self.a * jnp.sin(self.w * t) + 0.0 * q, state_dot=(), aux={})


def _continuous(ctrl, delay, t1, save_dt=1e-3):
    sc = ea.get_scenario("sim-tbc")
    plant = dataclasses.replace(sc.plant(), delay=delay)
    with jax.enable_x64(True):
        r = ea.simulate(plant, ctrl, sc.demand(), sc.q0(), t1=t1, save_dt=save_dt, umax=20.0,
                        solver=ea.SolverOptions(rtol=1e-10, atol=1e-10))  # fmt: skip
    assert int(r.status) == 0
    return np.asarray(r.ts), np.asarray(r.u_applied)


def test_continuous_delay_follows_a_held_command_as_the_pade_closed_form():
    """Under continuous control the delay is e^(-sT) ~ (1 - sT/2) / (1 + sT/2): from rest
    the applied current starts at 0 and follows a held command u as u (1 - e^(-2t/T))."""
    T = 0.01
    ts, ua = _continuous(Constant(), T, 0.05)
    want = np.array([3.0, -2.0])[None] * (1 - np.exp(-2 * ts / T))[:, None]
    np.testing.assert_allclose(ua, want, atol=1e-7)


def test_continuous_delay_passes_a_sine_with_unit_gain_and_the_pade_phase():
    """A 5 Hz command through T = 20 ms: gain 1 and the phase lag 2 atan(wT/2) = 0.6088 rad
    (the exact delay's wT = 0.6283, 1.1 deg more): fitted by least squares after the start's transient
    (e^(-2t/T) < 1e-13 after 0.3 s)."""
    T, ctrl = 0.02, Sine()
    ts, ua = _continuous(ctrl, T, 0.6)
    m = ts >= 0.3
    basis = np.stack([np.sin(ctrl.w * ts[m]), np.cos(ctrl.w * ts[m])], axis=1)
    (c_sin, c_cos), *_ = np.linalg.lstsq(basis, ua[m, 0], rcond=None)
    np.testing.assert_allclose(math.hypot(c_sin, c_cos), ctrl.a, rtol=1e-6)
    lag = -math.atan2(c_cos, c_sin)
    np.testing.assert_allclose(lag, 2 * math.atan(ctrl.w * T / 2), atol=1e-6)
    assert abs(lag - ctrl.w * T) > 0.015  # the approximation's stated phase error


@pytest.mark.slow  # three integrators over 1 s: about a minute on 2 cores
def test_continuous_delay_closed_loop_on_three_integrators():
    """sim-uncertain, TBC at 20 mA with a 1 ms command delay (Padé): the adaptive solve, the
    sweep's fixed-step loop and the NumPy/SciPy reference (tests/reference.py's own Padé
    state) agree; and the delay changes the run."""
    from ehaarm._registry import make_controller

    from .loops import adaptive_metrics, three_integrators

    sc = ea.get_scenario("sim-uncertain")
    ctrl, dem, q0 = make_controller("tbc"), sc.demand(), sc.q0()
    plant = dataclasses.replace(sc.plant(), delay=0.001)
    t1, umax = 1.0, 20.0
    # (a fast step that resolves the Padé pole 2 / T = 2000 1/s well: delay = 4.8 dt, where
    # the elbow's u2_int is 5e-4 off the converged value; 1.2e-2 at 2.4 dt, 2.5e-3 at 3.6 dt)
    ref, m, (fast, status), (want, ref_status) = three_integrators(
        plant, ctrl, dem, q0, umax, t1, fast_dt=1 / 4800
    )
    m_free = adaptive_metrics(sc.plant(), ctrl, dem, q0, umax, t1)
    assert int(ref.status) == status == ref_status == 0
    assert np.max(np.abs(np.asarray(m.u2_int) / np.asarray(m_free.u2_int) - 1)) > 0.03
    np.testing.assert_allclose(np.asarray(fast.rms_e), np.asarray(m.rms_e), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(fast.u2_int), np.asarray(m.u2_int), rtol=5e-3)
    np.testing.assert_allclose(np.asarray(m.rms_e), want["rms_e"], atol=2e-3)
    np.testing.assert_allclose(np.asarray(m.u2_int), want["u2_int"], rtol=2e-3)


@pytest.mark.slow  # two sweeps and a replay: 1-2 min on 2 cores
def test_sweep_with_sensors_is_independent_of_chunking_and_replays_bitwise(tmp_path):
    """A bench-b sweep with noise, encoder, delay, valve and supply, the valve's frequency and
    the pressure noise varied over absolute ranges: the same numbers bitwise in chunks of 4
    and of 2; its samples' noise is their own (two samples' readings
    differ where their plants differ only in the key); a fixed-engine replay of a sample
    equals the sweep's metrics bitwise."""
    import ehaarm.sweep as sw
    from ehaarm._studies._robustness._replay import replay_sample

    vary = sw.VarySpec(names=("m1", "valve_hz", "noise_bar"), lo=(0.8, 40.0, 0.0),
                       hi=(1.2, 200.0, 0.2), paper_sample0=False)  # fmt: skip
    opts = dict(scenario="bench-b", controllers=("tbc",), samples=4, t1=0.3, block=2,
                gains="bench", delay=0.01, valve_hz=80.0, supply_bar=50.0, noise_deg=0.05,
                encoder_counts=8192.0, vary=vary)  # fmt: skip
    res = []
    for chunk in (4, 2):
        cfg = sw.SweepConfig(chunk=chunk, **opts)
        sw.run_sweep(cfg, tmp_path / f"c{chunk}", progress=False, log=lambda m: None)
        res.append(sw.load_results(tmp_path / f"c{chunk}", cfg)["tbc"])
    for k in res[0]:
        np.testing.assert_array_equal(res[0][k], res[1][k], err_msg=k)
    nominal = cfg.nominal_plant()
    k0, k1 = (np.asarray(nominal.sensors.for_sample(i).key) for i in (0, 1))
    assert not np.array_equal(k0, k1)
    rep = replay_sample(tmp_path / "c2", 1, "tbc", engine="fixed")
    assert rep.equal()


def test_absolute_ranges_set_the_option_and_are_checked():
    """valve_hz, valve_zeta, noise_deg, noise_bar, encoder_counts, supply_rise, rod_mm vary as
    values, not factors."""
    from ehaarm._studies._robustness._sampling import VarySpec, perturbed_plant

    base = dataclasses.replace(ea.Plant(), valve=ea.Valve(), sensors=ea.Sensors())
    p = perturbed_plant(("m1", "valve_hz", "noise_deg", "noise_bar"),
                        jnp.asarray([1.5, 42.0, 0.1, 0.3]), base)  # fmt: skip
    assert float(p.valve.hz) == 42.0 and float(p.valve.zeta) == 0.7
    np.testing.assert_allclose(float(p.sensors.noise_q), math.radians(0.1), rtol=1e-15)
    np.testing.assert_allclose(float(p.sensors.noise_p), 0.3e5, rtol=1e-15)
    np.testing.assert_allclose(float(p.arm.m1), 1.5 * float(base.arm.m1), rtol=1e-15)
    with pytest.raises(EhaarmError, match="absolute range"):
        VarySpec(names=("valve_hz",), lo=(0.0,), hi=(100.0,))
    with pytest.raises(EhaarmError, match="absolute range"):
        VarySpec(names=("noise_deg",), lo=(-0.1,), hi=(0.1,))
    with pytest.raises(EhaarmError, match="no valve model"):
        perturbed_plant(("valve_hz",), jnp.asarray([50.0]), ea.Plant())
    with pytest.raises(EhaarmError, match="no supply pressure"):
        perturbed_plant(("supply_rise",), jnp.asarray([2.0]), ea.Plant())
    hyd = dataclasses.replace(ea.Plant(), hydraulics=ea.Hydraulics(supply=50e5))
    p = perturbed_plant(("supply_rise",), jnp.asarray([2.5]), hyd)
    assert float(p.hydraulics.rise) == 2.5 and float(p.hydraulics.supply) == 50e5
    # the encoder's counts: whole ones; the chambers' rod: mm into m
    p = perturbed_plant(("encoder_counts",), jnp.asarray([4095.6]), base)
    assert float(p.sensors.counts) == 4096.0
    with pytest.raises(EhaarmError, match="LO must be >= 1"):
        VarySpec(names=("encoder_counts",), lo=(0.5,), hi=(100.0,))
    rod = dataclasses.replace(ea.Plant(), hydraulics=ea.Hydraulics(supply=50e5, rod=0.01))
    p = perturbed_plant(("rod_mm",), jnp.asarray([14.0]), rod)
    np.testing.assert_allclose(float(p.hydraulics.rod), 0.014, rtol=1e-15)
    with pytest.raises(EhaarmError, match="no chambers"):
        perturbed_plant(("rod_mm",), jnp.asarray([14.0]), hyd)


def test_real_bench_scenarios_carry_their_options_and_yield_to_given_ones():
    from ehaarm._studies._tuning import make_problem

    sc = ea.get_scenario("bench-b-real")
    p = sc.plant()
    assert float(p.hydraulics.supply) == 50e5 and float(p.valve.hz) == 100.0
    assert p.delay == T and float(p.sensors.counts) == 10000.0
    assert float(p.sensors.noise_p) == pytest.approx(0.1e5)
    q = sc.plant(delay=0.0, valve=ea.Valve(hz=300.0))  # given options replace the scenario's
    assert q.delay == 0.0 and float(q.valve.hz) == 300.0
    base = ea.get_scenario("bench-b").plant()
    assert base.valve is None and base.sensors is None and base.delay == 0.0
    problem = make_problem(sc)  # the tuner takes the scenario's sensors
    assert float(problem.plant.sensors.counts) == 10000.0


@pytest.mark.slow  # four tuner programs, about 30 s
def test_tuner_keys_each_plants_noise_by_the_plant():
    """A tuning plant's noise follows the plant (its factors), not its place in a batch:
    the same plant in two batches of different sizes and orders reads the same noise, and
    two plants read different noise; the keys are the factors' float32 bits folded in."""
    from ehaarm._studies._tuning import draw_plants, make_problem

    problem = make_problem(ea.get_scenario("bench-b-real"), t1=0.1)
    f = jnp.asarray(draw_plants(3, 3, problem.perturb))
    ctrl = ea.tbc()

    def noise(factors):  # the pressure noise the law read: p_m - p_L at the saved instants
        def one(x):
            r = problem.rollout(ctrl, x)[1]
            return r.measured[2] - r.p_L

        return np.asarray(jax.vmap(one)(factors))

    a, b = noise(f), noise(f[::-1])  # (one batch size: one compilation)
    np.testing.assert_array_equal(a[2], b[0])
    np.testing.assert_array_equal(a[0], b[2])
    assert np.std(a[0]) > 0.05e5 and not np.allclose(a[0], a[1], atol=0.01e5)
    # the key, re-derived: fold_in of each factor's float32 bits, in order
    s = problem.plant.sensors
    key = jax.random.wrap_key_data(s.key)
    for x in np.asarray(f[0], dtype=np.float32).view(np.uint32):
        key = jax.random.fold_in(key, int(x))
    np.testing.assert_array_equal(
        np.asarray(s.for_plant(f[0]).key), np.asarray(jax.random.key_data(key))
    )


def test_ablation_switches_each_effect_off_and_none_is_the_paper_bench():
    real = ea.get_scenario("bench-b-real")
    var = real.ablation()
    assert list(var) == [
        "without supply pressure",
        "without asymmetric cylinder",
        "without valve dynamics",
        "without command delay",
        "without sensors",
        "none",
    ]
    p = var["without valve dynamics"].plant()
    assert p.valve is None and p.delay == T and float(p.hydraulics.supply) == 50e5
    assert var["without command delay"].plant().delay == 0.0
    assert var["without sensors"].plant().sensors is None
    assert var["without supply pressure"].plant().hydraulics is None  # (and so no chambers)
    hyd = var["without asymmetric cylinder"].plant().hydraulics
    assert hyd.rod is None and float(hyd.supply) == 50e5
    assert float(real.plant().hydraulics.rod) == 0.016
    # with every effect off the plant is the paper's bench plant, leaf for leaf
    none, paper = var["none"].plant(), ea.get_scenario("bench-b").plant()
    assert jax.tree.structure(none) == jax.tree.structure(paper)
    for a, b in zip(jax.tree.leaves(none), jax.tree.leaves(paper)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert ea.get_scenario("bench-b").ablation() == {}


def test_tune_keys_the_scenarios_sensors_with_the_sensor_seed():
    """ehaarm tune --scenario bench-b-real --sensor-seed 5: the real bench's sensors, keyed
    by PRNGKey(5) (each plant then folds in its own factors), recorded in the settings."""
    import argparse

    from ehaarm._cli._tune import add_parser, setup

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    args = parser.parse_args(
        ["tune", "--scenario", "bench-b-real", "--controller", "tbc", "--sensor-seed", "5",
         "--out", "g.json"]
    )  # fmt: skip
    _, problem, _, settings, *_ = setup(args)
    want = jax.random.key_data(jax.random.PRNGKey(5))
    np.testing.assert_array_equal(np.asarray(problem.plant.sensors.key), np.asarray(want))
    assert settings["sensors"]["sensor_seed"] == 5
    assert settings["sensors"]["encoder_counts"] == 10000.0


@pytest.mark.slow  # four sampled-loop programs, about 30 s
def test_a_varied_delay_selects_its_command_from_a_longer_buffer():
    """Plant(delay=0.02, delay_varied=0.01): the buffer holds four periods, the applied
    current is the command two periods old; the sampled loop gives the run of delay=0.01
    (to rounding: another program), and 0 and the full buffer give delay=0 and 0.02. (The
    fast loop's varied delay: test_sweep_varies_the_delay_and_agrees_with_the_adaptive_path.)"""
    sc = ea.get_scenario("bench-b")
    ctrl = ea.set_gains(ea.tbc(), bench_gains("tbc"))
    args = (ctrl, sc.demand(), sc.q0())

    def runs(plant):
        a = ea.simulate(plant, *args, t1=0.2, umax=sc.umax, sample_period=T, save_dt=T)
        u = None if a.u_applied is None else np.asarray(a.u_applied)  # None without a delay
        return np.asarray(a.q), u

    for varied, fixed in ((0.01, 0.01), (0.0, 0.0), (0.02, 0.02)):
        got = runs(dataclasses.replace(sc.plant(), delay=0.02, delay_varied=jnp.asarray(varied)))
        want = runs(dataclasses.replace(sc.plant(), delay=fixed))
        for g, w in zip(got, want):
            if w is not None:
                np.testing.assert_allclose(g, w, rtol=1e-10, atol=1e-10)
    with pytest.raises(EhaarmError, match="varied delay must lie"):
        dataclasses.replace(sc.plant(), delay=0.01, delay_varied=jnp.asarray(0.02))


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--scenario", "sim-uncertain", "--vary", "delay=0:0.01"], "needs delay >= 2 dt"),
        (["--scenario", "sim-uncertain", "--delay", "0.001"], "use --dt 0.01/20 or a longer"),
        (["--scenario", "sim-uncertain", "--vary", "delay=0:0.01"], "raise it to 0.001667 s"),
        (["--scenario", "sim-uncertain", "--delay", "1", "--t1", "0.5"], "not shorter than the run"),
        (["--scenario", "bench-b", "--vary", "delay=0:1", "--t1", "0.5"], "--vary delay's HI"),
        (["--scenario", "bench-b", "--vary", "delay", "--radius", "0.1"], "absolute ranges"),
        (["--scenario", "bench-b", "--delay", "0.005", "--vary", "delay=0:0.01"], "leave out --delay"),
        (["--scenario", "bench-b", "--vary", "delay=-0.01:0.01"], "absolute range"),
    ],
)  # fmt: skip
def test_bad_delay_ranges_exit_2(extra, needle, tmp_path, capsys):
    out = tmp_path / "sw"
    rc = main(["sweep", "--samples", "4", "--controller", "tbc", "--out", str(out), *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and len(err.splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.slow  # a sweep and adaptive replays: about a minute on 2 cores
def test_sweep_varies_the_delay_and_agrees_with_the_adaptive_path(tmp_path):
    """--vary delay=0:0.02 on bench-b: each sample gets its delay in whole periods of one
    four-period buffer; the adaptive replay of each sample agrees with the fast loop."""
    import ehaarm.sweep as sw

    vary = sw.VarySpec(names=("m1", "delay"), lo=(0.8, 0.0), hi=(1.2, 0.02), paper_sample0=False)
    cfg = sw.SweepConfig(scenario="bench-b", controllers=("tbc",), samples=3, t1=0.5, block=3,
                         chunk=3, vary=vary, gains="bench")  # fmt: skip
    assert cfg.nominal_plant().delay == pytest.approx(0.02)
    from .loops import sweep_and_replays

    reps = sweep_and_replays(cfg, tmp_path / "sw")
    assert len({round(rep.factors["delay"] / T) for rep in reps}) >= 2


def test_a_sensor_option_replaces_only_its_part_of_a_real_scenarios_sensors(tmp_path, capsys):
    """simulate --scenario bench-a-real --noise-deg 0.01: the angle noise is the option's, the
    pressure noise and the encoder stay the scenario's."""
    out = tmp_path / "t.npz"
    argv = ["simulate", "--scenario", "bench-a-real", "--controller", "tbc", "--t1", "0.05"]
    assert main([*argv, "--noise-deg", "0.01", "--out", str(out)]) == 0
    _, meta = ea.load_trajectory(out)
    sen = meta["plant"]["sensors"]
    assert sen["noise_q_rad"] == pytest.approx(math.radians(0.01))
    assert sen["noise_p_Pa"] == pytest.approx(0.1e5) and sen["counts_per_rev"] == 10000.0
    capsys.readouterr()


def test_sweep_delay_0_removes_a_real_scenarios_delay():
    import ehaarm.sweep as sw

    own = sw.SweepConfig(scenario="bench-b-real", controllers=("tbc",), samples=2)
    off = sw.SweepConfig(scenario="bench-b-real", controllers=("tbc",), samples=2, delay=0.0)
    assert own.nominal_plant().delay == T and off.nominal_plant().delay == 0.0
    assert "delay_s" not in own.to_dict() and off.to_dict()["delay_s"] == 0.0


def test_a_sweeps_sensor_option_replaces_only_its_part():
    import ehaarm.sweep as sw

    cfg = sw.SweepConfig(scenario="bench-b-real", controllers=("tbc",), samples=2, noise_deg=0.01)
    sen = cfg.nominal_plant().sensors
    assert float(sen.noise_q) == pytest.approx(math.radians(0.01))
    assert float(sen.noise_p) == pytest.approx(0.1e5) and float(sen.counts) == 10000.0
    plain = sw.SweepConfig(scenario="bench-b", controllers=("tbc",), samples=2, noise_bar=0.2)
    sen = plain.nominal_plant().sensors
    assert float(sen.noise_q) == 0.0 and float(sen.counts) == math.inf


def test_the_papers_case_has_no_absolute_range_options():
    """Sample 0 is the paper's case only where every varied parameter has the paper's value:
    the library refuses it with options varied over absolute ranges."""
    from ehaarm._studies._robustness._sampling import VarySpec

    with pytest.raises(EhaarmError, match="the paper's case"):
        VarySpec(names=("m1", "delay"), lo=(0.8, 0.0), hi=(1.2, 0.01))
    assert not VarySpec(names=("delay",), lo=(0.0,), hi=(0.01,), paper_sample0=False).paper_sample0


def test_simulate_refuses_a_delay_as_long_as_the_run(tmp_path, capsys):
    out = tmp_path / "r.npz"
    argv = ["simulate", "--scenario", "sim-tbc", "--controller", "pid", "--t1", "0.5"]
    assert main([*argv, "--delay", "0.5", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "not shorter than the run" in err and len(err.splitlines()) == 1 and not out.exists()


def test_a_tuner_whose_rollouts_all_failed_reports_no_cost():
    """The objective of a batch whose rollouts all failed is inf (no cost to report), not 0."""
    from ehaarm._studies._tuning._loss import reduce_costs as _reduce

    parts = {k: jnp.asarray([1.0, 2.0]) for k in ("total", "error", "min_margin")}
    out, _ = _reduce(parts, jnp.asarray([False, False]))
    assert float(out["total"]) == math.inf and float(out["error"]) == math.inf
    assert int(out["failed"]) == 2
    out, _ = _reduce(parts, jnp.asarray([True, False]))
    assert float(out["total"]) == 1.0
