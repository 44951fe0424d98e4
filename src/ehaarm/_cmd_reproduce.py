"""``ehaarm reproduce``: the paper's study end to end, scored claim by claim."""

from __future__ import annotations

HELP = "run every scenario of the paper, write figures, claims.json and REPORT.md"


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help=HELP, description=HELP)
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    p.add_argument(
        "--quick", action="store_true", help="4 s horizons (for tests); verdicts then use t >= 2 s"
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
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ._errors import EhaarmError
    from ._reproduce import main_cli

    if args.w0 is not None and not Path(args.w0).is_file():
        raise EhaarmError(f"W(0) file {args.w0!r} does not exist")
    return main_cli(args.out, args.quick, w0=args.w0, gains=args.gains)
