"""The paper's continuous-control scenarios behind a servo valve with dynamics
(``ehaarm.Valve`` under continuous control): per scenario, law and valve frequency, how the
run ends and how far its angles move from the static valve's (the paper's model).

The backstepping laws close their pressure error at C3 = 2000 1/s on their model. Behind
the valve's lag omega^2 / (s^2 + 2 zeta omega s + omega^2) that pressure loop alone has the
characteristic polynomial s^3 + 2 zeta omega s^2 + omega^2 s + C3 omega^2, stable
(Routh-Hurwitz) only for 2 zeta omega > C3, i.e. above C3 / (4 pi zeta) = 227 Hz at
zeta = 0.7; the table prints that bound beside the runs.

    python scripts/valve_continuous.py [--t1 5] [--hz 100,200,300,1000]
"""

from __future__ import annotations

import argparse
import math

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import ehaarm as ea  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t1", type=float, default=5.0, help="horizon [s] (default 5)")
    ap.add_argument("--hz", default="100,200,300,1000", help="valve frequencies [Hz]")
    ap.add_argument("--zeta", type=float, default=0.7, help="the valve's damping (default 0.7)")
    args = ap.parse_args()
    freqs = [float(h) for h in args.hz.split(",")]
    bound = 2000.0 / (4 * math.pi * args.zeta)
    print(f"Routh-Hurwitz bound of the pressure loop (C3 = 2000 1/s): {bound:.0f} Hz\n")
    print("| scenario | law | " + " | ".join(["static"] + [f"{h:g} Hz" for h in freqs]) + " |")
    print("|---|---|" + "---|" * (len(freqs) + 1))
    for scenario in ("sim-tbc", "sim-uncertain"):
        for law in ("tbc", "annc"):
            cells, ref = [], None
            for hz in [None] + freqs:
                spec = ea.RunSpec(scenario=scenario, controller=law, t1=args.t1, valve_hz=hz,
                                  valve_zeta=None if hz is None else args.zeta)  # fmt: skip
                r = ea.run_scenario(spec).rollout
                q = np.degrees(np.asarray(r.q))
                ref = q if ref is None else ref
                n = int(np.asarray(r.valid).sum())
                end = (
                    "ok"
                    if int(r.status) == 0
                    else f"{ea.Status(int(r.status)).text} {float(r.t_stop):.2f} s"
                )
                gap = "" if hz is None else f", {np.abs(q[:n] - ref[:n]).max():.3g} deg"
                cells.append(end + gap)
            print(f"| {scenario} | {law.upper()} | " + " | ".join(cells) + " |", flush=True)
    print("\n(each cell: how the run ends; the largest angle gap to the static valve's run up "
          "to the earlier stop)")  # fmt: skip


if __name__ == "__main__":
    main()
