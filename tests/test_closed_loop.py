"""The closed loop: scenario behaviour, honesty of the status, jit/vmap/grad, and agreement
with an independent SciPy integration."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ehaarm as ea
from ehaarm._io import TRAJECTORY_KEYS
from ehaarm._simulate import get_scenario, run, trajectory_arrays

from .reference import DEG, NOMINAL, plant_rhs


def _inside(res):
    s, valid = res.signals, np.asarray(res.rollout.valid)
    e, lo, hi = (np.asarray(a)[valid] for a in (s.e, s.bound_lo, s.bound_hi))
    return bool(np.all((e > lo) & (e < hi)))


def test_sim_tbc_tbc_tracks_within_one_degree():
    res = run(get_scenario("sim-tbc"), "tbc")
    assert int(res.rollout.status) == ea.OK
    assert _inside(res)
    t = np.asarray(res.rollout.ts)
    e = np.abs(np.asarray(res.signals.e))[t >= 5.0] / DEG
    assert e.max() < 1.0


def test_sim_uncertain_tbc_unsaturated_keeps_envelope():
    res = run(get_scenario("sim-uncertain"), "tbc", umax=np.inf)
    assert int(res.rollout.status) == ea.OK
    assert _inside(res)
    assert np.all(np.asarray(res.metrics.steady_max_e) < 2.0)


def test_sim_uncertain_tbc_saturated_is_reported_honestly():
    res = run(get_scenario("sim-uncertain"), "tbc")
    u = np.asarray(res.signals.u)[np.asarray(res.rollout.valid)]
    assert np.all(np.abs(u) <= 20.0 + 1e-9)
    arrays = trajectory_arrays(res)
    status = int(res.rollout.status)
    if status == ea.OK:
        assert _inside(res)
        assert arrays["t"][-1] == pytest.approx(20.0)
    else:
        # stopped: the file holds nothing after the stop, the meta says when and why
        assert res.meta["status"] == ea.STATUS_NAMES[status]
        assert arrays["t"][-1] <= res.meta["t_stop_s"] < arrays["t"][-1] + 0.01 + 1e-12
        assert res.meta["t_stop_s"] < 20.0
        # the stop is where the error met the envelope: the last saved error is near it
        assert float(res.metrics.min_margin) < 0.2
        assert np.isnan(np.asarray(res.metrics.steady_max_e)).all()
    assert set(arrays) == set(TRAJECTORY_KEYS)


def test_step_budget_exhaustion_is_a_solver_failure():
    sc = get_scenario("sim-tbc")
    r = ea.simulate(
        sc.plant(), ea.tbc(), sc.demand(), sc.q0(), t1=1.0, solver=ea.SolverOptions(max_steps=50)
    )
    assert int(r.status) == ea.SOLVER
    assert float(r.t_stop) < 1.0
    assert not bool(np.asarray(r.valid)[-1])


def test_pid_matches_scipy_with_numpy_reference():
    """Same closed loop (plant (8) + PID) integrated by SciPy DOP853 on the NumPy reference."""
    sc = get_scenario("sim-pid")
    dem = sc.demand()
    t1 = 2.0
    r = eqx.filter_jit(
        lambda: ea.simulate(
            sc.plant(),
            ea.PID(),
            dem,
            sc.q0(),
            t1=t1,
            save_dt=0.1,
            solver=ea.SolverOptions(rtol=1e-10, atol=1e-10),
        )
    )()
    A, w, off = (np.asarray(x) for x in (dem.amplitude, dem.omega, dem.offset))

    def rhs(t, y):
        q, qd, p, integ = y[0:2], y[2:4], y[4:6], y[6:8]
        qdd_d = A * np.sin(w * t) + off
        err = qdd_d - q
        u = 140 * err + 17 * integ + 7 * (A * w * np.cos(w * t) - qd)
        dq, dqd, dp = plant_rhs(NOMINAL, q, qd, p, u)
        return np.concatenate([dq, dqd, dp, err])

    y0 = np.concatenate([np.asarray(sc.q0()), np.zeros(6)])
    ref = solve_ivp(
        rhs, (0, t1), y0, method="DOP853", rtol=1e-11, atol=1e-9, t_eval=np.asarray(r.ts)
    )
    np.testing.assert_allclose(np.asarray(r.q), ref.y[0:2].T, atol=2e-7)
    np.testing.assert_allclose(np.asarray(r.p_L), ref.y[4:6].T, rtol=1e-5, atol=10.0)


def test_sampled_control_holds_the_current_and_converges_to_continuous():
    sc = get_scenario("sim-pid")
    dem, plant, q0 = sc.demand(), sc.plant(), sc.q0()
    f = eqx.filter_jit(
        lambda T, dt: ea.simulate(plant, ea.PID(), dem, q0, t1=1.0, sample_period=T, save_dt=dt)
    )
    cont = eqx.filter_jit(lambda: ea.simulate(plant, ea.PID(), dem, q0, t1=1.0, save_dt=0.01))()
    fine, mid, coarse = f(1e-4, 0.01), f(1e-3, 0.01), f(5e-3, 0.01)
    d = [np.abs(np.asarray(r.q) - np.asarray(cont.q)).max() for r in (fine, mid, coarse)]
    # a hold of period T delays the loop by about T/2: the deviation is first order in T
    assert d[0] < d[1] < d[2]
    assert 5 < d[1] / d[0] < 20
    # zero-order hold: the plant integrated alone (SciPy, NumPy reference plant) over one
    # period with the current the law gave at its start reproduces the next sample
    T = 5e-3
    held = f(T, T)
    sig = ea.signals(held, plant, ea.PID(), dem)
    assert int(held.status) == ea.OK
    for k in (0, 37, 150):
        u = np.asarray(sig.u[k])
        y0 = np.concatenate(
            [np.asarray(held.q[k]), np.asarray(held.qdot[k]), np.asarray(held.p_L[k])]
        )
        rhs = lambda t, y, u=u: np.concatenate(plant_rhs(NOMINAL, y[0:2], y[2:4], y[4:6], u))  # noqa: E731
        ref = solve_ivp(rhs, (0, T), y0, method="DOP853", rtol=1e-10, atol=1e-10).y[:, -1]
        # (k = 0 rests on the shoulder's end stop, whose stiff contact the per-period solve
        # resolves to its rtol of 1e-6)
        np.testing.assert_allclose(np.asarray(held.q[k + 1]), ref[0:2], atol=1e-6)
        np.testing.assert_allclose(np.asarray(held.p_L[k + 1]), ref[4:6], rtol=1e-6, atol=1.0)


def test_bench_with_paper_gains_is_unstable_at_5ms():
    """C3 T = 2000 * 5 ms = 10: the sampled TBC cannot hold (docs/model.md, sampled control)."""
    # (0.3 s: the horizon of test_sensors_delay's bench-b TBC run, whose program this is)
    free = run(get_scenario("bench-a"), "tbc", t1=0.3, umax=np.inf)
    assert int(free.rollout.status) != ea.OK
    # with the 20 mA saturation it chatters between the rails instead (the same program:
    # the saturation is data)
    sat = run(get_scenario("bench-a"), "tbc", t1=0.3)
    assert float(sat.metrics.sat_frac) > 0.5


def test_jit_vmap_grad_and_no_recompile():
    sc = get_scenario("sim-tbc")
    dem, q0 = sc.demand(), sc.q0()
    traces = []

    @eqx.filter_jit
    def batch(plants, ctrl):
        traces.append(1)
        roll = eqx.filter_vmap(lambda p: ea.simulate(p, ctrl, dem, q0, t1=0.5, save_dt=0.05))(
            plants
        )
        return roll

    factors = jnp.array([1.0, 1.2, 0.8, 1.5])
    plants = eqx.filter_vmap(lambda f: ea.scale_plant(ea.Plant(), {"m2": f}))(factors)
    ctrl = ea.tbc()
    r1 = batch(plants, ctrl)
    assert r1.q.shape == (4, 11, 2) and np.isfinite(np.asarray(r1.q)).all()
    assert np.all(np.asarray(r1.status) == ea.OK)
    # a different batch of the same shape does not recompile
    r2 = batch(
        eqx.filter_vmap(lambda f: ea.scale_plant(ea.Plant(), {"m2": f}))(factors * 1.1), ctrl
    )
    assert len(traces) == 1
    assert not np.allclose(np.asarray(r1.q), np.asarray(r2.q))

    # fixed steps: the run touches the end stops, whose stiff contact makes an adaptive
    # solve's step sequence (and so a central difference of it) jump with c1
    fixed = ea.SolverOptions(fixed=True, dt=1e-4)

    def cost(c1):
        c = eqx.tree_at(lambda k: k.c1, ctrl, c1)
        r = ea.simulate(
            ea.Plant(), c, dem, q0, t1=0.5, save_dt=0.05, stop_on_violation=False, solver=fixed
        )
        return jnp.sum((r.q - jax.vmap(dem)(r.ts)) ** 2)

    g = eqx.filter_jit(jax.grad(cost))(jnp.array([1.0, 1.0]))
    assert np.all(np.isfinite(np.asarray(g))) and np.any(np.asarray(g) != 0)
    # and it agrees with a central difference
    h = 1e-4
    jcost = eqx.filter_jit(cost)  # (one compilation for both evaluations)
    fd = (jcost(jnp.array([1.0 + h, 1.0])) - jcost(jnp.array([1.0 - h, 1.0]))) / (2 * h)
    assert float(g[0]) == pytest.approx(float(fd), rel=1e-3)


def test_annc_with_shipped_w0_keeps_envelope_on_sim_tbc():
    res = run(get_scenario("sim-tbc"), "annc")
    assert res.meta["w0"].endswith("w0.npz")
    assert int(res.rollout.status) == ea.OK and _inside(res)
    assert np.all(np.asarray(res.metrics.steady_max_e) < 2.0)


def test_metrics_match_a_numpy_recomputation():
    """`_metrics.metrics` against NumPy on the same saved signals (saturated sim-pid, 3 s)."""
    res = run(get_scenario("sim-pid"), "pid", t1=3.0, umax=20.0, steady_from=1.0)
    r, s, m = res.rollout, res.signals, res.metrics
    t = np.asarray(r.ts)
    e, u, uc = (np.asarray(a) for a in (s.e, s.u, s.u_cmd))
    deg = 180 / np.pi
    np.testing.assert_allclose(
        np.asarray(m.steady_max_e), np.abs(e[t >= 1.0]).max(0) * deg, rtol=1e-12
    )
    np.testing.assert_allclose(np.asarray(m.rms_e), np.sqrt((e**2).mean(0)) * deg, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(m.peak_u), np.abs(u).max(0), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(m.peak_u_cmd), np.abs(uc).max(0), rtol=1e-12)
    assert float(m.sat_frac) == pytest.approx(np.mean(np.any(np.abs(uc) > 20.0, axis=1)))
    np.testing.assert_allclose(np.asarray(m.u2_int), (u**2).sum(0) * 0.01, rtol=1e-12)
    lo, hi = np.asarray(s.bound_lo), np.asarray(s.bound_hi)
    inside = np.all((e > lo) & (e < hi), axis=1)
    assert bool(m.envelope_held) == bool(inside.all())
    assert 0 < float(m.sat_frac) < 1 and np.all(np.abs(u) <= 20.0)
