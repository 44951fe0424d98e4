"""Nothing silently wrong, nothing lost: sweep folders bound to their settings, workers that
cannot fail quietly, outputs that cannot overwrite inputs or each other, all outputs or none,
and one-line errors for malformed input files and options."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ehaarm
import ehaarm.sweep as sw
from ehaarm._cli._main import main

SMALL = dict(scenario="sim-uncertain", controllers=("pid",), samples=4, t1=0.5, block=2, chunk=2)
SIM = ["simulate", "--scenario", "sim-tbc", "--controller", "pid", "--t1", "0.2"]


def _sweep(cfg, out, **kw):
    kw.setdefault("progress", False)
    kw.setdefault("log", lambda m: None)
    return sw.run_sweep(cfg, out, **kw)


def _one_line_exit(code, capsys, needle, want=2):
    err = capsys.readouterr().err
    assert code == want, err
    assert needle in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A finished small sweep (seed 0), copied by the tests that damage it."""
    out = tmp_path_factory.mktemp("sweep") / "s0"
    _sweep(sw.SweepConfig(**SMALL), out)
    return out


def _copy(done, tmp_path, name="s"):
    dst = tmp_path / name
    shutil.copytree(done, dst)
    return dst


def test_resume_without_settings_file_is_refused(done, tmp_path):
    out = _copy(done, tmp_path)
    (out / "sweep.json").unlink()
    with pytest.raises(ehaarm.EhaarmError, match="no sweep.json"):
        _sweep(sw.SweepConfig(**{**SMALL, "seed": 1}), out, resume=True)


