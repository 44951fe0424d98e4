"""The tuner on the sweep's fast loop: its gradient against central finite differences of
the same objective; one evaluation program behind every reported loss; the CMA-ES path; the
CVaR objective against NumPy; and the new options' bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm as ea
from ehaarm import EhaarmError
from ehaarm._cli._main import main
from ehaarm._control._gains import bench_gains_path
from ehaarm._studies import _tuning as tu
from ehaarm._studies._tuning._loss import plant_weights


def _problem(scenario="sim-tbc", t1=0.5):
    return tu.make_problem(ea.get_scenario(scenario), t1=t1, engine="fixed")


@pytest.mark.slow  # 30 s each on 2 cores: with the slow tests (CI runs them too)
@pytest.mark.parametrize(
    "scenario,mode", [("sim-tbc", "forward"), ("sim-tbc", "reverse"), ("bench-b", "forward")]
)
def test_fast_gradient_matches_central_differences(scenario, mode):
    """Both differentiation modes of the fast loop, continuous and sampled (bench-b's 5 ms
    hold, with a C3 that keeps it stable), against central differences of the objective."""
    pr = _problem(scenario)
    ctrl = ea.tbc() if scenario == "sim-tbc" else ea.set_gains(ea.tbc(), {"C3": 150.0})
    param = tu.make_param(ctrl, ("C1", "C2", "C3"))
    theta = tu.initial_theta(ctrl, param)
    f = jnp.asarray(tu.draw_plants(5, 2, pr.perturb))
    assert tu.gradient_mode(theta) == "forward"  # 6 scalar gains: auto picks forward
    val, grad = tu.batch_value_and_grad(theta, param, ctrl, pr, f, mode=mode)
    ref = tu.batch_loss(theta, param, ctrl, pr, f)
    np.testing.assert_allclose(val["total"], ref["total"], rtol=1e-9)
    eps = 1e-5
    for name in ("C1", "C3"):
        for j in range(2):
            up = {k: v.at[j].add(eps) if k == name else v for k, v in theta.items()}
            dn = {k: v.at[j].add(-eps) if k == name else v for k, v in theta.items()}
            fd = (
                tu.batch_loss(up, param, ctrl, pr, f)["total"]
                - tu.batch_loss(dn, param, ctrl, pr, f)["total"]
            ) / (2 * eps)
            np.testing.assert_allclose(grad[name][j], fd, rtol=2e-4, atol=1e-6)


def _pid_case(n=5):
    pr = _problem("sim-pid", t1=0.3)
    ctrl = ea.PID()
    param = tu.make_param(ctrl, ("kp", "ki", "kd"))
    theta = tu.initial_theta(ctrl, param)
    thetas = {k: jnp.stack([v, v * 1.1]) for k, v in theta.items()}  # K = 2 sets
    return pr, ctrl, param, thetas, jnp.asarray(tu.draw_plants(3, n, pr.perturb))


def _direct_costs(pr, ctrl, param, thetas, f):
    """Each set's per-plant cost by a plain vmap of the problem's cost (no blocks)."""
    rows = []
    for k in range(2):
        c = tu.apply_theta(ctrl, param, {n: v[k] for n, v in thetas.items()})
        rows.append(np.asarray(jax.vmap(lambda x, c=c: pr.cost(c, x)["total"])(f)))
    return np.stack(rows)


def test_plant_blocks_and_padding_leave_each_plants_cost_alone(monkeypatch):
    pr, ctrl, param, thetas, f = _pid_case()
    ref = _direct_costs(pr, ctrl, param, thetas, f)
    for block in (24, 2):  # one block of 5; three blocks of 2, the last padded
        monkeypatch.setattr(tu, "PLANT_BLOCK", block)
        got = tu.Evaluator(param, ctrl, pr).costs(thetas, f)["total"]
        assert got.shape == (2, 5)
        np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-12)
    losses = tu.batch_losses(thetas, param, ctrl, pr, f)
    np.testing.assert_allclose(np.asarray(losses["total"]), ref.mean(axis=1), rtol=1e-12)


@pytest.mark.slow  # starts two worker processes
def test_worker_processes_give_the_in_process_costs():
    pr, ctrl, param, thetas, f = _pid_case()
    ref = _direct_costs(pr, ctrl, param, thetas, f)
    with tu.Evaluator(param, ctrl, pr, workers=2) as ev:
        assert ev.where == "2 worker process(es)"
        got = ev.costs(thetas, f)["total"]
    np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-9)


def test_reported_loss_is_a_fresh_evaluation_of_the_chosen_gains():
    pr = _problem("sim-pid")
    ctrl = ea.PID()
    res = tu.tune(ctrl, pr, ("kp", "ki", "kd"), batch=2, steps=3, seed=4, learning_rate=0.2)
    param = tu.make_param(ctrl, ("kp", "ki", "kd"))
    val = jnp.asarray(tu.draw_plants(4, 4, pr.perturb))[2:]  # the validation plants
    fresh = tu.batch_loss(res.best_theta, param, ctrl, pr, val)["total"]
    assert float(fresh) == res.loss_after  # the same program on the same inputs
    assert res.loss_after == res.history[res.best_step]["val_loss"]
    assert res.loss_after <= res.loss_before == res.history[0]["val_loss"]


@pytest.mark.slow  # with the slow tests (CI runs them)
def test_cmaes_improves_a_bad_start():
    pr = _problem("sim-pid")
    ctrl = ea.set_gains(ea.PID(), {"kp": 0.05})  # far too soft
    res = tu.tune(ctrl, pr, ("kp",), batch=2, steps=6, seed=2, method="cmaes", sigma=1.0)
    assert res.method == "cmaes" and res.best_step > 0
    assert res.loss_after < 0.9 * res.loss_before
    assert np.all(np.asarray(res.gains["kp"]) > 0.05)


def test_cvar_weights_against_numpy():
    rng = np.random.default_rng(0)
    c = rng.uniform(0, 10, 20)
    ok = np.ones(20, bool)
    ok[[3, 7]] = False
    for alpha in (0.1, 0.25, 1.0):
        w = np.asarray(plant_weights(jnp.asarray(c), jnp.asarray(ok), alpha))
        k = int(np.ceil(alpha * ok.sum()))
        worst = np.sort(c[ok])[::-1][:k]
        assert np.sum(w * np.where(ok, c, 0)) == pytest.approx(np.mean(worst))
        assert np.all(w[~ok] == 0)
    w = np.asarray(plant_weights(jnp.asarray(c), jnp.asarray(ok), None))
    assert np.sum(w * np.where(ok, c, 0)) == pytest.approx(np.mean(c[ok]))
    assert tu.parse_objective("mean") is None and tu.parse_objective("cvar:0.2") == 0.2
    for bad in ("cvar", "cvar:0", "cvar:1.5", "cvar:x", "median"):
        with pytest.raises(EhaarmError, match="^objective"):
            tu.parse_objective(bad)


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--method", "sgd"], "--method must be one of adam, cmaes"),
        (["--engine", "euler"], "--engine must be one of fixed, adaptive"),
        (["--objective", "cvar:2"], "--objective expects"),
        (["--val-batch", "0"], "--val-batch must be"),
        (["--population", "1"], "--population must be >= 2"),
        (["--sigma", "0"], "--sigma must be"),
        (["--method", "adam", "--gradient", "sideways"], "--gradient must be one of"),
        (
            ["--method", "adam", "--engine", "adaptive", "--gradient", "forward"],
            "needs --engine fixed",
        ),
        (["--cpu-workers", "-1"], "--cpu-workers expects"),
        (["--fixed-dt", "0.001"], "add --engine adaptive"),
        (["--lr", "0.3", "--gradient", "forward"], "--lr and --gradient set Adam's search"),
        (["--method", "adam", "--population", "8"], "add --method cmaes"),
        (["--method", "adam", "--sigma", "0.5"], "add --method cmaes"),
        (["--heldout", "0", "--compare", str(bench_gains_path("tbc"))], "or drop --compare"),
        (["--tune", "C9"], "unknown gain 'C9'"),
        (["--set", "C3=inf"], "--set expects"),
    ],
)
def test_bad_tuner_options(tmp_path, capsys, extra, needle):
    out = tmp_path / "g.json"
    code = main(["tune", "--scenario", "bench-b", "--controller", "tbc", "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not any(tmp_path.iterdir())


def test_sampled_pressure_factor_against_scipy():
    """One period of the held pressure loop p' = v - b0 p, v = -C3 (p - a2) + b0 p(kT)
    (24) with alpha2 held, integrated by scipy: (p(T) - a2) / (p(0) - a2) is the factor."""
    from scipy.integrate import solve_ivp

    T, a2, p0 = 0.005, 3.0e5, 1.0e5
    ctrl = ea.set_gains(ea.tbc(), {"C3": [150.0, 2000.0]})
    b0 = float(ctrl.actuator.b0)
    got = np.asarray(ctrl.sampled_pressure_factor(T))
    for j, c3 in enumerate((150.0, 2000.0)):
        v = -c3 * (p0 - a2) + b0 * p0
        sol = solve_ivp(lambda t, p, v=v: v - b0 * p, (0, T), [p0], rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(got[j], (sol.y[0, -1] - a2) / (p0 - a2), rtol=1e-9)
    assert got[0] > -1 and got[1] < -6  # C3 = 150 contracts; the paper's 2000 grows 6.45x


def test_stability_term_value_gradient_and_place_in_the_objective():
    """sum ln max(1, |rho|) and its gradient in log C3 against the closed form
    d ln|1 - g C3| / d ln C3 = -g C3 / (1 - g C3); the tuner's objective is the plants'
    mean plus w_stab times it, and a start whose loops contract adds nothing."""
    T = 0.005
    ctrl = ea.set_gains(ea.tbc(), {"C3": [150.0, 4000.0]})
    b0 = float(ctrl.actuator.b0)
    g = -np.expm1(-b0 * T) / b0
    param = tu.make_param(ctrl, ("C3",))
    theta = tu.initial_theta(ctrl, param)

    def inst(th):
        return tu.pressure_instability(tu.apply_theta(ctrl, param, th), T)

    val, grad = jax.value_and_grad(inst)(theta)
    np.testing.assert_allclose(val, np.log(abs(1 - g * 4000.0)), rtol=1e-12)
    np.testing.assert_allclose(grad["C3"], [0.0, -g * 4000.0 / (1 - g * 4000.0)], rtol=1e-12)
    assert float(tu.pressure_instability(ctrl, None)) == 0.0  # continuous control

    pr = tu.make_problem(ea.get_scenario("bench-b"), t1=0.02, engine="fixed")
    f = jnp.asarray(tu.draw_plants(1, 1, pr.perturb))
    out = tu.batch_loss(theta, param, ctrl, pr, f)
    np.testing.assert_allclose(out["stability"], pr.weights.w_stab * val, rtol=1e-12)
    np.testing.assert_allclose(out["total"], out["mean"] + out["stability"], rtol=1e-12)
