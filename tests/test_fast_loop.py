"""The sweep's fixed-step closed loop, ``ehaarm.sweep.fast_rollout`` (float64, the default
method and step), against the independent NumPy closed loop of ``tests/reference.py``
integrated by SciPy at tight tolerances, for PID, TBC and ANNC (the shipped W(0)): the
metrics of 1 s runs on two perturbed plants (runs that rest on an end stop among them), and
the stop of a run whose error meets the envelope.

Tolerances. Both sides integrate the same closed loop; what separates them is the fixed
step's error. It was measured against the reference on these runs (float64, ck45 at the
default dt = 1/1200 s): worst over the two plants

    metric            PID       TBC       ANNC
    rms_e [deg]       9.6e-5    2.8e-3    3.0e-4
    peak_u_cmd [mA]   2.7e-3    2.0       3e-12 (its peak is at t = 0)
    u2_int [mA^2 s]   2.8e-3    0.76      8.9e-4
    min_margin [-]    1.5e-6    1.7e-6    5.1e-6

and it is the step's: at dt / 4 each fell by a factor of 20 to 260 (the order drops below 4
at the saturation's and the contacts' kinks). The reference's own error is far below
(RK45 at rtol 1e-7 against DOP853 at 1e-10: at most 2e-6 deg, 8e-5 mA, 4e-5 mA^2 s, 1e-8).
The tolerances below are about 3 times the step's error. They are tight enough that a
loop that was wrong fails: made wrong on purpose in the reference, a 5 % change of any one
gain (PID kp, ki, kd; TBC C1, C2, C3, the nominal m2; ANNC C2, W(0)), no friction in the
TBC's model, a Gamma 1.2 times too large, no leakage, a doubled accel_tau, or alpha2dot
without its Wdot term each broke at least one of them. The saved times in contact and
saturated are counts on the 10 ms grid: they may differ by one saved time.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm as ea
import ehaarm.sweep as sw

from .reference import ENVELOPE, OK, numpy_loop_for, reference_metrics, scipy_rollout

SC = ea.get_scenario("sim-uncertain")  # the sweep's default scenario, 20 mA
T1 = 1.0
SAVE_DT = 0.01
# a perturbed sample and the paper's IV-C case (sample 0 of the default VarySpec)
FACTORS = np.concatenate(
    [
        sw.sample_factors(sw.VarySpec(paper_sample0=False), 3, [1]),
        sw.sample_factors(sw.VarySpec(), 0, [0]),
    ]
)
REF = dict(rtol=1e-7, atol=1e-9)  # SciPy RK45, on the state with p_L in MPa
CONTROLLERS = {"pid": ea.PID, "tbc": ea.tbc, "annc": ea.load_annc}
TOL = {
    "pid": dict(rms_e=3e-4, peak_u_cmd=1e-2, u2_int=1e-2, min_margin=5e-6),
    "tbc": dict(rms_e=1e-2, peak_u_cmd=6.0, u2_int=2.5, min_margin=5e-6),
    # the ANNC's peak command: 3.5e-4 mA apart on the sampled bench-a case with its shipped
    # bench set (C1 up to 50 amplifies the step's error), within 1e-6 on the continuous ones
    "annc": dict(rms_e=1e-3, peak_u_cmd=1e-3, u2_int=3e-3, min_margin=1.5e-5),
}
ONE_SAVE = SAVE_DT * (1 + 1e-9)


def _solver():
    solver = sw.FastSolver(dtype="float64")
    # the tolerances are measured at these settings
    assert (solver.method, solver.dt, solver.save_dt) == ("ck45", 1 / 1200, SAVE_DT)
    return solver


def _fast(ctrl, factors, umax, t1):
    """fast_rollout on the plants of factors (rows) at the saturations umax, vmapped."""
    solver = _solver()

    def one(f, u):
        plant = sw.perturbed_plant(sw.DEFAULT_VARY, f)
        return sw.fast_rollout(plant, ctrl, SC.demand(), SC.q0(), u, t1, solver)

    with jax.enable_x64(True):
        f, u = jnp.asarray(factors, jnp.float64), jnp.asarray(umax, jnp.float64)
        m, status, t_stop = jax.device_get(jax.jit(jax.vmap(one))(f, u))
    return m, np.asarray(status), np.asarray(t_stop)


def _reference(ctrl, f, umax, t1):
    plant = sw.perturbed_plant(sw.DEFAULT_VARY, np.asarray(f))
    loop, y0 = numpy_loop_for(ctrl, plant, SC.demand(), SC.q0(), umax)
    roll = scipy_rollout(loop, y0, t1, SAVE_DT, **REF)
    return roll, reference_metrics(loop, roll)


def _compare(name, m, i, ref, n_valid):
    def fast(k):
        return np.asarray(getattr(m, k))[i]

    for k, tol in TOL[name].items():
        np.testing.assert_allclose(fast(k), ref[k], rtol=0, atol=tol, err_msg=f"{name} {k}")
    np.testing.assert_allclose(fast("peak_u"), ref["peak_u"], rtol=1e-12, err_msg="peak_u")
    np.testing.assert_allclose(fast("t_contact"), ref["t_contact"], rtol=0, atol=ONE_SAVE)
    assert abs(fast("sat_frac") - ref["sat_frac"]) <= 1.001 / n_valid
    assert bool(fast("envelope_held")) == ref["envelope_held"]


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_fast_loop_matches_the_numpy_reference(name):
    ctrl = CONTROLLERS[name]()
    umax = np.full(len(FACTORS), SC.umax)
    m, status, t_stop = _fast(ctrl, FACTORS, umax, T1)
    for i, f in enumerate(FACTORS):
        roll, ref = _reference(ctrl, f, SC.umax, T1)
        assert roll.status == OK and status[i] == OK
        assert t_stop[i] == T1
        _compare(name, m, i, ref, roll.ts.shape[0])
        # the runs are not trivial: tens of degrees of error as the arm leaves its stops,
        # with saturated currents
        assert np.all(ref["rms_e"] > 5.0) and ref["sat_frac"] > 0
        if name == "tbc":  # each rests on a stop for a while (the elbow, then the shoulder)
            assert np.max(ref["t_contact"]) > 0.1


def test_fast_loop_stops_where_the_numpy_reference_meets_the_envelope():
    """At 0.5 mA the TBC rests on its stops on the IV-C plant until the shrinking envelope
    closes on it near t = 1.365 s: the fast loop stops (ENVELOPE) in the step in which the
    reference's event lies (its t_stop is the start of the step whose stage states first
    leave), with the same metrics up to there."""
    ctrl, umax, t1 = ea.tbc(), 0.5, 1.5
    m, status, t_stop = _fast(ctrl, FACTORS[1:], [umax], t1)
    roll, ref = _reference(ctrl, FACTORS[1], umax, t1)
    assert roll.status == ENVELOPE and status[0] == ENVELOPE
    dt = _solver().dt
    assert t_stop[0] - 0.5 * dt <= roll.t_stop <= t_stop[0] + 1.5 * dt
    assert 1.3 < roll.t_stop < 1.4
    _compare("tbc", m, 0, ref, int(roll.valid.sum()))
    assert np.all(ref["t_contact"] > 0.1)  # on the stops, both joints


# ----------------------------------------------------------------------------- sampled control
@pytest.mark.parametrize(
    "scenario,name",
    [
        pytest.param("bench-b", "tbc", marks=pytest.mark.slow),
        pytest.param("bench-b", "pid", marks=pytest.mark.slow),
        ("bench-a", "annc"),  # the one with the most controller state: in the default suite
    ],
)
def test_sampled_fast_loop_matches_the_adaptive_sampled_path(scenario, name):
    """The zero-order hold in the fast loop (law at t = kT, current held for T, controller
    state by forward Euler) against ``simulate(..., sample_period=T)`` on diffrax, the bench
    scenarios with the shipped bench gains, 1.5 s from the stops on a perturbed plant,
    within the same tolerances as the continuous loop (the fixed step's error: at dt / 4
    and dt / 16 the TBC's rms_e difference falls from 4.9e-3 to 2.2e-4 and 1.9e-5 deg). A
    hold one step too long breaks them for all three; the controller state held without its
    Euler step breaks them for the PID and the ANNC (the TBC has no state)."""
    from ehaarm._control._gains import bench_gains

    sc = ea.get_scenario(scenario)
    gains = bench_gains(name)
    scales = dict(zip(sw.DEFAULT_VARY, FACTORS[0]))
    t1 = 1.5
    # the adaptive path at tighter tolerances than its default 1e-6, whose own error in
    # u2_int (5e-3 mA^2 s on the ANNC's case) is larger than the fixed step's (2.7e-4)
    tight = ea.SolverOptions(rtol=1e-8, atol=1e-8)
    ref = ea.run_scenario(sc, name, scales=scales, gains=gains, t1=t1, solver=tight)
    assert ref.meta["status"] == "ok"
    from ehaarm._registry import make_controller

    ctrl = make_controller(name, gains=gains)
    plant = sc.plant(scales)
    m, status, _ = jax.jit(
        lambda p, c: sw.fast_rollout(
            p,
            c,
            sc.demand(),
            sc.q0(),
            jnp.asarray(sc.umax),
            t1,
            _solver(),
            sample_period=sc.sample_period,
        )
    )(plant, ctrl)
    assert int(status) == OK
    r, tol = ref.metrics, TOL[name]
    np.testing.assert_allclose(m.rms_e, r.rms_e, rtol=0, atol=tol["rms_e"])
    np.testing.assert_allclose(m.u2_int, r.u2_int, rtol=0, atol=tol["u2_int"])
    np.testing.assert_allclose(m.min_margin, r.min_margin, rtol=0, atol=tol["min_margin"])
    np.testing.assert_allclose(m.peak_u_cmd, r.peak_u_cmd, rtol=0, atol=tol["peak_u_cmd"])
    assert abs(float(m.sat_frac) - float(r.sat_frac)) <= 1.5 * SAVE_DT / t1