def test_resume_with_truncated_settings_file_is_refused(done, tmp_path):
    out = _copy(done, tmp_path)
    text = (out / "sweep.json").read_text()
    (out / "sweep.json").write_text(text[: len(text) // 2])
    with pytest.raises(ehaarm.EhaarmError, match="not valid JSON.*cannot be checked"):
        _sweep(sw.SweepConfig(**SMALL), out, resume=True)


def test_chunk_of_another_sweep_is_refused(done, tmp_path):
    """A seed-1 folder with seed 0's chunk 1 copied in: the resume refuses it instead of
    returning seed 0's numbers under seed 1's settings."""
    cfg1 = sw.SweepConfig(**{**SMALL, "seed": 1})
    out = tmp_path / "s1"
    _sweep(cfg1, out)
    shutil.copy(done / "chunks" / "pid_000001.npz", out / "chunks" / "pid_000001.npz")
    with pytest.raises(ehaarm.EhaarmError, match="holds pid chunk 1 of another sweep"):
        _sweep(cfg1, out, resume=True)
    with pytest.raises(ehaarm.EhaarmError, match="holds pid chunk 1 of another sweep"):
        sw.load_results(out, cfg1)


def test_chunk_under_another_name_is_refused(done, tmp_path):
    """Chunk 0 copied over chunk 1's file: the chunk records which one it is."""
    out = _copy(done, tmp_path)
    shutil.copy(out / "chunks" / "pid_000000.npz", out / "chunks" / "pid_000001.npz")
    with pytest.raises(ehaarm.EhaarmError, match="holds this sweep's pid chunk 0: it was renamed"):
        _sweep(sw.SweepConfig(**SMALL), out, resume=True)


def test_resume_in_another_compute_mode_names_the_setting(done, tmp_path):
    out = _copy(done, tmp_path)
    with pytest.raises(ehaarm.EhaarmError, match="differ .* in: compute"):
        _sweep(sw.SweepConfig(**SMALL), out, resume=True, workers=1)


def test_sweep_of_another_law_revision_refuses_to_resume_and_replay(done, tmp_path, monkeypatch):
    """A sweep whose built-in law changed since (its revision raised): resuming it or
    replaying a sample refuses, naming law_revisions, instead of mixing two laws."""
    from ehaarm import _registry

    out = _copy(done, tmp_path)
    monkeypatch.setitem(_registry.LAW_REVISIONS, "pid", _registry.LAW_REVISIONS["pid"] + 1)
    with pytest.raises(ehaarm.EhaarmError, match="differ .* in: law_revisions"):
        _sweep(sw.SweepConfig(**SMALL), out, resume=True)
    with pytest.raises(ehaarm.EhaarmError, match="law_revisions"):
        sw.replay_sample(out, 1)
    with pytest.raises(ehaarm.EhaarmError, match="other settings"):
        sw.load_results(out, sw.SweepConfig(**SMALL))


def test_damaged_chunk_is_recomputed_bitwise(done, tmp_path):
    out = _copy(done, tmp_path)
    ref = sw.load_results(done, sw.SweepConfig(**SMALL))
    (out / "chunks" / "pid_000001.npz").write_bytes(b"garbage")
    _sweep(sw.SweepConfig(**SMALL), out, resume=True)
    got = sw.load_results(out, sw.SweepConfig(**SMALL))
    for k in ref["pid"]:
        np.testing.assert_array_equal(got["pid"][k], ref["pid"][k], err_msg=k)


def test_failure_before_the_first_chunk_leaves_nothing(tmp_path, monkeypatch):
    from ehaarm._studies._robustness import _runner

    def boom(self, factors, indices=None):
        raise MemoryError("out of memory (injected)")

    monkeypatch.setattr(_runner.BatchRunner, "__call__", boom)
    out = tmp_path / "s"
    with pytest.raises(MemoryError):
        _sweep(sw.SweepConfig(**SMALL), out)
    assert not (out / "sweep.json").exists()
    monkeypatch.undo()
    _sweep(sw.SweepConfig(**SMALL), out)  # a fresh run is not refused
    assert (out / "summary.json").is_file()


def test_second_independent_sweep_into_one_folder_is_refused(done, tmp_path):
    """While a run holds the folder (its lock names a live process: this one), a second
    independent sweep into it is refused, with or without --resume, and touches nothing;
    the run's id is in every chunk it wrote."""
    from ehaarm._io import load_npz
    from ehaarm._studies._robustness._store import SWEEP_FILES, RunLock

    out = _copy(done, tmp_path)
    before = {p.name: p.read_bytes() for p in (out / "chunks").iterdir()}
    with RunLock(out, 0) as lock:
        for resume in (False, True):
            with pytest.raises(ehaarm.EhaarmError, match=f"another sweep \\(run {lock.run_id}"):
                _sweep(sw.SweepConfig(**SMALL), out, resume=resume)
        fresh = tmp_path / "fresh"
        # a sweep that has just started there: its manifest first, then its lock
        ehaarm.OutputFolder(fresh, "sweep", SWEEP_FILES).record()
        with RunLock(fresh, 0):
            with pytest.raises(ehaarm.EhaarmError, match="another sweep"):
                _sweep(sw.SweepConfig(**SMALL), fresh)
        assert not (fresh / "sweep.json").exists()
    assert {p.name: p.read_bytes() for p in (out / "chunks").iterdir()} == before
    assert not (out / "run-0.lock").exists()
    ids = {load_npz(p, "sweep chunk")[1]["run_id"] for p in (done / "chunks").iterdir()}
    assert len(ids) == 1 and len(ids.pop()) == 16


def test_lock_of_a_killed_run_is_taken_over(done, tmp_path):
    """A lock whose process is gone (a killed run on this host) does not block a resume."""
    import socket
    import subprocess
    import sys

    out = _copy(done, tmp_path)
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    ).stdout.strip()
    (out / "run-0.lock").write_text(
        json.dumps({"run_id": "feedfeedfeedfeed", "host": socket.gethostname(), "pid": int(dead)})
    )
    (out / "chunks" / "pid_000001.npz").unlink()
    _sweep(sw.SweepConfig(**SMALL), out, resume=True)
    assert not (out / "run-0.lock").exists() and (out / "chunks" / "pid_000001.npz").is_file()
    # another host's lock cannot be checked: refused, saying how to clear it
    (out / "run-0.lock").write_text(json.dumps({"run_id": "x", "host": "elsewhere", "pid": 1}))
    with pytest.raises(ehaarm.EhaarmError, match="if it is no longer running, remove"):
        _sweep(sw.SweepConfig(**SMALL), out, resume=True)


def test_dead_worker_is_a_fault_not_a_quiet_exit():
    """A worker killed between blocks: the next block raises EhaarmFault (the CLI's exit
    code 1), whether the send or the receive meets the dead pipe."""
    cfg = sw.SweepConfig(**SMALL)
    with sw.make_runner(cfg, "pid", workers=1) as runner:
        runner.compile()
        proc = runner._pool._procs[0]
        proc.kill()
        proc.join(timeout=10)
        with pytest.raises(ehaarm.EhaarmFault, match="died"):
            runner(np.ones((2, len(cfg.vary.names))))


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_end_when_their_parent_is_killed():
    """A parent killed with SIGKILL while its workers compute: they are gone within a few
    tenths of a second, not when their work ends (a minute here)."""
    root = Path(__file__).resolve().parents[1]
    script = (
        "import sys, time; from tests.loops import Sleeper; from ehaarm._compute import WorkerPool\n"
        "pool = WorkerPool(Sleeper, 2, what='test', rerun='')\n"
        "pool.compile(); pool.send(0, 60); pool.send(1, 60)\n"
        "print(*[p.pid for p in pool._procs], flush=True); time.sleep(60)\n"
    )
    env = dict(os.environ, PYTHONPATH=f"{root}{os.pathsep}{root / 'src'}")
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, env=env, text=True)
    try:
        pids = [int(x) for x in p.stdout.readline().split()]
    finally:
        p.kill()
        p.wait()
    assert len(pids) == 2
    deadline = time.monotonic() + 5.0
    while any(map(_alive, pids)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(map(_alive, pids))


def test_cli_exit_codes_for_faults_and_broken_pipes(monkeypatch, capsys):
    from ehaarm._cli import _sweep as cli_sweep

    def fault(args):
        raise ehaarm.EhaarmFault("a pid sweep worker process died (injected)")

    monkeypatch.setattr(cli_sweep, "run", fault)
    _one_line_exit(main(["sweep", "--out", "unused"]), capsys, "worker process died", want=1)

    def pipe(args):
        raise BrokenPipeError  # e.g. a send to a dead worker; stdout is fine

    monkeypatch.setattr(cli_sweep, "run", pipe)
    _one_line_exit(main(["sweep", "--out", "unused"]), capsys, "pipe broke", want=1)


# ----------------------------------------------------------------------------- outputs
@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--out", "{d}/a.npz", "--plot", "{d}/a.npz"], "name the same file"),
        (["--out", "{d}/w.npz", "--w0", "{d}/w.npz"], "also the input --w0"),
        (["--out", "{d}/a.npz", "--gains", "{d}/a.npz"], "also the input --gains"),
        (["--out", "{d}/a.npz", "--plot", "{d}/a.jpg"], ".png, .pdf, .svg"),
    ],
)
def test_outputs_never_overwrite_inputs_or_each_other(tmp_path, capsys, extra, needle):
    keep = tmp_path / "w.npz"
    shutil.copy(_shipped(), keep)
    (tmp_path / "a.npz").write_bytes(b"user data")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    args = [a.format(d=tmp_path) for a in extra]
    _one_line_exit(main(SIM + args), capsys, needle)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def _shipped():
    from importlib.resources import files

    return files("ehaarm") / "data" / "w0.npz"


