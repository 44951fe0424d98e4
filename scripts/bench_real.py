"""The sweep's cost with every plant option on: bench-b against bench-b-real (supply
pressure, servo valve dynamics, one period of delay, encoder and pressure noise), the same
plants, the same process.

Prints, per controller, the rollouts/s of the plain bench-b batch, of the bench-b-real batch
and of the plain batch again (the first and last bracket the drift of a shared machine), and
the ratio of the real batch's rate to the mean of the plain ones.

    python scripts/bench_real.py                          # 256 plants x 20 s (minutes)
    python scripts/bench_real.py --batch 32 --t1 2 --controllers tbc
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np


def _rate(scenario, name, fac, t1, block, workers, devices):
    from ehaarm.sweep import SweepConfig, make_runner

    n = fac.shape[0]
    cfg = SweepConfig(
        scenario=scenario,
        controllers=(name,),
        samples=n,
        chunk=n,
        block=max(1, min(block, n // (workers or len(devices)))),
        t1=t1,
        gains="bench",
    )
    with make_runner(cfg, name, devices, workers) as runner:
        tc = runner.compile()
        t0 = time.perf_counter()
        res = runner(fac, np.arange(n))
        wall = time.perf_counter() - t0
    return n / wall, tc, float(np.mean(res["envelope_held"] & (res["status"] == 0)))


def main(argv=None) -> int:
    from ehaarm.sweep import VarySpec, cpu_workers, sample_factors, set_cpu_devices

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--t1", type=float, default=20.0)
    ap.add_argument("--block", type=int, default=128)
    ap.add_argument("--controllers", default="tbc,annc")
    ap.add_argument("--cpu-devices", default="auto")
    ap.add_argument("--cpu-workers", default="auto")
    a = ap.parse_args(argv)
    set_cpu_devices(a.cpu_devices)
    devices = jax.local_devices()
    workers = cpu_workers(a.cpu_workers)
    fac = sample_factors(VarySpec(), 0, np.arange(a.batch))
    print(f"batch {a.batch} x {a.t1:g} s; {workers or len(devices)} worker(s)/device(s)")
    for name in a.controllers.split(","):
        rates = []
        for sc in ("bench-b", "bench-b-real", "bench-b"):
            r, tc, held = _rate(sc, name, fac, a.t1, a.block, workers, devices)
            rates.append(r)
            print(
                f"[{name}] {sc}: {r:.1f} rollouts/s (compile {tc:.1f} s), envelope held "
                f"{100 * held:.1f} %",
                flush=True,
            )
        plain = 0.5 * (rates[0] + rates[2])
        print(f"[{name}] bench-b-real / bench-b rate: {rates[1] / plain:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
