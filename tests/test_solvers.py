"""Solver options: the adaptive path's methods (SolverOptions: tsit5, dopri5, dopri8,
kvaerno5) against an independent SciPy reference, kvaerno5 on a stiff plant, and the sweep's
Runge-Kutta-Chebyshev method (rkcS) in the regime it is for: a pressure loop too fast for
ck45's stability interval at the sweep's step.

All runs are sim-pid / sim-uncertain PID runs (the cheapest loop to compile): the solver
and the step, not the controller, are under test here.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from scipy.integrate import solve_ivp

import ehaarm as ea
import ehaarm.sweep as sw

DEG = np.pi / 180
T1 = 1.0
# One step budget for every adaptive run, so that the nominal and the stiff plant share each
# method's compiled program (the plant is traced); tsit5 needs 63k steps on the stiff one.
BUDGET = 400_000


@eqx.filter_jit
def _simulate(plant, solver):
    """sim-pid's PID run of T1 s on ``plant`` (one compilation per solver setting)."""
    sc = ea.get_scenario("sim-pid")
    return ea.simulate(plant, ea.PID(), sc.demand(), sc.q0(), t1=T1, save_dt=0.01, solver=solver)


def _scipy_reference(plant, method, tol):
    """The same closed loop (ehaarm.closed_loop_rhs, flattened) by SciPy's solve_ivp: an
    integrator independent of diffrax, with its own step control; q [rad] and p_L [Pa] on
    the save grid."""
    sc = ea.get_scenario("sim-pid")
    ctrl, dem, q0 = ea.PID(), sc.demand(), sc.q0()
    zero = jnp.zeros(2)
    y0, unravel = ravel_pytree((q0, zero, zero, ctrl.init_state(0.0, q0, zero, zero)))
    args = (plant, ctrl, dem, jnp.asarray(jnp.inf))

    def f(t, y):
        return ravel_pytree(ea.closed_loop_rhs(t, unravel(y), args))[0]

    rhs, jac = jax.jit(f), jax.jit(jax.jacfwd(f, argnums=1))
    extra = {"jac": lambda t, y: np.asarray(jac(t, y))} if method == "Radau" else {}
    ts = np.linspace(0.0, T1, 101)
    sol = solve_ivp(
        lambda t, y: np.asarray(rhs(t, y)),
        (0.0, T1),
        np.asarray(y0),
        method=method,
        rtol=tol,
        atol=tol,
        t_eval=ts,
        **extra,
    )
    assert sol.status == 0, sol.message
    # the state's third block is p_L in MPa
    return sol.y[0:2].T, sol.y[4:6].T * 1e6


@pytest.fixture(scope="module")
def nominal():
    plant = ea.get_scenario("sim-pid").plant()
    return plant, _scipy_reference(plant, "DOP853", 1e-11)


# Friction whose tanh is 1000x sharper (friction_speed 1e-4 rad/s, close to the exact
# Coulomb sign): its slope near zero speed makes the loop stiff (about 1e6 1/s), so an
# explicit solver's step is set by stability, not accuracy, wherever a joint sticks.
STIFF_FRICTION = {"friction_speed": 1e-3}


@pytest.fixture(scope="module")
def stiff():
    plant = ea.get_scenario("sim-pid").plant(STIFF_FRICTION)
    return plant, _scipy_reference(plant, "Radau", 1e-9)


def _max_errors(r, ref):
    q_ref, p_ref = ref
    assert int(r.status) == ea.OK and bool(np.all(np.asarray(r.valid)))
    dq = np.abs(np.asarray(r.q) - q_ref).max()
    dp = np.abs(np.asarray(r.p_L) - p_ref).max()
    return dq, dp, np.abs(p_ref).max()


@pytest.mark.parametrize("method", ["tsit5", "dopri5", "dopri8", "kvaerno5"])
def test_adaptive_methods_match_scipy_at_the_default_tolerances(nominal, method):
    """At rtol = atol = 1e-6 (the defaults; per step, on q [rad] and p_L [MPa]) every method
    stays within 2e-5 rad (1.1e-3 deg) of SciPy's DOP853 at 1e-11, and p_L within 1e-4 of
    its peak (23 MPa). Measured: q 2.9e-4 (tsit5), 1.2e-4 (dopri5), 1.3e-5 (dopri8), 4.3e-5
    deg (kvaerno5); p_L 342, 117, 64, 46 Pa (the bound is 2.3 kPa)."""
    plant, ref = nominal
    r = _simulate(plant, ea.SolverOptions(method=method, max_steps=BUDGET))
    dq, dp, p_peak = _max_errors(r, ref)
    assert dq < 2e-5, dq / DEG
    assert dp < 1e-4 * p_peak, dp