def test_plot_format_follows_the_suffix(tmp_path, capsys):
    out, plot = tmp_path / "a.npz", tmp_path / "a.pdf"
    assert main(SIM + ["--out", str(out), "--plot", str(plot)]) == 0
    assert plot.read_bytes()[:5] == b"%PDF-"
    svg = tmp_path / "b.svg"
    assert main(SIM + ["--out", str(tmp_path / "b.npz"), "--plot", str(svg)]) == 0
    assert b"<svg" in svg.read_bytes()[:500]


def test_all_outputs_or_none(tmp_path, monkeypatch, capsys):
    """If the figure cannot be rendered, the trajectory is not written either."""
    from ehaarm._cli import _simulate as cli_simulate

    def broken(fig, path):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(cli_simulate, "figure_bytes", broken)  # where the command looks it up
    out = tmp_path / "a.npz"
    code = main(SIM + ["--out", str(out), "--plot", str(tmp_path / "a.png")])
    _one_line_exit(code, capsys, "cannot write")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_write_all_names_the_users_path(tmp_path):
    from ehaarm._io import write_all

    blocked = tmp_path / "file"
    blocked.write_text("x")
    with pytest.raises(OSError) as err:
        write_all({tmp_path / "ok.bin": b"1", blocked / "sub" / "f.bin": b"2"})
    assert err.value.filename == str(blocked / "sub" / "f.bin")
    assert not (tmp_path / "ok.bin").exists()  # the first was not renamed into place
    assert [p.name for p in tmp_path.iterdir()] == ["file"]  # no temporary file left


