"""``ehaarm reproduce``: the paper's study end to end, scored claim by claim."""

from __future__ import annotations

import sys
from pathlib import Path

from .. import EhaarmError, check_input_file, readings_study, reproduce
from ._options import add_overwrite_option, folder_inputs

HELP = (
    "run every scenario of the paper; write the trajectories, figures, claims.json, "
    "bench_real.json and REPORT.md"
)


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help=HELP, description=HELP)
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    p.add_argument(
        "--quick", action="store_true", help="4 s horizons (for tests); verdicts then use t >= 2 s"
    )
    p.add_argument(
        "--readings",
        action="store_true",
        help="the readings study instead: every statement re-scored under each of the paper's "
        "unstated choices (readings.json, READINGS.md; about 5 min on 2 cores, 3.5 min with "
        "--quick)",
    )
    p.add_argument(
        "--w0", default=None, metavar="FILE", help="ANNC W(0) (default: the shipped data/w0.npz)"
    )
    p.add_argument(
        "--gains",
        default=None,
        metavar="FILE",
        help="gains JSON (from ehaarm tune) for TBC/ANNC (and PID, if it has kp/ki/kd) in every run "
        "except the 'paper gains' reference runs",
    )
    add_overwrite_option(p)
    p.set_defaults(func=run)


def _log(line: str) -> None:
    print(line, flush=True, file=sys.stdout)


def run(args) -> int:
    if args.w0 is not None:
        check_input_file(Path(args.w0), "W(0) file")
    if args.readings:
        if args.w0 is not None or args.gains is not None:
            raise EhaarmError(
                "--readings uses the shipped W(0) files and bench gains; drop --w0/--gains"
            )
        readings_study(Path(args.out), quick=args.quick, log=_log, overwrite=args.overwrite)
        return 0
    res = reproduce(
        Path(args.out),
        quick=args.quick,
        w0=args.w0,
        gains=args.gains,
        log=_log,
        overwrite=args.overwrite,
        inputs=folder_inputs(args),
    )
    _log(
        f"wrote {res.out}/REPORT.md, claims.json, {len(res.figures)} figures, "
        f"{len(res.trajs)} trajectories in {res.elapsed_s:.0f} s ({res.programs_text()})"
    )
    return 0
