"""One compiled program for the runs of a controller and control mode: the plant with its end stops
and, under sampled control, every valve, sensor and delay option present, those a run lacks
switched off by their values (superset_plant), simulates what the plant without them does, and
a new value of any option reuses the program."""

import contextlib
import dataclasses
import logging

import equinox as eqx
import jax
import numpy as np
import pytest

import ehaarm
from ehaarm import Hydraulics, Sensors, Valve
from ehaarm._simulate import SCENARIOS, simulate
from ehaarm._simulate._link import DELAY_LINE_PERIODS, superset_plant
from ehaarm._units import BAR, DEG

T1 = 1.0


@eqx.filter_jit
def _rollout(plant, ctrl, demand, q0, period):
    return simulate(plant, ctrl, demand, q0, t1=T1, umax=20.0, sample_period=period)


def _compare(plant):
    sc = SCENARIOS["bench-b"]
    ctrl = ehaarm.make_controller("pid")
    args = (ctrl, sc.demand(), sc.q0(), sc.sample_period)
    own = _rollout(plant, *args)
    sup = _rollout(superset_plant(plant, sc.sample_period), *args)
    assert int(own.status) == int(sup.status) == 0
    for name in ("q", "qdot", "p_L"):
        a, b = np.asarray(getattr(own, name)), np.asarray(getattr(sup, name))
        scale = np.abs(a).max()
        assert np.abs(a - b).max() <= 1e-9 * scale, name


def test_superset_of_the_paper_plant_is_the_paper_plant():
    """Static valve (hz = inf), true state (sensors off), no delay on the delay line, the
    paper's load pressure (supply = inf): the same rollout as the plant without any of them."""
    _compare(SCENARIOS["bench-b"].plant())


def test_superset_of_the_chambers_plant_without_link_options():
    """bench-b-real's chambers without its valve, sensors and delay: the switched-off options
    give the rollout of the plant that lacks them."""
    real = SCENARIOS["bench-b-real"].plant()
    _compare(dataclasses.replace(real, valve=None, sensors=None, delay=0.0))


def test_superset_of_the_plant_without_stops():
    """bench-b without end stops, in the superset (stops that no joint reaches): the rollout
    of the plant that has none."""
    _compare(dataclasses.replace(SCENARIOS["bench-b"].plant(), stops=None))


def test_superset_keeps_the_options_a_plant_has():
    real = SCENARIOS["bench-b-real"].plant()
    sup = superset_plant(real, 0.005)
    assert sup.valve is real.valve and sup.sensors is real.sensors
    assert sup.hydraulics is real.hydraulics
    assert sup.delay == pytest.approx(DELAY_LINE_PERIODS * 0.005)
    assert float(sup.delay_varied) == pytest.approx(0.005)


def test_switched_off_options_compute_their_absence():
    """Each switch alone, against a hand computation: the static valve passes the held
    current; sensors that are off give the true state; supply = inf is the paper's
    load-pressure model (2), K_sv a0 u - b0 p_L, bit for bit, on a moving joint."""
    from ehaarm._simulate._link import read_sensors

    v = Valve(hz=np.inf)
    u = jax.numpy.asarray([3.0, -7.0])
    e, u_v = v.advance(u, (jax.numpy.asarray([1.0, 2.0]),) * 2, 1e-3)
    assert np.array_equal(np.asarray(u_v), np.asarray(u))
    assert np.array_equal(np.asarray(e[0]), [0.0, 0.0])
    plant = dataclasses.replace(ehaarm.Plant(), sensors=Sensors(noise_q=0.01, counts=100.0, on=0.0))
    q, qd, p = (jax.numpy.asarray(x) for x in ([0.3, 0.4], [1.0, -1.0], [2e5, -3e5]))
    seen = read_sensors(plant, 3, 0.005, q, qd, p, q - 0.01)
    for a, b in zip(seen, (q, qd, p)):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    p_L = jax.numpy.asarray([4e6, -4e6])
    paper = ehaarm.vector_field(ehaarm.Plant(), q, qd, p_L, u)[2]
    off = ehaarm.vector_field(ehaarm.Plant(hydraulics=Hydraulics(supply=np.inf)), q, qd, p_L, u)
    act = ehaarm.ActuatorParams()
    by_hand = act.K_sv * act.a0 * np.asarray(u) - act.b0 * np.asarray(p_L)
    assert np.array_equal(np.asarray(off[2]), np.asarray(paper))
    np.testing.assert_allclose(np.asarray(paper), by_hand, rtol=1e-15)
    with pytest.raises(ehaarm.EhaarmError, match="finite supply"):
        Hydraulics(supply=np.inf, rod=0.016)
    with pytest.raises(ehaarm.EhaarmError, match="0 or 1"):
        Sensors(on=0.5)


