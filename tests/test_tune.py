"""Gain tuning: gradients against central finite differences, Adam reduces the loss, the
parametrisation keeps gains admissible, the CLI refuses bad options, the notebook runs."""

import json
import os
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm
from ehaarm._cli._main import main
from ehaarm._control._gains import gain_table
from ehaarm._registry import make_controller
from ehaarm._simulate import SolverOptions, get_scenario
from ehaarm._studies import _tuning as T

ROOT = Path(__file__).resolve().parents[1]
# Smooth configuration: no saturation, 0.4 s horizon, fixed-step Tsit5 (so the finite
# difference sees the same discretisation as the gradient), 5 ms sampled control.
SMOOTH_SOLVER = SolverOptions(fixed=True, dt=1e-3)
BENCH_START = {"C1": 1.0, "C2": 10.0, "C3": 150.0}


def _smooth_problem(scenario="bench-b", **kw):
    # delta = 1: the barrier acts everywhere, so its gradient is tested too
    w = T.LossWeights(w_u=1e-2, w_sat=1.0, w_env=10.0, delta=1.0)
    return T.make_problem(
        get_scenario(scenario),
        t1=0.4,
        umax=jnp.inf,
        solver=SMOOTH_SOLVER,
        weights=w,
        save_dt=0.01,
        **kw,
    )


def _fd_check(ctrl, names, problem, factors, h=1e-5):
    param = T.make_param(ctrl, names)
    theta = T.initial_theta(ctrl, param)
    mean, grad = T.batch_value_and_grad(theta, param, ctrl, problem, factors)
    assert int(mean["failed"]) == 0 and int(mean["diverged"]) == 0

    def loss(th):
        return float(T.batch_loss(th, param, ctrl, problem, factors)["total"])

    assert abs(loss(theta) - float(mean["total"])) < 1e-10 * abs(float(mean["total"]))
    for name in names:
        # directional derivative along all components of this gain at once
        d = jnp.ones_like(theta[name])
        up = {**theta, name: theta[name] + h * d}
        dn = {**theta, name: theta[name] - h * d}
        fd = (loss(up) - loss(dn)) / (2 * h)
        ad = float(jnp.sum(grad[name] * d))
        assert abs(ad - fd) <= 1e-3 * abs(fd) + 1e-9, (name, ad, fd)
        assert abs(fd) > 1e-8, f"loss does not depend on {name}: the check would be vacuous"


@pytest.mark.slow
def test_gradient_matches_finite_difference_annc():
    """All backstepping gains and the ANNC adaptation gains, through the sampled loop."""
    ctrl = make_controller("annc", gains=BENCH_START)
    ctrl = eqx.tree_at(lambda c: c.model.accel_tau, ctrl, jnp.asarray(5e-3))
    names = ["C1", "C2", "C3", "rho0", "rho_inf", "lambda", "Gamma", "eta"]
    problem = _smooth_problem()
    _fd_check(ctrl, names, problem, jnp.asarray(T.draw_plants(3, 2, problem.perturb)))


def test_gradient_matches_finite_difference_pid():
    ctrl = make_controller("pid")
    problem = _smooth_problem("sim-pid")
    _fd_check(ctrl, ["kp", "ki", "kd"], problem, jnp.asarray(T.draw_plants(3, 2, problem.perturb)))


def test_parametrisation_round_trip_and_constraints():
    ctrl = make_controller("tbc")
    for names in (["rho0", "rho_inf", "C3"], ["rho0"], ["rho_inf"]):
        param = T.make_param(ctrl, names)
        th = T.initial_theta(ctrl, param)
        g = param.to_gains(th)
        for k in names:
            np.testing.assert_allclose(g[k], gain_table(ctrl)[k](ctrl), rtol=1e-12)
        # far-out parameters still give an admissible envelope
        for big in (-40.0, 40.0):
            g = param.to_gains({k: v + big for k, v in th.items()})
            c = T.apply_theta(ctrl, param, {k: v + big for k, v in th.items()})
            r0, ri = np.asarray(c.ppc.rho0), np.asarray(c.ppc.rho_inf)
            assert np.all(ri > 0) and np.all(ri < r0) and np.all(r0 <= 1)
            assert all(np.all(np.asarray(v) > 0) for v in g.values())


