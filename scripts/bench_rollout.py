"""Wall time of one 20 s rollout per controller (after compilation) and the compile time,
on the sim-tbc scenario, with the default solver settings. Also prints the ratio of each
controller's run time to PID's, measured in the same process.

    python scripts/bench_rollout.py [--repeat 3]
"""

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

from ehaarm._simulate._closed_loop import SolverOptions  # noqa: E402
from ehaarm._simulate._run import _compiled, make_controller  # noqa: E402
from ehaarm._simulate._scenarios import get_scenario  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default="sim-tbc")
    a = ap.parse_args()
    sc = get_scenario(a.scenario)
    rows = []
    for name in ("pid", "tbc", "annc"):
        ctrl = make_controller(name)
        args = (
            sc.plant(),
            ctrl,
            sc.demand(),
            sc.q0(),
            jnp.asarray(sc.umax),
            20.0,
            sc.sample_period,
            0.01,
            SolverOptions(),
            10.0,
        )
        fn, compile_s = _compiled(args)
        best = float("inf")
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            r, s, m = fn(*args)
            jax.block_until_ready(m)
            best = min(best, time.perf_counter() - t0)
        rows.append((name, compile_s, best, int(r.num_steps)))
    base = rows[0][2]
    print(
        f"{'controller':10s} {'compile [s]':>12s} {'run [s]':>9s} {'steps':>7s} {'us/step':>8s} {'x PID':>7s}"
    )
    for name, c, w, n in rows:
        print(f"{name:10s} {c:12.2f} {w:9.3f} {n:7d} {1e6 * w / n:8.1f} {w / base:7.1f}")


if __name__ == "__main__":
    main()