class _Compiles(logging.Handler):
    def __init__(self):
        super().__init__()
        self.names = []

    def emit(self, record):
        msg = record.getMessage()
        if msg.startswith("Compiling ") or "Finished XLA compilation" in msg:
            self.names.append(msg.split()[1])


@contextlib.contextmanager
def _compiles():
    """The names of the programs compiled inside the block, from JAX's compile log."""
    handler = _Compiles()
    logger = logging.getLogger("jax")
    old = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    try:
        with jax.log_compiles():
            yield handler.names
    finally:
        logger.removeHandler(handler)
        logger.setLevel(old)


def test_new_option_values_reuse_the_program():
    """A second run with another supply, delay, valve bandwidth, sensor noise, gains or
    pressure reading, or without end stops, compiles nothing (JAX's compile log): the values are data of one program."""
    sc = SCENARIOS["bench-b-real"]
    base = {"t1": 0.05, "save_dt": 0.005}
    runs = [
        {},
        {"supply_bar": 80.0, "rod_mm": 16.0},
        {"delay": 0.010},
        {"delay": 0.0},
        {"valve_hz": 40.0, "valve_zeta": 0.9},
        {"noise_deg": 0.02, "noise_bar": 0.5, "encoder_counts": 4096.0},
        {"gains": {"kp": [1.5, 1.0]}},
        {"pressure_reading": "difference"},
        {"end_stops": False},
    ]
    ehaarm.run_scenario(sc, "pid", **base)  # the program, compiled (or read from the cache) once
    with _compiles() as names:
        results = [ehaarm.run_scenario(sc, "pid", **base, **kw) for kw in runs]
    assert [n for n in names if "run_jit" in n] == []
    assert all(r.compile_s == 0.0 for r in results)
    # the values did reach the program: each run differs from the first
    # (what the law read, angle and pressure: the current saturates over this short run)
    seen = [
        np.concatenate(
            [r.rollout.p_L / BAR, r.rollout.measured[0] / DEG, r.rollout.measured[2] / BAR]
        )
        for r in results
    ]
    for i, other in enumerate(seen[1:], 1):
        assert np.abs(other - seen[0]).max() > 1e-3, runs[i]  # [bar], [deg]