def test_plants_drawn_like_the_sweep():
    """The tuner's plants are the sweep's: sample i of seed s is the sweep's sample i (with
    no forced paper sample), whatever the batch size; the factor is lo + (hi - lo) u with u
    from sample i's own uint32 bits."""
    import ehaarm.sweep as sw

    a = T.draw_plants(5, 4, T.DEFAULT_PERTURB)
    b = T.draw_plants(5, 9, T.DEFAULT_PERTURB)
    np.testing.assert_array_equal(a, b[:4])  # sample i does not depend on the batch size
    assert a.shape == (4, len(T.DEFAULT_PERTURB))
    spec = sw.VarySpec(paper_sample0=False)
    np.testing.assert_array_equal(a, sw.sample_factors(spec, 5, np.arange(4)))
    bits = jax.random.bits(jax.random.fold_in(jax.random.PRNGKey(5), 2), (8,), jnp.uint32)
    u = (np.asarray(bits, dtype=np.float64) + 0.5) / 2.0**32
    np.testing.assert_allclose(a[2], 0.5 + u, rtol=1e-15)
    p = sw.perturbed_plant(T.DEFAULT_PERTURB, jnp.asarray(a[1]), get_scenario("bench-a").plant())
    assert float(p.arm.m1) == pytest.approx(6.012 * a[1, 0])
    assert float(p.arm.mu) == pytest.approx(500.0 * a[1, 7])
    with pytest.raises(ehaarm.EhaarmError, match="at least one plant"):
        T.draw_plants(5, 0, T.DEFAULT_PERTURB)


def test_cost_terms_against_numpy():
    """The cost on a hand-made rollout, recomputed in NumPy from its definition."""
    from ehaarm._simulate import Rollout, Signals

    ctrl = make_controller("tbc")
    ts = np.linspace(0.0, 1.0, 11)
    rng = np.random.default_rng(0)
    e = rng.normal(scale=0.3, size=(11, 2))
    u_cmd = rng.normal(scale=15.0, size=(11, 2))
    umax = 10.0
    u = np.clip(u_cmd, -umax, umax)
    z = jnp.zeros((11, 2))
    # the envelope margin of e, from Definition 2 (the tuner reads it from the signals)
    rho = (0.95 - 0.02) * np.exp(-0.5 * ts) + 0.02
    half = np.radians(100.0) * rho
    m = np.min((half[:, None] - np.abs(e)) / half[:, None], axis=1)
    r = Rollout(
        ts=jnp.asarray(ts),
        q=z,
        qdot=z,
        p_L=z,
        ctrl=z,
        valid=jnp.ones(11, bool),
        status=jnp.asarray(0),
        t_stop=jnp.asarray(1.0),
        num_steps=jnp.asarray(0),
    )
    s = Signals(
        q_d=z,
        e=jnp.asarray(e),
        u_cmd=jnp.asarray(u_cmd),
        u=jnp.asarray(u),
        bound_lo=z,
        bound_hi=z,
        margin=jnp.asarray(m),
        F_hat=z,
        F_true=z,
        tau_contact=z,
    )
    w = T.LossWeights(w_u=0.01, w_sat=2.0, w_env=3.0, delta=0.6, error_from=0.3)
    got = T.rollout_cost(r, s, ctrl, w, umax)
    dt = 0.1
    ed = np.degrees(e)
    want = {
        "error": np.sum((ts >= 0.3) * np.sum(ed**2, 1)) * dt,
        "effort": 0.01 * np.sum(u**2) * dt,
        "saturation": 2.0 * np.sum(np.maximum(np.abs(u_cmd) - umax, 0) ** 2) * dt,
        "envelope": 3.0 * np.sum(np.maximum(0.6 - m, 0) ** 2 / 0.36) * dt,
    }
    for k, v in want.items():
        assert float(got[k]) == pytest.approx(v, rel=1e-12), k
    assert float(got["total"]) == pytest.approx(sum(want.values()), rel=1e-12)