def test_dopri8_is_the_method_for_tight_tolerances(nominal):
    """At rtol = atol = 1e-10 dopri8 (order 8) takes well under half of tsit5's steps for the
    same accuracy (measured 1767 against 516 steps)
    and both stay within 1e-8 rad of the SciPy reference."""
    plant, ref = nominal
    tight = {"rtol": 1e-10, "atol": 1e-10, "max_steps": BUDGET}
    r8 = _simulate(plant, ea.SolverOptions(method="dopri8", **tight))
    r5 = _simulate(plant, ea.SolverOptions(method="tsit5", **tight))
    for r in (r8, r5):
        dq, dp, p_peak = _max_errors(r, ref)
        assert dq < 1e-8, dq / DEG
        assert dp < 1e-8 * p_peak, dp
    assert 2 * int(r8.num_steps) < int(r5.num_steps), (int(r8.num_steps), int(r5.num_steps))


def test_kvaerno5_takes_far_fewer_steps_on_stiff_friction(stiff):
    """With friction_speed at 1e-4 rad/s the explicit tsit5 needs 12x kvaerno5's steps
    (measured 63419 against 5085 steps, both at the default tolerances); both stay within
    2e-5 rad of SciPy's Radau at 1e-9."""
    plant, ref = stiff
    rk = _simulate(plant, ea.SolverOptions(method="kvaerno5", max_steps=BUDGET))
    rt = _simulate(plant, ea.SolverOptions(method="tsit5", max_steps=BUDGET))
    for r in (rk, rt):
        dq, dp, p_peak = _max_errors(r, ref)
        assert dq < 2e-5, dq / DEG
        assert dp < 1e-4 * p_peak, dp
    assert 4 * int(rk.num_steps) < int(rt.num_steps), (int(rk.num_steps), int(rt.num_steps))


# ----------------------------------------------------------------------------- fast loop
# A pressure loop 100x faster (a0 and b0 of (2) x100: same static gain, pole at 12.4e3 1/s
# instead of 124 1/s). At the sweep's step of 1/1200 s its |lambda dt| = 10.3 is outside
# ck45's stability interval (4.66) but inside rkc5's (~0.65 * 5^2 = 16), at the same five
# evaluations of the vector field per step.
FAST_PRESSURE = {"a0": 100.0, "b0": 100.0}
N_PLANTS = 8
T1_FAST = 2.0


def _fast_batch(solver, nominal, factors):
    sc = ea.get_scenario("sim-uncertain")
    names = sw.VarySpec().names
    dem, q0, umax = sc.demand(), sc.q0(), jnp.asarray(sc.umax)

    def one(f):
        plant = sw.perturbed_plant(names, f, nominal)
        return sw.fast_rollout(plant, ea.PID(), dem, q0, umax, T1_FAST, solver)

    return jax.device_get(jax.jit(jax.vmap(one))(factors))


def _adaptive_batch(nominal, factors):
    sc = ea.get_scenario("sim-uncertain")
    names = sw.VarySpec().names
    dem, q0, umax = sc.demand(), sc.q0(), sc.umax

    def one(f):
        plant = sw.perturbed_plant(names, f, nominal)
        r = ea.simulate(plant, ea.PID(), dem, q0, t1=T1_FAST, umax=umax)
        return ea.metrics(r, ea.signals(r, plant, ea.PID(), dem, umax), umax), r.status

    return jax.device_get(eqx.filter_jit(eqx.filter_vmap(one))(factors))


def test_rkc5_keeps_the_sweep_step_where_a_fast_pressure_loop_breaks_ck45():
    """On plants with a 100x faster pressure loop, ck45 at the sweep's default step diverges
    on every plant; rkc5 at the same step and the same five evaluations per step runs every
    plant to the end, its RMS error within 0.1 deg of the adaptive solve's (measured: worst
    0.024 deg over these 8 plants, 0.025 deg over 32 against float64 RK4 at 2.5e-5 s; ck45
    first runs them at 1/3000 s, 2.5x the evaluations, within 0.010 deg). float64, so that
    the step's error is measured, not float32 rounding."""
    nominal = ea.scale_plant(ea.Plant(), FAST_PRESSURE)
    factors = jnp.asarray(sw.sample_factors(sw.VarySpec(), 0, np.arange(N_PLANTS)))
    ref, ref_status = _adaptive_batch(nominal, factors)
    assert np.all(ref_status == ea.OK)
    _, st_ck, _ = _fast_batch(sw.FastSolver(dtype="float64", method="ck45"), nominal, factors)
    assert np.all(st_ck == ea.NONFINITE), st_ck
    m, st, _ = _fast_batch(sw.FastSolver(dtype="float64", method="rkc5"), nominal, factors)
    assert np.all(st == ea.OK), st
    d_rms = np.abs(np.asarray(m.rms_e) - np.asarray(ref.rms_e))
    assert d_rms.max() < 0.1, d_rms
    assert np.asarray(ref.rms_e).min() > 1.0  # 0.1 deg is small against the runs' own errors
