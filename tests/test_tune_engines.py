"""The tuner on the sweep's fast loop: its gradient against central finite differences of
the same objective; one evaluation program behind every reported loss; the CMA-ES path; the
CVaR objective against NumPy; and the new options' bad input."""

import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm as ea
from ehaarm import EhaarmError
from ehaarm._cli._main import main
from ehaarm._studies import _tune as tu


def _problem(scenario="sim-tbc", t1=0.5):
    return tu.make_problem(ea.get_scenario(scenario), t1=t1, engine="fast")


@pytest.mark.slow  # 30 s on 2 cores: with the slow tests (CI runs them too)
def test_fast_gradient_matches_central_differences():
    pr = _problem()
    ctrl = ea.tbc()
    param = tu.make_param(ctrl, ("C1", "C2", "C3"))
    theta = tu.initial_theta(ctrl, param)
    f = jnp.asarray(tu.draw_plants(5, 2, pr.perturb))
    val, grad = tu.batch_value_and_grad(theta, param, ctrl, pr, f)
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
        w = np.asarray(tu._plant_weights(jnp.asarray(c), jnp.asarray(ok), alpha))
        k = int(np.ceil(alpha * ok.sum()))
        worst = np.sort(c[ok])[::-1][:k]
        assert np.sum(w * np.where(ok, c, 0)) == pytest.approx(np.mean(worst))
        assert np.all(w[~ok] == 0)
    w = np.asarray(tu._plant_weights(jnp.asarray(c), jnp.asarray(ok), None))
    assert np.sum(w * np.where(ok, c, 0)) == pytest.approx(np.mean(c[ok]))
    assert tu.parse_objective("mean") is None and tu.parse_objective("cvar:0.2") == 0.2
    for bad in ("cvar", "cvar:0", "cvar:1.5", "cvar:x", "median"):
        with pytest.raises(EhaarmError, match="--objective"):
            tu.parse_objective(bad)


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--method", "sgd"], "--method must be one of adam, cmaes"),
        (["--engine", "euler"], "--engine must be one of fast, adaptive"),
        (["--objective", "cvar:2"], "--objective expects"),
        (["--val-batch", "0"], "--val-batch must be"),
        (["--population", "1"], "--population must be >= 2"),
        (["--sigma", "0"], "--sigma must be"),
        (["--fixed-dt", "0.001"], "add --engine adaptive"),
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
