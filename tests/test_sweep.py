"""Tests of the Monte Carlo sweep (issue 5): sampling, the fixed-step batch against an
independent NumPy/SciPy closed loop, independence of chunk size and device count, SIGKILL
and resume, the summary, the CLI's refusals and the notebook."""

import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from ehaarm import SpecError
from ehaarm._cli._main import main
from ehaarm._studies._robustness import (
    DEFAULT_VARY,
    ENVELOPE,
    NONFINITE,
    OK,
    PAPER_CASE,
    FastSolver,
    SweepConfig,
    VarySpec,
    format_summary,
    load_results,
    perturbed_plant,
    run_sweep,
    sample_factors,
    summarize,
)

ROOT = Path(__file__).resolve().parents[1]
# Small, fast settings: the PID loop compiles quickly; 1 s horizons.
SMALL = dict(controllers=("pid",), samples=7, t1=1.0, block=2)


def _env(cache):
    env = dict(os.environ)
    env["EHAARM_JAX_CACHE"] = str(cache)
    env.pop("XLA_FLAGS", None)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(args, env, **kw):
    return subprocess.run(
        [sys.executable, "-m", "ehaarm._cli._main", "sweep", *args],
        env=env,
        capture_output=True,
        text=True,
        **kw,
    )


def _same(a: dict, b: dict):
    """Bitwise equal results."""
    assert a.keys() == b.keys()
    for ctrl in a:
        assert a[ctrl].keys() == b[ctrl].keys()
        for k in a[ctrl]:
            np.testing.assert_array_equal(a[ctrl][k], b[ctrl][k], err_msg=f"{ctrl}/{k}")


@pytest.fixture(autouse=True)
def _no_cli_cache_switch(monkeypatch):
    # the CLI's setup_jax would otherwise point this process's compilation cache elsewhere
    monkeypatch.setenv("EHAARM_JAX_CACHE", "0")


@pytest.fixture(scope="module")
def cache(suite_cache):
    return suite_cache


@pytest.fixture(scope="module")
def ref_run(tmp_path_factory):
    """An uninterrupted in-process sweep with chunk 3 (the reference of several tests)."""
    import jax

    cfg = SweepConfig(chunk=3, **SMALL)
    out = tmp_path_factory.mktemp("ref")
    run_sweep(cfg, out, progress=False, devices=jax.local_devices()[:1])  # one device
    return cfg, out, load_results(out, cfg)


def test_a_printed_friction_compensation_gets_a_note_before_the_sweep():
    """A TBC compensating its friction at qdot, on a plant with end stops, is named in a note
    to check its samples on the adaptive path; the default law and a plant without stops get
    none."""
    import ehaarm as ea
    from ehaarm._studies._robustness._store import accuracy_notes

    printed = ("printed", ea.tbc(friction_at="qdot"))
    (note,) = accuracy_notes(SweepConfig(controllers=(printed, "tbc", "pid")))
    assert note.startswith("note: printed compensates the friction at qdot")
    assert accuracy_notes(SweepConfig(controllers=("tbc", "annc"))) == []
    assert accuracy_notes(SweepConfig(controllers=(printed,), end_stops=False)) == []


# ----------------------------------------------------------------------------- sampling
def test_factors_depend_only_on_index():
    spec = VarySpec()
    all8 = sample_factors(spec, 5, np.arange(8))
    np.testing.assert_array_equal(sample_factors(spec, 5, [3, 4]), all8[3:5])
    np.testing.assert_array_equal(sample_factors(spec, 5, [7, 1]), all8[[7, 1]])
    assert not np.array_equal(sample_factors(spec, 6, [3]), all8[3:4])
    assert np.all((all8 >= 0.5) & (all8 <= 1.5))


def test_sample0_is_the_paper_case():
    f = sample_factors(VarySpec(), 0, [0, 1])
    assert dict(zip(DEFAULT_VARY, f[0])) == PAPER_CASE
    assert not np.allclose(f[1], f[0])
    # a range that excludes the IV-C factor: sample 0 is drawn like the others
    spec = VarySpec(names=("m1", "L2"), lo=(0.9, 0.9), hi=(1.1, 1.1))
    f = sample_factors(spec, 0, [0])
    assert np.all((f >= 0.9) & (f <= 1.1)) and f[0, 0] != 1.5


