"""Start-up: every program a command compiles is written to the persistent compilation cache,
and the scenario run's program is kept as an executable, so that the same command in a
second process neither traces nor compiles it (JAX's log)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXE = Path(sys.executable).with_name("ehaarm")  # the console script of this environment


def _run(tmp_path, name, cache):
    env = dict(os.environ, EHAARM_JAX_CACHE=str(cache), JAX_LOGGING_LEVEL="DEBUG")
    env.pop("EQX_ON_ERROR", None)  # the command's own setting, not the test suite's
    argv = ["simulate", "--scenario", "sim-tbc", "--controller", "pid", "--t1", "0.2"]
    return subprocess.run(
        [str(EXE), *argv, "--out", str(tmp_path / f"{name}.npz")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.skipif(not EXE.exists(), reason="the ehaarm command is not installed here")
def test_a_second_process_compiles_nothing(tmp_path):
    """The adaptive path's rollout (diffrax, whose checks would be host callbacks) is written
    to the cache by the first process, and kept as an executable, which the second loads:
    it traces nothing of it and misses the cache nowhere."""
    cache = tmp_path / "cache"
    first = _run(tmp_path, "first", cache)
    assert first.returncode == 0, first.stderr[-2000:]
    assert "PERSISTENT COMPILATION CACHE MISS for 'jit__run_jit_" in first.stderr
    assert "Finished tracing _run_jit" in first.stderr
    assert "Not writing persistent cache entry" not in first.stderr
    assert len(list((cache / "ehaarm-programs").glob("*.bin"))) == 1
    second = _run(tmp_path, "second", cache)
    assert second.returncode == 0, second.stderr[-2000:]
    assert "Finished tracing" in second.stderr  # the log was on (other, small programs)
    assert "_run_jit" not in second.stderr  # loaded: neither traced nor compiled
    misses = [ln for ln in second.stderr.splitlines() if "PERSISTENT COMPILATION CACHE MISS" in ln]
    assert misses == [], misses[:5]
