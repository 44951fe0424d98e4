"""Wall time of one 20 s rollout per controller on the adaptive path (after compilation) and
the compile time, on one scenario with the default solver settings, and the ratio of each
controller's run time to PID's, measured in the same process.

    python scripts/bench_rollout.py [--repeat 3] [--scenario sim-tbc]
"""

import argparse

import jax

jax.config.update("jax_enable_x64", True)

import ehaarm  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default="sim-tbc")
    a = ap.parse_args()
    sc = ehaarm.get_scenario(a.scenario)
    rows = []
    for name in ("pid", "tbc", "annc"):
        first = ehaarm.run_scenario(sc, name, t1=20.0)  # compiles (or loads the cache)
        runs = [ehaarm.run_scenario(sc, name, t1=20.0) for _ in range(a.repeat)]
        best = min(r.wall_s for r in runs)
        rows.append((name, first.compile_s, best, int(first.rollout.num_steps)))
    base = rows[0][2]
    print(
        f"{'controller':10s} {'compile [s]':>12s} {'run [s]':>9s} {'steps':>7s} {'us/step':>8s} {'x PID':>7s}"
    )
    for name, c, w, n in rows:
        print(f"{name:10s} {c:12.2f} {w:9.3f} {n:7d} {1e6 * w / n:8.1f} {w / base:7.1f}")


if __name__ == "__main__":
    main()
