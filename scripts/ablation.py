"""How far the simulated bench is from the paper's model, and which effect matters most.

Runs the realistic bench scenarios (``bench-a-real``, ``bench-b-real``: the bench scenarios
with the supply pressure, the servo valve's dynamics, one period of command delay and the
sensors of docs/model.md), then each with one effect switched off in turn, and the paper's
ideal bench plant (``bench-a``, ``bench-b``), each controller with its shipped bench gain
set, and prints one table per case: envelope held (or when the run left it and stopped),
steady max |e| (t >= 10 s; none for a run that stopped before) and RMS e per joint over the
run, saturated fraction, and the commanded current's chatter (the RMS of its change per
saved step, mA).

    python scripts/ablation.py                    # 20 s runs (about 5 minutes)
    python scripts/ablation.py --t1 4 --cases bench-b-real:tbc
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import ehaarm as ea  # noqa: E402
from ehaarm.tune import bench_gains  # noqa: E402

# each effect and the scenario options that make it
EFFECTS = {
    "supply pressure": ("supply_bar",),
    "valve dynamics": ("valve_hz", "valve_zeta"),
    "command delay": ("delay",),
    "sensors": ("encoder_counts", "noise_bar", "noise_deg"),
}


def run_case(sc, controller: str, t1: float) -> dict:
    res = ea.run_scenario(sc, controller, gains=bench_gains(controller), t1=t1)
    s = res.summary()
    tr = res.trajectory()
    du = np.diff(tr["u_cmd"], axis=0)
    steady = tr["t"] >= min(10.0, t1 / 2)
    e_steady = np.abs(np.degrees(tr["e"][steady]))
    return {
        "status": s["status"],
        "t_stop_s": s["t_stop_s"],
        "envelope_held": s["envelope_held"],
        # NaN when the run stopped (left the envelope) before the steady state
        "steady_max_e_deg": (
            e_steady.max(axis=0) if len(e_steady) else np.full(2, np.nan)
        ).tolist(),
        "rms_e_deg": s["rms_e_deg"],
        "saturated_fraction": s["saturated_fraction"],
        "chatter_mA": np.sqrt(np.mean(du**2, axis=0)).tolist(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t1", type=float, default=20.0, help="horizon [s] (default 20)")
    ap.add_argument(
        "--cases",
        default="bench-b-real:tbc,bench-a-real:annc",
        help="SCENARIO:CONTROLLER,... (default bench-b-real:tbc,bench-a-real:annc)",
    )
    args = ap.parse_args(argv)
    out = {}
    for case in args.cases.split(","):
        name, controller = case.split(":")
        real = ea.get_scenario(name)
        rows = {"all effects": real}
        for effect, keys in EFFECTS.items():
            opts = {k: v for k, v in real.options.items() if k not in keys}
            rows[f"without {effect}"] = dataclasses.replace(real, options=opts)
        rows["none (the paper's model)"] = dataclasses.replace(real, options={})
        print(f"\n{name}, {controller.upper()} (its bench gain set), {args.t1:g} s")
        print(
            "| plant | envelope held | steady max e (deg) | RMS e (deg) | saturated | chatter (mA) | wall s |"
        )
        print("|---|---|---|---|---|---|---|")
        out[case] = {}
        for label, sc in rows.items():
            t0 = time.perf_counter()
            r = run_case(sc, controller, args.t1)
            r["wall_s"] = time.perf_counter() - t0
            out[case][label] = r

            def pair(v):
                return "/".join(f"{x:.2f}" for x in v)

            print(
                f"| {label} | "
                f"{'yes' if r['envelope_held'] else 'no, left at %.2f s' % r['t_stop_s']} | "
                f"{pair(r['steady_max_e_deg'])} | {pair(r['rms_e_deg'])} | "
                f"{r['saturated_fraction']:.3f} | {pair(r['chatter_mA'])} | {r['wall_s']:.0f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
