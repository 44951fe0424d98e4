"""A user's own controller, written against the public interface only, can be swept (on the
plain-vmap path, in this process and in worker processes that receive the controller itself)
and tuned (through its gain table)."""

import json

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm
import ehaarm.sweep as sw
import ehaarm.tune as tn


class PD(ehaarm.AbstractController):
    """u = kp (q_d - q) + kd (qdot_d - qdot): a PID without the integral, written in the
    per-sample layout only (the joints stacked on the last axis, so it does not meet the
    batch-last contract and must run under plain vmap)."""

    kp: jnp.ndarray = eqx.field(converter=jnp.asarray, default=(140.0, 140.0))
    kd: jnp.ndarray = eqx.field(converter=jnp.asarray, default=(7.0, 7.0))
    ppc: ehaarm.PPC = eqx.field(default_factory=ehaarm.PPC)

    def gain_table(self):
        return {"kp": lambda c: c.kp, "kd": lambda c: c.kd}

    def init_state(self, t0, q, qdot, p_L):
        return ()

    def __call__(self, t, q, qdot, p_L, state, demand):
        qd, qd_dot = ehaarm.demand_and_rate(demand, t)
        u = jnp.stack(
            [self.kp[j] * (qd[j] - q[j]) + self.kd[j] * (qd_dot[j] - qdot[j]) for j in range(2)],
            axis=-1,
        )
        return ehaarm.ControlOutput(u=u, state_dot=(), aux={})


SMALL = dict(scenario="sim-uncertain", samples=6, t1=1.0, block=3, chunk=6)


def _results(cfg, out, **kw):
    sw.run_sweep(cfg, out, progress=False, log=lambda m: None, **kw)
    return sw.load_results(out, cfg)


def test_user_controller_swept_like_the_builtin(tmp_path):
    """The user's PD (plain vmap) against the built-in PID with ki = 0 (batch-last fast
    path): the same law, so the same metrics up to float32 rounding of two layouts."""
    assert not PD.batch_last_safe and ehaarm.PID.batch_last_safe
    pid0 = ehaarm.PID(ki=(0.0, 0.0))
    cfg = sw.SweepConfig(controllers=(("pd", PD()), ("pid0", pid0)), **SMALL)
    res = _results(cfg, tmp_path / "a")
    a, b = res["pd"], res["pid0"]
    np.testing.assert_array_equal(a["status"], b["status"])
    for k in ("rms_e", "peak_u", "steady_max_e", "min_margin", "u2_int"):
        np.testing.assert_allclose(a[k], b[k], rtol=1e-4, atol=1e-5, err_msg=k)
    # a different gain is a different controller: its numbers move
    other = _results(
        sw.SweepConfig(controllers=(("pd", PD(kp=(70.0, 70.0))),), **SMALL), tmp_path / "b"
    )
    assert not np.allclose(other["pd"]["rms_e"], a["rms_e"])


@pytest.mark.slow  # worker processes, each compiling the sweep
def test_user_controller_in_worker_processes_and_settings(tmp_path):
    """Workers receive the controller itself: one worker process gives the in-process
    numbers bitwise; sweep.json records the controller's class and digest, and a resume
    with other gains is refused."""
    cfg = sw.SweepConfig(controllers=(PD(),), **SMALL)
    assert cfg.labels == ("pd",)
    here = _results(cfg, tmp_path / "here")
    there = _results(cfg, tmp_path / "there", workers=1)
    for k in here["pd"]:
        np.testing.assert_array_equal(here["pd"][k], there["pd"][k], err_msg=k)
    rec = json.loads((tmp_path / "here" / "sweep.json").read_text())["settings"]["controllers"][0]
    assert rec["label"] == "pd" and rec["type"].endswith("test_user_controller.PD")
    assert rec["digest"] == sw.controller_digest(PD())
    assert rec["digest"] != sw.controller_digest(PD(kd=(7.0, 7.5)))
    changed = sw.SweepConfig(controllers=(PD(kd=(7.0, 7.5)),), **SMALL)
    with pytest.raises(ehaarm.EhaarmError, match="settings differ"):
        sw.run_sweep(changed, tmp_path / "here", resume=True, progress=False, log=lambda m: None)


def test_sweep_refuses_bad_controllers():
    with pytest.raises(ehaarm.EhaarmError, match="named twice"):
        sw.SweepConfig(controllers=(PD(), PD(kp=(1.0, 1.0))), **SMALL)
    with pytest.raises(ehaarm.EhaarmError, match="must be a name"):
        sw.SweepConfig(controllers=(object(),), **SMALL)


def test_user_gains_tuned_as_log_gains():
    """The tuner finds the user's gains through gain_table and maps them through exp."""
    ctrl = PD(kp=(100.0, 50.0))
    param = tn.make_param(ctrl, ("kp",))
    theta = tn.initial_theta(ctrl, param)
    np.testing.assert_allclose(theta["kp"], np.log([100.0, 50.0]), rtol=1e-12)
    moved = tn.apply_theta(ctrl, param, {"kp": theta["kp"] + np.log(2.0)})
    np.testing.assert_allclose(moved.kp, [200.0, 100.0], rtol=1e-12)
    np.testing.assert_array_equal(moved.kd, ctrl.kd)
    with pytest.raises(ehaarm.EhaarmError, match="unknown gain 'ki'"):
        tn.make_param(ctrl, ("ki",))