def test_uniform_and_lognormal_distributions():
    n = 20000
    u = sample_factors(
        VarySpec(names=("m1",), lo=(0.5,), hi=(1.5,), paper_sample0=False), 1, np.arange(n)
    )
    assert abs(np.mean(u) - 1.0) < 0.01 and abs(np.var(u) - 1 / 12) < 0.003
    lo, hi = 0.5, 2.0
    g = sample_factors(
        VarySpec(names=("mu",), lo=(lo,), hi=(hi,), dist="lognormal", paper_sample0=False),
        1,
        np.arange(n),
    )[:, 0]
    q = np.quantile(g, [0.025, 0.5, 0.975])
    np.testing.assert_allclose(q, [lo, np.sqrt(lo * hi), hi], rtol=0.03)


def test_perturbed_plant_is_scale_plant():
    import jax.numpy as jnp

    from ehaarm._model import Plant, plant_to_dict, scale_plant

    f = np.array([1.2, 0.8, 1.1, 0.9, 1.3, 0.7, 1.05, 1.4])
    a = plant_to_dict(perturbed_plant(DEFAULT_VARY, jnp.asarray(f)))
    b = plant_to_dict(scale_plant(Plant(), dict(zip(DEFAULT_VARY, f))))
    assert a["end_stops"] == b["end_stops"] and a["end_stops"] is not None
    for k in ("hydraulics", "valve", "sensors"):  # the paper's plant: none of them
        assert a[k] is None and b[k] is None
    for k in a.keys() - {"end_stops", "hydraulics", "valve", "sensors"}:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-15, err_msg=k)


# ----------------------------------------------------------------------------- accuracy
@functools.cache
def _numpy_reference_rms(factors: tuple) -> np.ndarray:
    """RMS error [deg] of the independent NumPy TBC loop (tests/reference.py) by solve_ivp
    on the plant of ``factors``, sim-uncertain, 20 mA, 1 s."""
    import ehaarm as ea

    from .reference import numpy_loop_for, scipy_rollout

    sc = ea.get_scenario("sim-uncertain")
    plant = perturbed_plant(DEFAULT_VARY, np.asarray(factors))
    loop, y0 = numpy_loop_for(ea.tbc(), plant, sc.demand(), sc.q0(), 20.0)
    r = scipy_rollout(loop, y0, 1.0, 0.01, rtol=1e-7, atol=1e-9)
    assert r.status == OK
    e = loop.signals(r.ts, r.y)["e"]
    assert np.max(np.abs(e)) * 180 / np.pi < 60  # the run is meaningful, not trivial
    return np.sqrt(np.mean(e**2, axis=0)) * 180 / np.pi


@pytest.mark.parametrize("method", ["rk4", "ck45"])
def test_fast_loop_matches_independent_numpy_scipy_tbc(method):
    """The batch's TBC loop at a fine step against the independent NumPy closed loop of
    tests/reference.py (arccos force arm, closed-form alpha1dot, complex-step alpha2dot) by
    solve_ivp (its own error on the RMS: about 1e-6 deg)."""
    cfg = SweepConfig(
        controllers=("tbc",),
        samples=1,
        chunk=1,
        block=1,
        t1=1.0,
        solver=FastSolver(dt=2.5e-4, dtype="float64", method=method),
        vary=VarySpec(paper_sample0=False),
    )
    from ehaarm._studies._robustness import BatchRunner

    fac = sample_factors(cfg.vary, 3, [1])
    res = BatchRunner(cfg, "tbc")(fac)
    assert np.all(res["status"] == OK)
    rms = _numpy_reference_rms(tuple(float(x) for x in fac[0]))
    np.testing.assert_allclose(res["rms_e"][0], rms, atol=2e-4)