def test_pretrain_and_tune_check_outputs_before_work(tmp_path, capsys):
    p = str(tmp_path / "x.npz")
    _one_line_exit(main(["pretrain", "--out", p, "--plot", p]), capsys, "name the same file")
    g = str(tmp_path / "g.json")
    (tmp_path / "g.json").write_text('{"gains": {"C1": 1.0}}')
    _one_line_exit(
        main(["tune", "--scenario", "bench-b", "--controller", "tbc", "--gains", g, "--out", g]),
        capsys,
        "also the input --gains",
    )
    _one_line_exit(
        main(
            [
                "tune",
                "--scenario",
                "bench-b",
                "--controller",
                "tbc",
                "--out",
                str(tmp_path / "t.json"),
                "--plot",
                str(tmp_path / "t.bmp"),
            ]
        ),
        capsys,
        ".png, .pdf, .svg",
    )
    assert sorted(q.name for q in tmp_path.iterdir()) == ["g.json"]


# ----------------------------------------------------------------------------- inputs
def test_malformed_input_files_get_one_line(tmp_path, capsys):
    out = str(tmp_path / "r.npz")
    binary = tmp_path / "g.json"
    binary.write_bytes(b"\xff\xfe\x00\x81 not utf-8")
    _one_line_exit(main(SIM + ["--gains", str(binary), "--out", out]), capsys, "not UTF-8")
    _one_line_exit(main(SIM + ["--w0", str(tmp_path), "--out", out]), capsys, "is a folder")
    _one_line_exit(main(SIM + ["--gains", str(tmp_path), "--out", out]), capsys, "is a folder")
    text = tmp_path / "w0.npz"
    text.write_text("just text\n")
    annc = ["simulate", "--scenario", "sim-tbc", "--controller", "annc", "--t1", "0.2"]
    _one_line_exit(main(annc + ["--w0", str(text), "--out", out]), capsys, "not an .npz archive")
    for bad in ('{"gains": {"kp": "5"}}', '{"gains": {"kp": true}}', '{"gains": {"kp": [1, "2"]}}'):
        g = tmp_path / "bad.json"
        g.write_text(bad)
        _one_line_exit(main(SIM + ["--gains", str(g), "--out", out]), capsys, "positive number")
    assert not (tmp_path / "r.npz").exists()


def test_duplicate_scale_is_refused(tmp_path, capsys):
    out = tmp_path / "r.npz"
    code = main(SIM + ["--scale", "m1=1.5", "--scale", "m1=0.5", "--out", str(out)])
    _one_line_exit(code, capsys, "m1 twice")
    assert not out.exists()


def test_huge_sample_count_is_refused_before_work(tmp_path, capsys):
    out = tmp_path / "s"
    code = main(["sweep", "--controller", "pid", "--samples", str(2**40), "--out", str(out)])
    _one_line_exit(code, capsys, "more than")
    assert not out.exists()


def test_short_run_says_why_it_has_no_steady_error(tmp_path, capsys):
    assert main(SIM + ["--out", str(tmp_path / "r.npz")]) == 0
    assert "none (the run ends before 10 s)" in capsys.readouterr().out


def test_text_or_complex_weights_refused_in_one_line(tmp_path, capsys):
    """W(0) arrays must hold real numbers: text and complex arrays are refused, not a
    traceback or a silent cast."""
    src = dict(np.load(_shipped()))
    annc = ["simulate", "--scenario", "sim-tbc", "--controller", "annc", "--t1", "0.2"]
    out = tmp_path / "r.npz"
    for name, cast in (("text", lambda a: a.astype(str)), ("complex", lambda a: a.astype(complex))):
        bad = dict(src)
        bad["weights_1"] = cast(bad["weights_1"])
        path = tmp_path / f"{name}.npz"
        np.savez(path, **bad)
        _one_line_exit(
            main(annc + ["--w0", str(path), "--out", str(out)]), capsys, "must hold real numbers"
        )
    assert not out.exists()


def test_run_that_saves_nothing_is_not_a_success(tmp_path, capsys):
    out = tmp_path / "r.npz"
    code = main(SIM + ["--scale", "I1=1e-300", "--scale", "m2=1e300", "--out", str(out)])
    _one_line_exit(code, capsys, "nothing to save")
    assert not out.exists()


def test_absurdly_small_steps_are_one_line(tmp_path, capsys):
    """Found by the property test: a save step so small that t1 / save_dt overflows."""
    out = tmp_path / "r.npz"
    for dt in ("5e-324", "1e-300"):
        _one_line_exit(main(SIM + ["--save-dt", dt, "--out", str(out)]), capsys, "too many steps")
    assert not out.exists()
