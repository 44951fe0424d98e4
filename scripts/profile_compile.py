"""Where the start-up goes, per program: tracing and lowering against XLA's compilation, and the
run itself, for one run of each program that ``ehaarm reproduce`` builds (controller x control
mode x plant structure).

Each program is built in a fresh process with no persistent compilation cache, one after the
other, so that no two share a core or a program:

    python scripts/profile_compile.py [--t1 20] [--only sim-tbc:tbc,...]

It prints one row per program (trace + lower [s], XLA [s], run [s]) and the sums. The adaptive
path's programs are those of ``ehaarm simulate`` and ``ehaarm reproduce``.
"""

import argparse
import json
import os
import subprocess
import sys

# one run of each of reproduce's programs: (scenario, controller, gain set)
PROGRAMS = (
    ("sim-pid", "pid", "paper"),  # continuous
    ("sim-tbc", "tbc", "paper"),
    ("sim-tbc", "annc", "paper"),
    ("bench-b", "pid", "paper"),  # sampled, 5 ms
    ("bench-b", "tbc", "bench"),
    ("bench-a", "annc", "bench"),
    ("bench-b-real", "pid", "paper"),  # sampled, with chambers
    ("bench-b-real", "tbc", "bench"),
    ("bench-a-real", "annc", "bench"),
)

_CHILD = """
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import ehaarm
sc, ctrl, gset, t1 = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
gains = ehaarm.bench_gains(ctrl) if gset == "bench" else None
res = ehaarm.run_scenario(ehaarm.get_scenario(sc), ctrl, t1=t1, gains=gains)
print(json.dumps({"trace": res.trace_s, "xla": res.compile_s - res.trace_s, "run": res.wall_s,
                  "status": res.meta["status"]}))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t1", type=float, default=20.0, help="horizon [s] (default 20)")
    ap.add_argument("--only", default=None, help="SCENARIO:CONTROLLER,... of the table")
    a = ap.parse_args()
    chosen = PROGRAMS
    if a.only:
        want = set(a.only.split(","))
        chosen = [p for p in PROGRAMS if f"{p[0]}:{p[1]}" in want]
        if not chosen:
            raise SystemExit(f"--only matches none of {[f'{p[0]}:{p[1]}' for p in PROGRAMS]}")
    env = dict(os.environ, JAX_ENABLE_COMPILATION_CACHE="false", EQX_ON_ERROR="nan")
    print(f"{'program':28s} {'trace+lower [s]':>15s} {'XLA [s]':>8s} {'run [s]':>8s}  status")
    tot = {"trace": 0.0, "xla": 0.0, "run": 0.0}
    for sc, ctrl, gset in chosen:
        p = subprocess.run(
            [sys.executable, "-c", _CHILD, sc, ctrl, gset, str(a.t1)],
            env=env,
            capture_output=True,
            text=True,
        )
        if p.returncode != 0:
            raise SystemExit(f"{sc} {ctrl} failed:\n{p.stderr[-3000:]}")
        r = json.loads(p.stdout.strip().splitlines()[-1])
        for k in tot:
            tot[k] += r[k]
        name = f"{sc} {ctrl} ({gset})"
        print(f"{name:28s} {r['trace']:15.1f} {r['xla']:8.1f} {r['run']:8.2f}  {r['status']}")
    print(f"{'sum':28s} {tot['trace']:15.1f} {tot['xla']:8.1f} {tot['run']:8.2f}")


if __name__ == "__main__":
    main()
