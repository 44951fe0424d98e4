"""`ehaarm reproduce --quick` end to end: trajectories, figures, claims.json, REPORT.md."""

import json
import math
import re
import threading
import time

import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm as ea
import ehaarm._cli._reproduce as CLI
import ehaarm._compute as COMPUTE
import ehaarm._simulate._run as RUN
import ehaarm._simulate._scenarios as S
import ehaarm._studies._paper._report as REPORT
import ehaarm._studies._paper._reproduce as R
from ehaarm._cli._main import main
from ehaarm._errors import EhaarmError
from ehaarm._io import load_trajectory
from ehaarm._simulate import REAL_EFFECTS, SCENARIOS
from ehaarm._studies._paper._report import ESTIMATES, FIGURES, PRESSURES
from ehaarm._studies._paper._reproduce import (
    REAL_RUNS,
    RUNS,
    _label,
    ablation_label,
    reproduce,
)

K = 100 * math.pi / 180  # the envelope's k


@pytest.mark.slow  # 27 runs, sharing 9 programs: 2-3 min on 2 cores
def test_reproduce_quick(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    res = []

    def spy(*args, **kw):  # the CLI's run, keeping its result (the scorer's trajectories)
        res.append(reproduce(*args, **kw))
        return res[0]

    monkeypatch.setattr(CLI, "reproduce", spy)
    case = ("bench-b-real", "tbc")
    monkeypatch.setattr(R, "ABLATION", (case,))  # one ablation case keeps the test short
    # and two of its effects (Scenario.ablation over all of them: tests/test_sensors_delay.py)
    effects = {k: REAL_EFFECTS[k] for k in ("supply pressure", "sensors")}
    monkeypatch.setattr(S, "REAL_EFFECTS", effects)
    assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    log = capsys.readouterr().out
    # the ablation's variants with the bench sets, then with the realistic bench's and its
    # own "none" (with the bench sets that is a run of RUNS)
    n = len(RUNS) + len(REAL_RUNS) + len(effects) + len(effects) + 1
    assert log.count(f"/{n}]") == n == 15 + 7 + 2 + 3
    claims = json.loads((out / "claims.json").read_text())
    assert [c["id"] for c in claims] == [1, 2, 3, 4, 5, 6]
    for c in claims:
        assert c["reproduced"] in (True, False, None) and c["text"] and c["paper_section"]
        assert c["statements"] and all(s["quote"] and "holds" in s for s in c["statements"])
    for fname, *_ in FIGURES + ESTIMATES + PRESSURES:
        assert (out / fname).stat().st_size > 10_000
    for sc, ctrl, gset, *variant in RUNS + REAL_RUNS:
        arrays, meta = load_trajectory(out / f"{_label(sc, ctrl, gset, *variant)}.npz")
        assert meta["scenario"] == sc and meta["controller"] == ctrl
        assert "law_F" not in arrays  # the scorer's extra keys stay out of the files
        # from the default start every run keeps both joints within their ranges, less
        # the end stops' penetration bound of 0.5 deg (the start-up transients included)
        bound = 0.5
        q = np.degrees(arrays["q"])
        assert np.all(q >= np.array([29.84, 47.85]) - bound), (sc, ctrl, q.min(0))
        assert np.all(q <= np.array([115.76, 135.92]) + bound), (sc, ctrl, q.max(0))
    report = (out / "REPORT.md").read_text()
    assert "| sim-uncertain | TBC |" in report and "## Claims" in report
    # the realistic bench: claim 6 re-scored on the -real runs, and the ablation
    real = json.loads((out / "bench_real.json").read_text())
    assert [s["quote"] for s in real["claim"]["statements"]] == [
        s["quote"] for s in claims[5]["statements"]
    ]
    assert real["options"] == SCENARIOS["bench-b-real"].options
    rows = real["ablation"]["bench-b-real:tbc"]
    assert list(rows) == ["all effects"] + [f"without {e}" for e in effects] + ["none"]
    # and again with the sets tuned on the realistic bench
    assert list(real["ablation"]["bench-b-real:tbc:real"]) == list(rows)
    assert [s["quote"] for s in real["claim_real_gains"]["statements"]] == [
        s["quote"] for s in claims[5]["statements"]
    ]
    for v in rows:
        _, meta = load_trajectory(out / f"{ablation_label(case, v, 'real')}.npz")
        assert meta["gain_set"] == "real" and meta.get("ablation") == (
            v if v != "all effects" else None
        )
    assert all(s["id"] == f"S6.{k}" for k, s in enumerate(real["claim"]["statements"], 1))
    assert "bench-b-real TBC" in json.dumps(real["claim"]) and "bench-b TBC" not in json.dumps(
        real["claim"]
    )
    for v, row in rows.items():
        _, meta = load_trajectory(out / f"{ablation_label(case, v)}.npz")
        assert row["envelope_held"] == meta["summary"]["envelope_held"]
        assert meta.get("ablation") == (v if v.startswith("without") else None)
        # each variant's plant has exactly the options left on (None: off)
        plant = meta["plant"]
        on = {k for k in ("hydraulics", "valve", "sensors") if plant.get(k) is not None}
        on |= {"delay"} if plant["delay_s"] > 0 else set()
        want = {"hydraulics", "valve", "sensors", "delay"} if v != "none" else set()
        want -= {
            "without supply pressure": {"hydraulics"},
            "without valve dynamics": {"valve"},
            "without command delay": {"delay"},
            "without sensors": {"sensors"},
        }.get(v, set())
        assert on == want, (v, plant)
    assert "## The realistic bench" in report and "### Claim 6 on the realistic bench" in report
    assert "### Claim 6" in report and "| S6.1 |" in report
    # the law's terms, re-evaluated on the saved grid, against independent computations
    trajs = res[0].trajs
    assert "law_F" not in trajs["sim-pid_pid"]
    for label in ("sim-tbc_annc", "bench-b_annc", "sim-uncertain_tbc"):
        tr = trajs[label]
        assert tr["law_F"].shape == tr["e"].shape and np.isfinite(tr["law_c2z2"]).all()
        rho = tr["bound_hi"] / K
        s = tr["e"] / rho
        z1 = np.log1p(s / K) - np.log1p(-s / K)
        r = 2 * K / ((K - s) * (s + K) * rho)
        np.testing.assert_allclose(tr["law_rz1"], -r * z1, rtol=1e-6, atol=1e-9)
        if "F_hat" in tr:
            np.testing.assert_allclose(tr["law_F"], tr["F_hat"], rtol=1e-9, atol=1e-9)


def test_the_plan_is_the_studys_runs(tmp_path):
    plan = R.plan_runs()
    labels = [r.label for r in plan]
    # the ablation with each gain set; with the bench sets its "none" is a run of RUNS
    want = [
        (g, v)
        for g in ("bench", "real")
        for sc, _ in R.ABLATION
        for v in SCENARIOS[sc].ablation()
        if v != "none" or g == "real"
    ]
    assert len(set(labels)) == len(labels) == len(RUNS) + len(REAL_RUNS) + len(want)
    assert labels[: len(RUNS + REAL_RUNS)] == [_label(*run) for run in RUNS + REAL_RUNS]
    assert [(r.gain_set, r.variant) for r in plan[len(RUNS + REAL_RUNS) :]] == want
    for r in plan:
        shipped = {"bench": "paper", "real": "real"}.get(r.gain_set)
        assert r.gains == (None if shipped is None else R.bench_gains(r.controller, shipped))
    # the two sets differ, and each is its own file
    assert R.bench_gains("tbc", "real") != R.bench_gains("tbc")
    assert R.bench_gains_path("tbc", "real").name == "real_bench_gains_tbc.json"
    with pytest.raises(EhaarmError, match="no bench gain sets for plant"):
        R.bench_gains_path("tbc", "elsewhere")
    # a gains file replaces the set of every run it applies to, but the paper-gains references
    g = tmp_path / "g.json"
    g.write_text('{"gains": {"C3": [100.0, 100.0]}}')
    for r in R.plan_runs(gains=g):
        user = r.controller != "pid" and not r.label.endswith("_paper-gains")
        assert (r.gain_set == "user") == user and (r.gains == {"C3": [100.0, 100.0]}) == user


def _tiny_study(monkeypatch):
    """The study cut to one run (sim-pid, PID), without the realistic bench, its ablation
    and the figures: the command's machinery at the cost of one compilation."""
    monkeypatch.setattr(R, "RUNS", (("sim-pid", "pid", "paper"),))
    monkeypatch.setattr(R, "REAL_RUNS", ())
    monkeypatch.setattr(R, "ABLATION", ())
    for name in ("FIGURES", "ESTIMATES", "PRESSURES"):
        monkeypatch.setattr(REPORT, name, ())


def _timeless(text: str) -> str:
    """``text`` without its wall and compile times, its count of programs built (a program
    another test built in this process is not built again) and of those loaded whole (an
    earlier run of the suite may have kept them)."""
    text = re.sub(r"; \d+ of them loaded whole, as an earlier run kept them", "", text)
    return re.sub(r"\d+(\.\d+)? s\b", "<t> s", re.sub(r"\d+ programs", "<n> programs", text))


def test_the_command_writes_what_the_library_returns(tmp_path, capsys, monkeypatch):
    _tiny_study(monkeypatch)
    cli, lib = tmp_path / "cli", tmp_path / "lib"
    assert main(["reproduce", "--quick", "--out", str(cli)]) == 0
    printed = capsys.readouterr().out.splitlines()
    logged = []
    res = reproduce(lib, quick=True, log=logged.append)
    names = [
        "REPORT.md",
        "bench_real.json",
        "claims.json",
        "ehaarm-manifest.json",
        "sim-pid_pid.npz",
    ]
    assert sorted(p.name for p in cli.iterdir()) == sorted(p.name for p in lib.iterdir()) == names
    manifest = json.loads((cli / "ehaarm-manifest.json").read_text())
    assert manifest["command"] == "reproduce"
    assert sorted(manifest["files"]) == [n for n in names if n != "ehaarm-manifest.json"]
    assert [r.label for r in res.plan] == ["sim-pid_pid"] and res.figures == []
    assert (cli / "claims.json").read_text() == R.claims_json(res.claims)
    assert (cli / "bench_real.json").read_text() == R.bench_real_json(
        res.real, res.ablation, res.real_tuned, res.limits
    )
    assert (lib / "REPORT.md").read_text() == res.report
    assert _timeless((cli / "REPORT.md").read_text()) == _timeless(res.report)
    assert "| sim-pid | PID |" in res.report and "## Claims" in res.report
    a, b = load_trajectory(cli / "sim-pid_pid.npz")[0], load_trajectory(lib / "sim-pid_pid.npz")[0]
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    # it prints the library's line per run, then what it wrote
    assert [_timeless(x) for x in printed[:-1]] == [_timeless(x) for x in logged]
    assert _timeless(printed[-1]) == _timeless(
        f"wrote {cli}/REPORT.md, claims.json, 0 figures, 1 trajectories in 0 s "
        "(1 programs built in 0 s, 0 s of it tracing and lowering)"
    )
    assert res.programs == 0 and res.compile_s == 0  # the command built the one program


def test_a_study_that_fails_part_way_changes_no_file(tmp_path, monkeypatch):
    """Every file is made before the first is written, and all are written together: a
    study that fails part way (here: while drawing its figures) leaves the folder of an
    earlier study as it was, its manifest included."""
    _tiny_study(monkeypatch)
    out = tmp_path / "out"
    first, second = [], []
    reproduce(out, quick=True, log=first.append)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def fail(*args):
        raise OSError(28, "No space left on device", str(out / "fig.png"))

    monkeypatch.setattr(R, "figure_files", fail)
    with pytest.raises(OSError):
        reproduce(out, quick=True, log=second.append)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # the second study said, before its work, that it replaces the first's files
    note = f"note: {out} holds an earlier reproduction; its files are replaced"
    assert note not in first and second[0] == note


def test_reproduce_refuses_bad_gains_before_writing(tmp_path, capsys):
    bad = tmp_path / "g.json"
    bad.write_text('{"gains": {"rho0": 1.5}}')
    assert main(["reproduce", "--quick", "--gains", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "rho0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_run_many_keeps_the_order_and_shares_one_compilation(monkeypatch):
    """Jobs on threads: results in the jobs' order, on_done once per job, a job's error
    raised; concurrent requests for one signature compile it once; runs on threads equal
    the same runs one after another, bitwise."""
    seen = []
    jobs = [lambda i=i: (time.sleep(0.05 * (3 - i)), i)[1] for i in range(4)]
    assert COMPUTE.run_many(jobs, threads=3, on_done=lambda i, r: seen.append((i, r))) == [
        0,
        1,
        2,
        3,
    ]
    assert sorted(seen) == [(i, i) for i in range(4)]

    def bad():
        raise EhaarmError("job failed")

    with pytest.raises(EhaarmError, match="job failed"):
        COMPUTE.run_many([bad, lambda: 1], threads=2)

    compiles = []

    def compile_kept(description, fn, args, **kw):
        compiles.append(threading.get_ident())
        time.sleep(0.2)  # long enough for the other threads to ask meanwhile
        return "executable", 0.1, False

    monkeypatch.setattr(COMPUTE, "compile_kept", compile_kept)
    program = COMPUTE.kept_jit(lambda x, y: x * y)
    args = (jnp.ones(2), 1.0)
    got = COMPUTE.run_many([lambda: program.compiled(*args)] * 4, threads=4)
    assert len(compiles) == 1 and len({id(g[0]) for g in got}) == 1
    assert sorted(g[1] > 0 for g in got) == [False, False, False, True]
    monkeypatch.undo()

    runs = [lambda n=n: RUN.run(SCENARIOS[n], "pid", t1=0.2) for n in ("sim-pid", "sim-tbc")]
    for a, b in zip(COMPUTE.run_many(runs, threads=2), [r() for r in runs]):
        np.testing.assert_array_equal(np.asarray(a.rollout.q), np.asarray(b.rollout.q))
        np.testing.assert_array_equal(np.asarray(a.signals.u), np.asarray(b.signals.u))


def test_run_many_starts_the_first_job_of_each_program_first():
    """With each job's program key, one thread starts the first job of each key before the
    others (then the rest in their order), and the results keep the jobs' order."""
    started = []
    jobs = [lambda i=i: (started.append(i), 10 * i)[1] for i in range(6)]
    keys = ["a", "a", "b", "a", "c", "b"]
    assert COMPUTE.run_many(jobs, threads=1, programs=keys) == [0, 10, 20, 30, 40, 50]
    assert started == [0, 2, 4, 1, 3, 5]


def test_program_key_tells_which_runs_share_a_program():
    """Equal keys where only data differ (end stops on or off, a supply, delay, pressure
    reading or gains), different ones for another controller, control mode, chambers or
    horizon; nothing is built (no compilation: the key of a new horizon costs nothing)."""
    key = RUN.program_key
    sim, bench = SCENARIOS["sim-tbc"], SCENARIOS["bench-b-real"]
    assert key(sim, "tbc", t1=0.3) == key(sim, "tbc", t1=0.3, end_stops=False)
    assert key(sim, "tbc", t1=0.3) == key(sim, "tbc", t1=0.3, gains={"C1": [2.0, 2.0]})
    assert key(sim, "tbc", t1=0.3) != key(sim, "pid", t1=0.3)
    assert key(sim, "tbc", t1=0.3) != key(sim, "tbc", t1=0.4)
    assert key(sim, "tbc", t1=0.3) != key(SCENARIOS["bench-b"], "tbc", t1=0.3)
    real = key(bench, "tbc", t1=0.3)
    assert real != key(SCENARIOS["bench-b"], "tbc", t1=0.3)  # chambers
    for kw in ({"supply_bar": 80.0, "rod_mm": 16.0}, {"delay": 0.01}, {"end_stops": False}):
        assert key(bench, "tbc", t1=0.3, **kw) == real, kw
    assert key(bench, "tbc", t1=0.3, pressure_reading="difference") == real


def test_hydraulic_limits_name_the_limit_a_run_met():
    """On constructed last moments of a run: at the rails with the rod at the flow limit
    (the speed the open valve passes, from the rated flow by hand) the flow binds; at the
    rails with a chamber at the supply the pressure binds; within the rails nothing does.
    Only the last LIMIT_WINDOW_S counts."""
    plant = SCENARIOS["bench-b-real"].plant()
    t = np.arange(0.0, 2.0, 0.01)
    n = len(t)
    q = np.tile(np.radians([70.0, 90.0]), (n, 1))
    l = np.asarray(ea.force_arm(plant.actuator, jnp.asarray(q[0])))
    alpha = 1 - np.pi * 0.016**2 / (4 * 4.91e-4)
    a_p, k = 4.91e-4, 4e-3 / 60 / np.sqrt(70e5 / 2)  # K_v at 20 mA, from the rating
    p_L = np.tile([5e5, -5e5], (n, 1))
    # joint 1 extends at its flow limit, joint 2 retracts at half of it
    v1 = k * np.sqrt((50e5 - p_L[0, 0]) / (a_p**2 + alpha * (alpha * a_p) ** 2))
    v2 = 0.5 * k * np.sqrt((p_L[0, 1] + alpha * 50e5) / (a_p**2 + alpha * (alpha * a_p) ** 2))
    qdot = np.tile([v1 / l[0], -v2 / l[1]], (n, 1))
    u = np.tile([20.0, -20.0], (n, 1))
    u[:-30, :] = 3.0  # within the rails before the window: it must not count
    p_b = np.tile([20e5, 30e5], (n, 1))
    traj = dict(t=t, q=q, qdot=qdot, p_L=p_L, u=u, p_b=p_b, p_a=p_L + alpha * p_b)
    lim = R.hydraulic_limits(traj, plant, 20.0)
    np.testing.assert_allclose(lim["window_s"], [1.49, 1.99], atol=1e-9)
    np.testing.assert_allclose(lim["rails"], [30 / 51, 30 / 51])
    np.testing.assert_allclose(lim["flow"], [1.0, 0.5], rtol=1e-6)
    assert lim["binds"] == ["flow", "rails"]
    traj["p_b"] = np.tile([20e5, 49.5e5], (n, 1))  # joint 2's annulus 0.5 bar below supply
    traj["p_a"] = p_L + alpha * traj["p_b"]
    lim = R.hydraulic_limits(traj, plant, 20.0)
    np.testing.assert_allclose(lim["pressure_bar"][1], 0.5, rtol=1e-9)
    assert lim["binds"] == ["flow", "pressure"]
    traj["u"] = np.full((n, 2), 3.0)
    assert R.hydraulic_limits(traj, plant, 20.0)["binds"] == ["none", "none"]