def test_adam_steps_reduce_loss():
    ctrl = make_controller("pid", gains={"kp": 40.0, "ki": 5.0, "kd": 2.0})
    problem = T.make_problem(
        get_scenario("sim-pid"), t1=1.0, solver=SolverOptions(fixed=True, dt=2e-3)
    )
    res = T.tune(ctrl, problem, ["kp", "ki", "kd"], batch=2, steps=3, seed=1, learning_rate=0.1)
    assert len(res.history) == 4
    assert res.history[-1]["loss"] < res.history[0]["loss"]
    assert res.loss_after < res.loss_before
    assert all(np.all(np.asarray(v) > 0) for v in res.gains.values())


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--controller", "tbc", "--tune", "C1,bogus"], "unknown gain 'bogus'"),
        (["--controller", "tbc", "--tune", "kp"], "unknown gain 'kp'"),
        (["--controller", "tbc", "--batch", "0"], "--batch must be a positive"),
        (["--controller", "tbc", "--batch", "-3"], "--batch must be a positive"),
        (["--controller", "lqr"], "unknown controller 'lqr'"),
        (["--controller", "tbc", "--fixed-dt", "-1"], "fixed-dt"),
        (["--controller", "tbc", "--set", "C3=-1"], "--set expects"),
        (["--controller", "tbc", "--heldout-seed", "1"], "--heldout-seed must differ"),
    ],
)
def test_cli_bad_options_exit_2(extra, message, capsys, tmp_path):
    rc = main(["tune", "--scenario", "bench-b", "--out", str(tmp_path / "g.json"), *extra])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "engine",
    [
        ["--engine", "fixed", "--method", "cmaes"],  # the defaults
        pytest.param(
            ["--engine", "adaptive", "--method", "adam", "--fixed-dt", "0.002"],
            marks=pytest.mark.slow,  # reverse mode through diffrax: 30 s of compilation
        ),
    ],
    ids=["fixed-cmaes", "adaptive-adam"],
)
def test_cli_tune_writes_gains_file(tmp_path, capsys, engine):
    out = tmp_path / "g.json"
    rc = main(
        [
            "tune",
            "--scenario",
            "sim-pid",
            "--controller",
            "pid",
            "--batch",
            "2",
            "--steps",
            "1",
            "--t1",
            "0.5",
            *engine,
            "--heldout",
            "2",
            "--cpu-workers",
            "0",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "step   0/1: loss" in text and "| tuned |" in text
    doc = json.loads(out.read_text())
    assert isinstance(doc["improved"], bool) and doc["settings"]["engine"] == engine[1]
    if not doc["improved"]:
        assert "no improvement" in text and doc["gains"] == {
            k: v for k, v in doc["start_gains"].items()
        }
    assert set(doc["gains"]) == {"kp", "ki", "kd"}
    assert doc["loss_after"] <= doc["loss_before"]
    assert doc["settings"]["batch"] == 2 and "command" in doc["meta"]
    assert (tmp_path / "g_loss.png").stat().st_size > 1000
    from ehaarm._control._gains import load_gains_file

    assert load_gains_file(out) == doc["gains"]


@pytest.mark.parametrize("controller,scenario", [("tbc", "bench-b"), ("annc", "bench-a")])
def test_shipped_bench_gains_files(controller, scenario):
    """Each shipped bench set is the tuner's own output from the paper's gains (its command
    in the metadata, no hand-chosen start), with held-out evidence that it improved on them,
    and a sampled pressure loop that is stable by the ZOH argument."""
    from ehaarm._control._gains import bench_gains, bench_gains_path, get_gains

    path = bench_gains_path(controller)
    assert path == ROOT / "src" / "ehaarm" / "data" / f"bench_gains_{controller}.json"
    doc = json.loads(path.read_text())
    gains = bench_gains(controller)
    make_controller(controller, gains=gains)
    cmd = doc["meta"]["command"].split()
    assert cmd[:2] == ["ehaarm", "tune"]
    assert cmd[cmd.index("--scenario") + 1] == scenario
    assert cmd[cmd.index("--controller") + 1] == controller
    assert not {"--set", "--gains"} & set(cmd)  # started from the paper's gains
    paper = get_gains(make_controller(controller))
    for k, v in doc["start_gains"].items():
        np.testing.assert_allclose(v, np.asarray(paper[k]), rtol=1e-12, err_msg=k)
    assert doc["improved"] is True
    held = doc["heldout"]["table"]
    assert held["tuned"]["loss_mean"] < held["start"]["loss_mean"]
    assert held["tuned"]["envelope_held_ci"][0] > 0.95
    # discrete pressure-loop factor 1 - C3 (1 - exp(-b0 T)) / b0 of the ZOH loop, |.| < 1
    b0, period = 124.0, 5e-3
    factor = 1 - np.asarray(gains["C3"]) * (1 - np.exp(-b0 * period)) / b0
    assert np.all(np.abs(factor) < 1)
    assert bench_gains("pid") is None


@pytest.mark.slow  # the whole notebook in a subprocess, 40 s or more
@pytest.mark.parametrize("controller", ["pid", "tbc"])
def test_notebook_runs_small(tmp_path, controller):
    """The notebook end to end at small sizes (PID in the fast suite: the backstepping
    gradient's compilation alone takes about a minute on a 2-core machine)."""
    env = {
        **os.environ,
        "EHAARM_NB_T1": "0.4",
        "EHAARM_NB_BATCH": "2",
        "EHAARM_NB_STEPS": "1",
        "EHAARM_NB_HELDOUT": "2",
        "EHAARM_NB_OUT": str(tmp_path),
        "MPLBACKEND": "Agg",
        "EHAARM_NB_CONTROLLER": controller,
    }
    r = subprocess.run(
        [sys.executable, str(ROOT / "notebooks" / "gain_tuning.py")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert (tmp_path / "gain_tuning_loss.png").is_file()
    assert (tmp_path / "gain_tuning_before_after.png").is_file()
    assert "cmaes: validation objective" in r.stdout and "| adam |" in r.stdout
