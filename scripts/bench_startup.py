"""Start-up cost of the paper reproduction: ``ehaarm reproduce`` run twice in fresh processes on
one new, empty compilation cache (cold, then warm), with compile and run time apart.

Each run prints one line per simulation with its run time and the time its program took to
trace and compile in that process ("compile"; 0.0 where another run of the same process had
already compiled it). This script adds them up per process, counts the programs compiled,
and prints the ratio warm / cold, both measured here, one after the other, and each
process's own last line (its programs: how many, built in how long, how many loaded whole).
The readings study prints no line per run: only its wall time and last line count there.

    python scripts/bench_startup.py [--quick] [--readings] [--keep DIR]

``--keep DIR`` keeps the cache (DIR must not exist); by default it lives in a temporary folder
that is removed afterwards. The cache folder is printed, so "cold" can be checked.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_RUN = re.compile(r"\(([\d.]+) s \+ compile ([\d.]+) s\)")


def one(args, cache: Path, out: Path) -> dict:
    env = dict(os.environ, EHAARM_JAX_CACHE=str(cache), MPLBACKEND="Agg")
    exe = Path(sys.executable).with_name("ehaarm")  # the command, beside this Python
    cmd = [str(exe if exe.exists() else "ehaarm"), "reproduce", "--out", str(out), *args]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    runs = [(float(a), float(b)) for a, b in _RUN.findall(p.stdout)]
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("wrote ")]
    return {
        "last": lines[-1] if lines else "",
        "wall": wall,
        "runs": len(runs),
        "run_s": sum(r for r, _ in runs),
        "compile_s": sum(c for _, c in runs),
        "programs": sum(1 for _, c in runs if c > 0),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="4 s horizons")
    ap.add_argument("--readings", action="store_true", help="the readings study instead")
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep the cache in DIR (new)")
    a = ap.parse_args()
    args = (["--quick"] if a.quick else []) + (["--readings"] if a.readings else [])
    tmp = Path(tempfile.mkdtemp(prefix="ehaarm-startup-"))
    cache = Path(a.keep) if a.keep else tmp / "cache"
    if cache.exists():
        raise SystemExit(f"{cache} exists; name a new folder (the cold run needs an empty cache)")
    try:
        print(f"compilation cache: {cache} (new, empty)")
        cold = one(args, cache, tmp / "cold")
        warm = one(args, cache, tmp / "warm")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(
        f"{'':6s} {'wall [s]':>9s} {'runs':>5s} {'run [s]':>8s} {'compile [s]':>12s} {'programs':>9s}"
    )
    for name, r in (("cold", cold), ("warm", warm)):
        print(
            f"{name:6s} {r['wall']:9.1f} {r['runs']:5d} {r['run_s']:8.1f} {r['compile_s']:12.1f} "
            f"{r['programs']:9d}"
        )
    print(f"warm / cold wall: {warm['wall'] / cold['wall']:.2f}")
    for name, r in (("cold", cold), ("warm", warm)):  # the command's own account
        print(f"{name}: {r['last']}")
    print("(compile: tracing, lowering and XLA, or loading from the cache; summed over the runs")
    print(" of the process, which overlap on threads, so the sum may exceed the wall time)")


if __name__ == "__main__":
    main()
