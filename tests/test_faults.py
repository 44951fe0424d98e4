"""Deterministic fault injection into ``ehaarm sweep``: the hook ``EHAARM_FAULT=STEP[:N]``
kills the parent or a worker with SIGKILL at a named step (before or after a chunk write, in
a worker while it computes or while it waits). After each fault the command either fails
with a message and a nonzero exit, or, resumed, gives results bitwise equal to an
uninterrupted run; the files already written stay usable."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ehaarm.sweep as sw

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["--controller", "pid", "--samples", "8", "--t1", "0.5", "--chunk", "2", "--block", "2"]
CFG = dict(controllers=("pid",), samples=8, t1=0.5, chunk=2, block=2)


def _cli(args, cache, fault=None, timeout=300):
    env = dict(os.environ)
    env["EHAARM_JAX_CACHE"] = str(cache)
    env.pop("XLA_FLAGS", None)
    env.pop("EHAARM_FAULT", None)
    if fault:
        env["EHAARM_FAULT"] = fault
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run(
        [sys.executable, "-m", "ehaarm._cli._main", "sweep", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def cache(suite_cache):
    return suite_cache


@pytest.fixture(scope="module")
def reference(tmp_path_factory, cache):
    """The uninterrupted CLI sweep of each compute mode ("0": in process, "1": one worker
    process), run when a test first asks for that mode."""

    class Runs(dict):
        def __missing__(self, workers):
            d = tmp_path_factory.mktemp(f"ref{workers}")
            p = _cli([*ARGS, "--cpu-workers", workers, "--out", str(d)], cache)
            assert p.returncode == 0, p.stderr[-2000:]
            self[workers] = _load(d)
            return self[workers]

    return Runs()


def _load(out):
    return sw.load_results(out, sw.SweepConfig(**CFG))["pid"]


def _chunks(out):
    return sorted(p.name for p in (out / "chunks").glob("*.npz"))


@pytest.mark.parametrize(
    "fault,workers,chunks_left",
    [
        ("chunk-after-write:2", "0", 2),  # the parent dies with 2 chunks on disk
        pytest.param("chunk-before-write:3", "0", 2, marks=pytest.mark.slow),  # chunk 3 unwritten
        pytest.param("chunk-after-write:1", "1", 1, marks=pytest.mark.slow),
    ],
)
def test_parent_killed_then_resumed_equals_uninterrupted(
    tmp_path, cache, reference, fault, workers, chunks_left
):
    out = tmp_path / "s"
    p = _cli([*ARGS, "--cpu-workers", workers, "--out", str(out)], cache, fault)
    assert p.returncode == -9  # SIGKILL
    assert len(_chunks(out)) == chunks_left and not (out / "summary.json").exists()
    r = _cli([*ARGS, "--cpu-workers", workers, "--out", str(out), "--resume"], cache)
    assert r.returncode == 0, r.stderr[-2000:]
    got, ref = _load(out), reference[workers]
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)


@pytest.mark.parametrize(
    "fault",
    [  # slow: the parent's faults are the default suite's resume test
        pytest.param("worker-compute:2", marks=pytest.mark.slow),
        pytest.param("worker-wait:3", marks=pytest.mark.slow),
    ],
)
def test_worker_killed_is_a_fault_and_resumable(tmp_path, cache, reference, fault):
    """A worker dying while it computes its second block (or waits for its third): the
    parent exits 1 with one line, keeps the chunks written, and a resume completes them
    bitwise."""
    out = tmp_path / "s"
    p = _cli([*ARGS, "--cpu-workers", "1", "--out", str(out)], cache, fault)
    assert p.returncode == 1, p.stderr[-2000:]
    err = p.stderr.strip().splitlines()
    assert "worker process died" in err[-1] and "--resume" in err[-1]
    assert "Traceback" not in p.stderr
    assert 1 <= len(_chunks(out)) < 4
    r = _cli([*ARGS, "--cpu-workers", "1", "--out", str(out), "--resume"], cache)
    assert r.returncode == 0, r.stderr[-2000:]
    got, ref = _load(out), reference["1"]
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)


@pytest.mark.slow
def test_corrupt_chunk_and_deleted_settings(tmp_path, cache, reference):
    """A chunk overwritten with garbage is recomputed on resume (bitwise); a folder whose
    sweep.json was deleted is refused with exit 2, its chunks untouched."""
    out = tmp_path / "s"
    assert _cli([*ARGS, "--cpu-workers", "0", "--out", str(out)], cache).returncode == 0
    (out / "chunks" / "pid_000002.npz").write_bytes(b"\x00" * 100)
    r = _cli([*ARGS, "--cpu-workers", "0", "--out", str(out), "--resume"], cache)
    assert r.returncode == 0, r.stderr[-2000:]
    got = _load(out)
    for k in reference["0"]:
        np.testing.assert_array_equal(got[k], reference["0"][k], err_msg=k)
    (out / "sweep.json").unlink()
    before = {n: (out / "chunks" / n).read_bytes() for n in _chunks(out)}
    r = _cli([*ARGS, "--cpu-workers", "0", "--out", str(out), "--resume", "--seed", "1"], cache)
    assert r.returncode == 2 and "no sweep.json" in r.stderr
    assert {n: (out / "chunks" / n).read_bytes() for n in _chunks(out)} == before
