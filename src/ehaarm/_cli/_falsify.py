"""``ehaarm falsify``: search a box of plant parameters for the plant with the smallest
envelope margin (``ehaarm.falsify``)."""

from __future__ import annotations

import argparse
import sys

from .. import EhaarmError, parse_float, parse_int
from ..sweep import (
    FALSIFY_METHODS,
    FastSolver,
    SweepConfig,
    VarySpec,
    format_falsification,
    parse_vary,
    run_falsification,
    set_cpu_devices,
)
from ._options import (
    add_end_stops_option,
    add_hydraulics_options,
    add_overwrite_option,
    folder_inputs,
    parse_umax,
    plant_fields,
)
from ._sweep import parse_step, positive_int, sweep_gains

HELP = "search a box of plant parameters for the plant that breaks the envelope"
EPILOG = """\
Each method spends at most --budget simulations, in batches of --population, and stops at the
first plant that leaves the envelope (--until violation) or spends the budget (--until budget):
  cmaes     CMA-ES (evosax) on the box scaled to [0, 1], one batch per generation
  corners   the box's corners in an order drawn from --seed, then uniform draws
  gradient  Adam on the soft minimum of the margin over time, through the fast loop, from
            --population starts (a gradient pass counted at its measured cost)
  random    uniform draws: the sweep's own samples of --seed (the Monte Carlo baseline)
The box defaults to the sweep's: m1, m2, mf, I1, I2, L1, L2, mu in [0.5, 1.5]. Writes
falsify.json and falsify.png into --out, and prints the command that replays the worst plant
on the adaptive engine:
  ehaarm falsify --scenario sim-uncertain --controller annc --budget 64 --out fal
  ehaarm simulate --from-falsify fal/falsify.json --out worst.npz
"""


def add_parser(sub) -> None:
    p = sub.add_parser(
        "falsify",
        help=HELP,
        description=HELP,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="sim-uncertain", help="default sim-uncertain")
    p.add_argument("--controller", required=True, help="pid, tbc or annc")
    p.add_argument(
        "--box",
        default=None,
        metavar="NAME=LO:HI,...",
        help="the parameters searched and their ranges, as the sweep's --vary takes them "
        "(comma-separated; default: m1, m2, mf, I1, I2, L1, L2, mu in [0.5, 1.5])",
    )
    p.add_argument("--budget", default="512", help="simulations per method (default 512)")
    p.add_argument(
        "--method",
        default=",".join(FALSIFY_METHODS),
        help="comma-separated: cmaes, corners, gradient, random (default all four)",
    )
    p.add_argument(
        "--until", default="violation", help="violation (default: stop at the first) or budget"
    )
    p.add_argument(
        "--population", default="16", help="simulations per batch (CMA-ES: per generation; "
        "gradient: its starts; default 16)"
    )  # fmt: skip
    p.add_argument("--seed", default="0", help="seed of every start and draw (default 0)")
    add_end_stops_option(p)
    add_hydraulics_options(p, sensor_seed=False)
    p.add_argument(
        "--umax", default=None, help="current saturation in mA (default: the scenario's)"
    )
    p.add_argument("--t1", default=None, help="horizon in s (default: the scenario's, 20 s)")
    p.add_argument("--dt", default=None, help="fixed step in s or A/B (default: the sweep's)")
    p.add_argument("--dtype", default="float32", help="float32 (default, as the sweep) or float64")
    p.add_argument("--w0", default=None, metavar="FILE", help="ANNC initial weights")
    p.add_argument(
        "--gains",
        default=None,
        metavar="FILE",
        help="controller gains JSON, or 'paper' (default: as ehaarm sweep)",
    )
    p.add_argument(
        "--cpu-devices",
        default="auto",
        help="JAX devices to make of a CPU host's cores (default auto: one per core)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="folder for falsify.json / .png")
    add_overwrite_option(p)
    p.set_defaults(
        func=run, field_flags={"vary": "--box", "samples": "--budget", "block": "--population"}
    )


def config_from_args(args) -> SweepConfig:
    if args.box is None:
        vary = VarySpec(paper_sample0=False)
    else:
        items = [t.strip() for t in args.box.split(",") if t.strip()]
        if not items:
            raise EhaarmError("--box expects NAME=LO:HI,... (e.g. m1=0.5:1.5,mu=0.5:2)")
        names, lo, hi = parse_vary(items)
        bad = [f"{n}={a:g}:{b:g}" for n, a, b in zip(names, lo, hi) if not a < b]
        if bad:
            raise EhaarmError(f"--box {bad[0]}: LO must be below HI")
        vary = VarySpec(names=names, lo=lo, hi=hi, paper_sample0=False)
    budget = positive_int(args.budget, "--budget")
    fields = plant_fields(args)
    return SweepConfig(
        scenario=args.scenario,
        controllers=(args.controller,),
        samples=budget,
        seed=parse_int(args.seed, "--seed"),
        vary=vary,
        umax=None if args.umax is None else parse_umax(args.umax),
        t1=None if args.t1 is None else parse_float(args.t1, "--t1"),
        solver=FastSolver(dt=None if args.dt is None else parse_step(args.dt), dtype=args.dtype),
        w0=args.w0,
        gains=sweep_gains(args),
        end_stops=args.end_stops,
        **{
            **fields,
            "supply_rise": fields["supply_rise"] or 0.0,
            "valve_zeta": 0.7 if args.valve_zeta is None else args.valve_zeta,
        },
    )


def run(args) -> int:
    set_cpu_devices(args.cpu_devices)
    cfg = config_from_args(args)
    methods = tuple(m.strip() for m in args.method.split(",") if m.strip())
    doc = run_falsification(
        cfg,
        args.out,
        methods,
        positive_int(args.budget, "--budget"),
        population=positive_int(args.population, "--population"),
        until=args.until,
        overwrite=args.overwrite,
        log=lambda m: print(m, file=sys.stderr),
        inputs=folder_inputs(args),
    )
    print(format_falsification(doc))
    print(f"  wrote {args.out}/falsify.json, falsify.png")
    return 0