def test_switched_off_stops_push_nothing():
    """Stops at -inf and +inf: zero contact torque, and a zero derivative, on joints far
    outside the ranges and moving fast, where the real stops push with kN m; the plant's
    vector field is that of the plant without stops, bit for bit."""
    from ehaarm._model import contact_torque, switched_off_stops

    off = switched_off_stops()
    free = dataclasses.replace(ehaarm.Plant(), stops=None)
    p_L, u = jax.numpy.asarray([4e6, -4e6]), jax.numpy.asarray([3.0, -7.0])
    points = [([-1.0, 3.0], [50.0, -50.0]), ([0.1, 2.9], [-3.0, 7.0]), ([1.0, 1.5], [0.0, 0.0])]
    for i, (q, qdot) in enumerate(points):  # [rad], [rad/s]
        q, qdot = jax.numpy.asarray(q), jax.numpy.asarray(qdot)
        if i < 2:  # these points are past the real stops, which push with kN m there
            assert np.abs(np.asarray(contact_torque(ehaarm.EndStops(), q, qdot))).min() > 1e3
        tau, dtau = jax.jvp(
            lambda a, b: contact_torque(off, a, b), (q, qdot), (jax.numpy.ones_like(q),) * 2
        )
        assert np.array_equal(np.abs(np.asarray(tau)), [0.0, 0.0])
        assert np.array_equal(np.abs(np.asarray(dtau)), [0.0, 0.0])
        a = ehaarm.vector_field(free, q, qdot, p_L, u)
        b = ehaarm.vector_field(dataclasses.replace(free, stops=off), q, qdot, p_L, u)
        for x, y in zip(a, b):
            assert np.array_equal(np.asarray(x), np.asarray(y))


def test_simulate_signals_and_metrics_compile_one_program_each_outside_jit():
    """Called outside jit (as a user in a notebook would), each of simulate, signals and
    metrics compiles one program, not one per operation."""
    sc = SCENARIOS["sim-pid"]
    plant, ctrl, demand = sc.plant(), ehaarm.make_controller("pid"), sc.demand()
    with _compiles() as names:
        # (a horizon of its own: no other test has compiled these shapes)
        roll = ehaarm.simulate(plant, ctrl, demand, sc.q0(), t1=0.07, umax=20.0)
        sig = ehaarm.signals(roll, plant, ctrl, demand, 20.0)
        m = ehaarm.metrics(roll, sig, 20.0, steady_from=0.03)
    assert roll.q.shape == (8, 2) and np.isfinite(float(m.rms_e[0]))
    programs = [n for n in names if n.startswith("jit(_")]
    assert sorted(set(programs)) == ["jit(_metrics)", "jit(_signals)", "jit(_simulate)"]
    assert len(set(names)) <= 8, sorted(set(names))


def test_sample_factors_compiles_one_program_for_many_batch_lengths():
    """The sweep's, the tuner's and the falsifier's draws: batches of 17 to 32 samples share
    one program (and give each index the factors it has in any batch)."""
    from ehaarm.sweep import VarySpec, sample_factors

    spec = VarySpec(("m1", "m2", "mf", "I1", "I2", "L1", "L2"), (0.5,) * 7, (1.5,) * 7)
    sample_factors(spec, 3, np.arange(5))  # (the key's programs, compiled once per process)
    with _compiles() as names:
        draws = [sample_factors(spec, 3, np.arange(40, 40 + n)) for n in (17, 20, 25, 32)]
    programs = [n for n in names if n != "XLA"]  # (the log names each program twice)
    assert programs in ([], ["jit(_sample_bits)"]), programs
    for d in draws:
        np.testing.assert_array_equal(d, draws[-1][: len(d)])
    assert np.all((draws[-1] >= 0.5) & (draws[-1] <= 1.5)) and draws[-1].shape == (32, 7)


def test_the_continuous_law_is_traced_once_per_kind_of_argument(monkeypatch):
    """diffrax traces the closed loop's vector field several times in one solve, for its
    shapes and for its steps (five times here, sim-tbc's TBC); as a jitted function of its
    arguments the law in it is traced once for arguments of one kind (all abstract here)."""
    tbc = ehaarm.tbc()
    calls = []
    law = type(tbc).__call__

    def counting(self, *a, **kw):
        calls.append(1)
        return law(self, *a, **kw)

    monkeypatch.setattr(type(tbc), "__call__", counting)
    jax.clear_caches()  # (traces of the same vector field in this process are reused)
    sc = SCENARIOS["sim-tbc"]
    shapes = jax.eval_shape(
        lambda: simulate(sc.plant(), tbc, sc.demand(), sc.q0(), t1=0.03, umax=20.0)
    )
    assert shapes.q.shape == (4, 2)
    assert len(calls) == 1