@pytest.mark.parametrize("method", ["rk4", "ck45"])
@pytest.mark.parametrize("umax", [0.5, 2.0])
def test_fast_loop_stops_at_the_envelope_violation_the_adaptive_solver_finds(umax, method):
    """Starved of current, the TBC rests on its stops until the shrinking envelope closes
    on it near t = 1.4 s: the stage loop must
    report it and stop within a few steps of the event that diffrax's adaptive solver
    locates (fast t_stop is the start of the step whose stage states first leave)."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from ehaarm._registry import make_controller
    from ehaarm._simulate import ENVELOPE, get_scenario, simulate
    from ehaarm._studies._robustness import fast_rollout

    sc = get_scenario("sim-uncertain")
    ctrl, plant, dem, q0 = make_controller("tbc"), sc.plant(), sc.demand(), sc.q0()
    with jax.enable_x64(True):
        ref = simulate(plant, ctrl, dem, q0, t1=2.0, umax=umax)
        solver = FastSolver(dt=2.5e-4, dtype="float64", method=method)
        # (the saturation an argument: both values share one program per method)
        _, status, t_stop = eqx.filter_jit(fast_rollout)(
            plant, ctrl, dem, q0, jnp.asarray(umax), 2.0, solver
        )
    assert int(ref.status) == ENVELOPE and int(status) == ENVELOPE
    assert 1.0 < float(ref.t_stop) < 1.8
    # at most 4 steps early, never late
    assert float(ref.t_stop) - 1e-3 <= float(t_stop) <= float(ref.t_stop)


@pytest.mark.parametrize("method", ["rk4", "ck45"])
def test_fixed_step_tableaux_are_fourth_order_with_their_stability_interval(method):
    """Run each stage table on y' = z y in NumPy, the way fast_rollout reads it: the
    one-step factor R(z) must match exp(z) to fourth order (R - e^z = O(z^5)), and its
    stability interval on the negative real axis must be the documented one."""
    from ehaarm.sweep import METHODS

    rows = np.array(METHODS[method].rows)

    def r(z):
        y, ys, acc = 1.0, 1.0, 0.0
        for _c, b, a, _ in rows:
            k = z * ys
            if method == "ck45":
                acc = a * acc + k
                ys = ys + b * acc
            else:
                acc = acc + b * k
                ys = y + a * k
        return ys if method == "ck45" else y + acc

    for z in (1e-1, 5e-2):
        # the z^5 term of R - e^z: RK4's is -1/120, ck45's is bounded too
        assert abs(r(z) - np.exp(z)) < 0.05 * z**5
    xs = np.linspace(0.0, -16.0, 160001)
    limit = xs[np.argmax([abs(r(x)) > 1 + 1e-12 for x in xs])]
    assert limit == pytest.approx({"rk4": -2.785, "ck45": -4.657}[method], abs=2e-3)
    # the stage times are those of the states the stages are evaluated at
    if method == "ck45":
        # c_s = sum of the effective weights of the earlier stages
        c = [0.0]
        for i in range(1, len(rows)):
            # Y_i = y + h sum_j w_ij k_j; evaluate on y' = 1 (k = 1): Y_i - y = c_i h
            acc, ys = 0.0, 0.0
            for a_, b_ in zip(rows[:i, 2], rows[:i, 1]):
                acc = a_ * acc + 1.0
                ys = ys + b_ * acc
            c.append(ys)
        np.testing.assert_allclose(rows[:, 0], c, atol=1e-12)
    np.testing.assert_allclose(rows[:, 3], list(rows[1:, 0]) + [1.0], atol=1e-12)


@pytest.mark.parametrize("stages", [3, 6, 10])
def test_chebyshev_rows_give_the_rkc_polynomial_second_order_and_damped_stability(stages):
    """rkcS: the stage rows run on y' = z y (as fast_rollout reads them) must give the RKC
    stability polynomial a_s + b_s T_s(w0 + w1 z) of Sommeijer et al. (computed here from
    NumPy's Chebyshev series, not from the rows' recurrences), agree with exp(z) to second
    order, and stay within |R| <= 1 down to z = -0.6 s^2 (the interval grows as ~0.65 s^2)."""
    from numpy.polynomial import chebyshev as C

    from ehaarm._studies._robustness import rkc_rows

    rows = np.array(rkc_rows(stages))
    assert rows.shape == (stages, 7)

    def r(z):
        y = ys = acc = 1.0
        f0 = None
        for _c, cy, cp, cpp, ck, cf0, _ in rows:
            k = z * ys
            f0 = k if f0 is None else f0
            acc, ys = ys, cy * y + cp * ys + cpp * acc + ck * k + cf0 * f0
        return ys

    s, eps = stages, 2 / 13
    ts = np.zeros(s + 1)
    ts[s] = 1.0  # T_s as a Chebyshev series
    w0 = 1 + eps / s**2
    t0, d1, d2 = C.chebval(w0, ts), C.chebval(w0, C.chebder(ts)), C.chebval(w0, C.chebder(ts, 2))
    w1, b_s = d1 / d2, d2 / d1**2
    for z in (-0.3, -2.0, -0.5 * s**2):
        np.testing.assert_allclose(r(z), 1 - b_s * t0 + b_s * C.chebval(w0 + w1 * z, ts), atol=1e-9)
    for z in (1e-2, 5e-3):
        err = abs(r(z) - np.exp(z))
        assert 1e-3 * z**3 < err < 0.2 * z**3  # exactly second order
    zs = -np.linspace(0.0, 0.6 * s**2, 4001)
    assert max(abs(r(z)) for z in zs) <= 1.0 + 1e-12
    # the stage times are those of the rows' own consistency: c_{j+1} = Y_{j+1}'s time
    np.testing.assert_allclose(rows[1:, 0], rows[:-1, 6], atol=1e-12)
    assert rows[0, 0] == 0.0 and abs(rows[-1, 6] - 1.0) < 1e-12


# ----------------------------------------------------------------------------- batching
def test_chunk_size_does_not_change_results(ref_run, tmp_path):
    cfg, _, ref = ref_run
    other = SweepConfig(chunk=7, **SMALL)
    run_sweep(other, tmp_path, progress=False)
    _same(ref, load_results(tmp_path, other))
    r = ref["pid"]
    np.testing.assert_array_equal(r["index"], np.arange(7))
    np.testing.assert_array_equal(r["factors"], sample_factors(cfg.vary, cfg.seed, np.arange(7)))


def test_two_devices_give_identical_results(ref_run, tmp_path, cache):
    cfg, _, ref = ref_run
    env = _env(cache)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    p = _cli(
        [
            "--controller",
            "pid",
            "--samples",
            "7",
            "--t1",
            "1",
            "--chunk",
            "3",
            "--block",
            "2",
            "--cpu-workers",
            "0",
            "--out",
            str(tmp_path),
            "--no-progress",
        ],
        env,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert "2 device(s)" in p.stderr
    # every sample is computed by the same per-device program: bitwise equal
    _same(ref, load_results(tmp_path, cfg))


@pytest.mark.slow  # two processes, each compiling the sweep
def test_two_processes_with_jax_distributed_give_identical_results(ref_run, tmp_path, cache):
    """Two processes joined by jax.distributed (the multi-host path, here on one machine):
    each computes and writes its own chunks, process 0 collects them."""
    import socket

    cfg, _, ref = ref_run
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = [
        "sweep",
        "--controller",
        "pid",
        "--samples",
        "7",
        "--t1",
        "1",
        "--chunk",
        "3",
        "--block",
        "2",
        "--cpu-devices",
        "1",
        "--cpu-workers",
        "0",
        "--out",
        str(tmp_path),
        "--no-progress",
        "--coordinator",
        f"127.0.0.1:{port}",
        "--num-processes",
        "2",
    ]
    env = _env(cache)
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "ehaarm._cli._main", *args, "--process-id", str(i)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in (0, 1)
    ]
    try:
        outs = [p.communicate(timeout=300) for p in procs]
    except subprocess.TimeoutExpired:
        for p in procs:
            p.kill()
        raise AssertionError(f"timed out: {[p.communicate()[1][-1500:] for p in procs]}") from None
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-2000:]
    assert "PID: 6 random samples + the paper's case" in outs[0][0]  # process 0 prints the summary
    assert outs[1][0] == ""  # process 1 only computes its chunks
    # chunks 0 and 2 belong to process 0, chunk 1 to process 1; results as one process
    assert sorted(p.name for p in (tmp_path / "chunks").glob("pid_*.npz")) == [
        "pid_000000.npz",
        "pid_000001.npz",
        "pid_000002.npz",
    ]
    _same(ref, load_results(tmp_path, cfg))


@pytest.mark.slow  # two sweeps in worker processes, each compiling its own program
def test_worker_processes_give_the_same_results_for_any_worker_count(tmp_path):
    """Pinned worker processes (the CPU default of the CLI): every block is computed by the
    same single-device program, so one worker and two agree bitwise, for every chunk."""
    cfg = SweepConfig(controllers=("pid", "tbc"), samples=10, chunk=5, block=2, t1=1.0)
    run_sweep(cfg, tmp_path / "w1", progress=False, workers=1)
    run_sweep(cfg, tmp_path / "w2", progress=False, workers=2)
    one, two = load_results(tmp_path / "w1", cfg), load_results(tmp_path / "w2", cfg)
    _same(one, two)
    assert np.all(one["tbc"]["status"] == 0) and np.all(np.isfinite(one["tbc"]["rms_e"]))


@pytest.mark.slow  # a real SIGKILL; the default suite resumes after a fault: test_faults.py
def test_sigkill_and_resume_give_the_uninterrupted_results(tmp_path, cache):
    cfg = SweepConfig(controllers=("pid",), samples=12, chunk=2, block=2, t1=2.0)
    ref_dir = tmp_path / "ref"
    run_sweep(cfg, ref_dir, progress=False, workers=2)  # as the CLI below
    ref = load_results(ref_dir, cfg)
    out = tmp_path / "killed"
    args = [
        "--controller",
        "pid",
        "--samples",
        "12",
        "--t1",
        "2",
        "--chunk",
        "2",
        "--block",
        "2",
        "--cpu-workers",
        "2",
        "--out",
        str(out),
    ]
    env = _env(cache)
    proc = subprocess.Popen(
        [sys.executable, "-m", "ehaarm._cli._main", "sweep", *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        t0 = time.time()
        while not list((out / "chunks").glob("pid_*.npz")) and time.time() - t0 < 240:
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    done = sorted(p.name for p in (out / "chunks").glob("pid_*.npz"))
    assert 1 <= len(done) < 6, done
    assert not (out / "summary.json").exists()
    p = _cli([*args, "--resume"], env, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = load_results(out, cfg)
    _same(ref, res)
    np.testing.assert_array_equal(res["pid"]["index"], np.arange(12))
    assert json.loads((out / "summary.json").read_text())["pid"]["samples"] == 12


def test_resume_refuses_other_settings_and_fresh_run_refuses_used_folder(ref_run, cache, capsys):
    _, out, _ = ref_run
    base = [
        "sweep",
        "--controller",
        "pid",
        "--samples",
        "7",
        "--t1",
        "1",
        "--block",
        "2",
        "--cpu-workers",
        "2",
        "--out",
        str(out),
    ]
    assert main(base + ["--chunk", "3"]) == 2  # folder in use, no --resume
    assert main(base + ["--chunk", "3", "--seed", "1", "--resume"]) == 2
    assert "settings differ" in capsys.readouterr().err


def test_resume_refusal_on_a_bench_scenario_is_one_line(tmp_path, capsys):
    """A --resume of other settings on a sampled scenario, whose TBC takes the shipped bench
    gains with a note: the refusal is the only line (the note waits for the work)."""
    import json

    from ehaarm import OutputFolder
    from ehaarm._studies._robustness._store import SWEEP_FILES

    out = tmp_path / "sw"
    OutputFolder(out, "sweep", SWEEP_FILES).record()  # a sweep's folder
    (out / "sweep.json").write_text(
        json.dumps({"schema_version": 3, "settings": {"scenario": "other"}})
    )
    argv = ["sweep", "--scenario", "bench-b", "--controller", "tbc", "--samples", "2"]
    assert main([*argv, "--resume", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "settings differ" in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize(
    "extra",
    [
        ["--vary", "m1=2:1"],
        ["--vary", "zz=0.5:1.5"],
        ["--vary", "m1=a:b"],
        ["--vary", "m1=0:1"],
        ["--vary", "m1=0.5:1.5", "--vary", "m1=0.7:1.2"],
        ["--dist", "gauss"],
        ["--dist", "lognormal", "--vary", "mf=0:1"],
        ["--samples", "0"],
        ["--chunk", "x"],
        ["--block", "0"],
        ["--controller", "lqr"],
        ["--dtype", "float16"],
        ["--cpu-devices", "0"],
        ["--cpu-devices", "many"],
        ["--cpu-workers", "-1"],
        ["--cpu-workers", "two"],
        ["--dt", "3e-4"],
        ["--umax", "-1"],
        ["--scenario", "bench-a", "--dt", "1/700"],  # the 5 ms hold is not whole steps
        ["--scenario", "nope"],
        ["--t1", "0.015"],
        ["--seed", "-1"],
        ["--process-id", "2", "--num-processes", "2"],
        ["--method", "euler"],
        ["--method", "rkc1"],
        ["--dt", "1/0"],
        ["--dt", "3e-3"],
    ],
)
def test_bad_options_exit_2(extra, tmp_path, capsys):
    assert main(["sweep", "--out", str(tmp_path / "o"), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ehaarm sweep: error:") and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- summary
def test_summary_excludes_failures_and_counts_them():
    rng = np.random.default_rng(0)
    n = 40
    status = np.full(n, OK)
    status[[3, 7]] = NONFINITE
    status[[12]] = ENVELOPE  # a violating sample that also saturated (12 % 4 == 0)
    r = {
        "index": np.arange(n),
        "factors": rng.uniform(0.5, 1.5, (n, 2)),
        "status": status,
        "steady_max_e": rng.uniform(0, 1, (n, 2)),
        "rms_e": rng.uniform(0, 1, (n, 2)),
        "peak_u": rng.uniform(0, 20, (n, 2)),
        "peak_u_cmd": rng.uniform(0, 40, (n, 2)),
        "sat_frac": np.where(np.arange(n) % 4 == 0, 0.2, 0.0),
        "u2_int": rng.uniform(0, 9, (n, 2)),
        "min_margin": rng.uniform(0, 1, n),
        "envelope_held": np.arange(n) % 5 != 0,
        "t_violation": np.full(n, np.inf),
        "t_contact": rng.uniform(0, 1, (n, 2)),
        "t_stop": np.full(n, 20.0),
    }
    r["steady_max_e"][3] = 1e9  # a failed sample's garbage must not reach the statistics
    r["rms_e"][:, 0] = 3.0 * r["factors"][:, 1] + 0.01 * rng.normal(size=n)
    s = summarize({"x": r}, ("a", "b"))["x"]
    ok = status == OK
    assert s["failures"] == 2 and s["status"]["PPC envelope violated"] == 1
    m = s["metrics"]["steady |e1|"]
    assert m["median"] == pytest.approx(np.median(r["steady_max_e"][ok, 0]))
    assert m["p95"] == pytest.approx(np.percentile(r["steady_max_e"][ok, 0], 95))
    # worked out by hand: 38 judged samples (40 less 2 failures); saturated: the 10 multiples
    # of 4, the violating sample 12 among them; held: the 32 indices not divisible by 5, less
    # 3 and 7 (failed) and 12 (violated)
    assert s["envelope_held_rate"] == pytest.approx(29 / 38)
    assert s["saturation_rate"] == pytest.approx(10 / 38)
    assert s["metrics"]["rms e1"]["driver"] == "b"
    # with sample 0 as the paper's case it leaves every rate: held 29 of 37 (0 is ok but
    # not held, 0 % 5 == 0; it saturated, 0 % 4 == 0), saturated 9 of 37, failed 2 of 39;
    # the intervals as scipy's beta quantiles give them
    from scipy.stats import beta

    p = summarize({"x": r}, ("a", "b"), paper_sample=True, confidence=0.9)["x"]
    for key, k, n_ in (("envelope_held", 29, 37), ("saturation", 9, 37), ("failure", 2, 39)):
        assert (p[f"{key}_of"]["k"], p[f"{key}_of"]["n"]) == (k, n_)
        assert p[f"{key}_rate"] == pytest.approx(k / n_)
        lo, hi = p[f"{key}_ci"]
        assert lo == pytest.approx(beta.ppf(0.05, k, n_ - k + 1), rel=1e-12)
        assert hi == pytest.approx(beta.ppf(0.95, k + 1, n_ - k), rel=1e-12)
    assert p["paper_case"]["status"] == "ok" and p["random_samples"] == 39
    assert 0 not in [w["sample"] for w in p["worst"]] and len(p["worst"]) == 5
    margins = [w["min_margin"] for w in p["worst"]]
    assert margins == sorted(r["min_margin"][1:])[:5]
    text = format_summary({"x": p}, "/tmp/sw")
    assert "ehaarm simulate --from-sweep /tmp/sw --sample" in text and "of 37" in text


def test_outputs_written(ref_run):
    _, out, ref = ref_run
    for f in (
        "summary.txt",
        "summary.json",
        "dist.png",
        "drivers.png",
        "results_pid.npz",
        "results.parquet",
        "sweep.json",
    ):
        assert (out / f).is_file(), f
    s = json.loads((out / "summary.json").read_text())["pid"]
    # sample 0 is the paper's case: reported on its own, not in the random samples' counts
    assert s["samples"] == 7 and s["random_samples"] == 6 and sum(s["status"].values()) == 6
    assert s["paper_case"]["sample"] == 0


def test_parquet_table_loads_in_pandas(ref_run):
    """One row per sample and controller, the same numbers as the .npz results."""
    import pandas as pd

    _, out, ref = ref_run
    ref = ref["pid"]
    df = pd.read_parquet(out / "results.parquet")
    assert (
        len(df) == 7 and list(df["sample"]) == list(range(7)) and set(df["controller"]) == {"pid"}
    )
    np.testing.assert_array_equal(df["rms_e_2"].to_numpy(), ref["rms_e"][:, 1])
    np.testing.assert_array_equal(df["min_margin"].to_numpy(), ref["min_margin"])
    names = [c for c in df.columns if c.startswith("factor_")]
    np.testing.assert_array_equal(df[names].to_numpy(), ref["factors"])
    assert set(df["status"]) <= {
        "ok",
        "PPC envelope violated",
        "solver failure",
        "non-finite state",
    }


# ----------------------------------------------------------------------------- notebook
@pytest.mark.slow  # the whole notebook in a subprocess, about 50 s
def test_notebook_runs(tmp_path, cache):
    import jupytext

    nb_path = ROOT / "notebooks" / "robustness_sweep.py"
    nb = jupytext.read(nb_path)
    assert sum(c.cell_type == "code" for c in nb.cells) >= 4
    env = _env(cache)
    env.update(
        EHAARM_NB_SAMPLES="4",
        EHAARM_NB_T1="1",
        EHAARM_NB_CONTROLLERS="pid",
        EHAARM_NB_OUT=str(tmp_path / "nb"),
        EHAARM_NB_RADII="0.2,0.4",
        EHAARM_NB_SOBOL_N="2",
        MPLBACKEND="Agg",
    )
    p = subprocess.run(
        [sys.executable, str(nb_path)], env=env, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert "sample 0 (paper IV-C case)" in p.stdout
    assert (tmp_path / "nb" / "summary.json").is_file()
    assert (tmp_path / "nb" / "degradation" / "degradation.json").is_file()
    assert (tmp_path / "nb" / "sobol" / "sobol.json").is_file()
    assert "fixed-step metrics equal the sweep's: True" in p.stdout


@pytest.mark.parametrize("what", ["w0", "gains"])
def test_bad_w0_or_gains_writes_nothing(what, tmp_path, capsys):
    bad = tmp_path / ("w0.npz" if what == "w0" else "g.json")
    bad.write_bytes(b"junk" if what == "w0" else b'{"gains": {"C9": 1.0}}')
    rc = main(
        [
            "sweep",
            "--controller",
            "annc",
            "--samples",
            "2",
            "--t1",
            "0.1",
            f"--{what}",
            str(bad),
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert rc == 2 and capsys.readouterr().err.count("\n") == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # two compiles: with the slow tests (CI runs them)
def test_sweep_runs_the_sampled_bench_scenarios(tmp_path, capsys):
    """bench-b (5 ms zero-order hold) in the fast loop: the TBC on the shipped bench gains by
    default, said once; sample 1's metrics equal a replay on the same engine."""
    out = tmp_path / "bb"
    code = main(
        [
            "sweep",
            "--scenario",
            "bench-b",
            "--controller",
            "tbc",
            "--samples",
            "3",
            "--t1",
            "0.3",
            "--block",
            "3",
            "--cpu-workers",
            "0",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert code == 0, err
    assert err.count("shipped bench gain sets") == 1
    st = json.loads((out / "sweep.json").read_text())["settings"]
    assert st["scenario"] == "bench-b" and st["gains"] == "bench"
    import hashlib

    import ehaarm.sweep as sw
    from ehaarm._control._gains import bench_gains, bench_gains_path, get_gains

    digest = hashlib.sha256(bench_gains_path("tbc").read_bytes()).hexdigest()
    assert st["bench_gains_sha256"] == {"tbc": digest}
    ctrl = sw.config_from_folder(out)[0].controller("tbc")
    for k, v in bench_gains("tbc").items():  # the TBC ran on its own shipped set
        np.testing.assert_allclose(np.asarray(get_gains(ctrl)[k]), v, rtol=1e-12, err_msg=k)
    rep = sw.replay_sample(out, 1)
    assert rep.equal()


def test_the_command_writes_what_the_library_computes(ref_run, tmp_path, capsys):
    """``ehaarm sweep`` is a thin layer over :func:`run_sweep`: with the settings of the
    reference run, its chunks hold the same metrics bitwise, its summary.json is the library's
    and it prints the library's summary text."""
    cfg, ref_out, ref = ref_run
    argv = ["sweep", "--controller", "pid", "--samples", "7", "--t1", "1", "--chunk", "3"]
    argv += ["--block", "2", "--cpu-devices", "1", "--cpu-workers", "0", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    _same(ref, load_results(tmp_path, cfg))
    ours = json.loads((tmp_path / "summary.json").read_text())
    assert ours == json.loads((Path(ref_out) / "summary.json").read_text())
    assert format_summary(ours, str(tmp_path)) in capsys.readouterr().out


def test_default_blocks_per_controller_and_their_record():
    """block None: each built-in controller its own default (at most the samples), any other
    controller 128; the record holds the blocks it resolved to, and a mapping or a number
    given is checked and kept."""
    from ehaarm import PID
    from ehaarm._studies._robustness._config import DEFAULT_BLOCK, DEFAULT_BLOCKS

    cfg = SweepConfig(controllers=("pid", "tbc", "annc", ("mine", PID())), samples=2000)
    assert [cfg.block_of(k) for k in cfg.labels] == [512, 512, 256, 128]
    assert (DEFAULT_BLOCKS["tbc"], DEFAULT_BLOCKS["annc"], DEFAULT_BLOCK) == (512, 256, 128)
    assert cfg.to_dict()["block"] == {"pid": 512, "tbc": 512, "annc": 256, "mine": 128}
    small = SweepConfig(controllers=("tbc", "annc"), samples=300)
    assert small.to_dict()["block"] == {"tbc": 300, "annc": 256}
    given = SweepConfig(controllers=("tbc", "annc"), samples=300, block={"annc": 8, "tbc": 16})
    assert (given.block_of("tbc"), given.block_of("annc")) == (16, 8)
    assert SweepConfig(controllers=("tbc",), samples=300, block=32).to_dict()["block"] == 32
    for bad in ({"tbc": 8}, {"tbc": 8, "annc": 0}, {"tbc": 8, "annc": 8, "pid": 8}, 0, 70_000):
        with pytest.raises(SpecError) as err:
            SweepConfig(controllers=("tbc", "annc"), samples=300, block=bad)
        assert err.value.field == "block"


def test_resume_with_the_default_block_takes_the_folders_own(ref_run, tmp_path):
    """A folder swept with another block (an explicit one, or an earlier default): a resume
    with the default blocks (None, --block auto) continues it with the recorded block and
    gives the uninterrupted results; a fresh run would record the default."""
    cfg, ref_out, ref = ref_run
    out = tmp_path / "resumed"
    shutil.copytree(ref_out, out)
    (out / "chunks" / "pid_000001.npz").unlink()
    (out / "summary.json").unlink()
    auto = SweepConfig(chunk=3, **{**SMALL, "block": None})  # the command line's --block auto
    assert auto.to_dict()["block"] == {"pid": 7}
    # in this process, on the reference run's one device (the CLI's --cpu-devices 1 fails
    # where an earlier test of the same process has already made two)
    run_sweep(auto, out, resume=True, progress=False, devices=jax.local_devices()[:1])
    _same(ref, load_results(out, cfg))
    assert json.loads((out / "sweep.json").read_text())["settings"]["block"] == 2
