"""``ehaarm pretrain``: W(0) for the ANNC from TBC rollouts (paper Section III-C, Fig. 6)."""

from __future__ import annotations

import math
import shlex
import sys
import time

from .. import (
    DataConfig,
    EhaarmError,
    __version__,
    check_seed,
    figure_bytes,
    parse_int,
    plot_training,
    pretrain,
    weights_bytes,
    write_all,
)
from ._options import add_end_stops_option, check_outputs, integer, number

HELP = "pretrain the ANNC's RBF weights W(0) on TBC rollouts"


# The most nodes of one network, and the most training steps.
MAX_NODES = 4096
MAX_STEPS = 1_000_000


def parse_nodes(text: str) -> tuple[int, int]:
    parts = text.split(",")
    try:
        vals = tuple(parse_int(p, "--nodes") for p in parts)
    except EhaarmError:
        vals = ()
    if len(vals) != 2 or any(v < 1 for v in vals):
        raise EhaarmError(f"--nodes expects two positive integers K1,K2 (e.g. 68,57), got {text!r}")
    if max(vals) > MAX_NODES:
        raise EhaarmError(
            f"--nodes {text}: more than {MAX_NODES} nodes a network (the design matrix holds "
            "samples x nodes numbers, and the ANNC's run keeps every weight at every saved "
            "time); the shipped W(0) has 68,57"
        )
    return vals


def add_parser(sub) -> None:
    p = sub.add_parser("pretrain", help=HELP, description=HELP)
    p.add_argument(
        "--nodes",
        default="68,57",
        metavar="K1,K2",
        help="nodes of the two networks (default 68,57)",
    )
    p.add_argument(
        "--steps",
        type=integer,
        default=3000,
        help="full-batch Adam steps (epochs) per network (default 3000)",
    )
    p.add_argument(
        "--seed",
        type=integer,
        default=0,
        help="seed of the demand draws and the Halton centres (default 0)",
    )
    p.add_argument(
        "--train-centres", action="store_true", help="also train the centres and log-widths"
    )
    p.add_argument(
        "--lr", type=number, default=0.2, help="Adam's initial learning rate (default 0.2)"
    )
    p.add_argument(
        "--rollouts", type=integer, default=64, help="number of TBC rollouts (default 64)"
    )
    p.add_argument(
        "--horizon", type=number, default=8.0, help="length of each rollout in s (default 8)"
    )
    p.add_argument("--out", required=True, metavar="FILE.npz", help="weights file to write")
    p.add_argument(
        "--plot", default=None, metavar="FILE.png", help="also write the training curve (Fig. 6)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    add_end_stops_option(p)
    p.set_defaults(
        func=run,
        field_flags={
            "t1": "--horizon",
            "rollouts": "--rollouts",
            "save_dt": "the sample spacing",
            "lr": "--lr",
        },
    )


class _Progress:
    """A one-line progress bar on stderr (no dependency)."""

    def __init__(self, steps: int, enabled: bool, width: int = 30):
        self.steps, self.enabled, self.width = steps, enabled and sys.stderr is not None, width
        self.t0 = time.perf_counter()

    def __call__(self, joint: int, step: int, train: float, val: float) -> None:
        if not self.enabled:
            return
        done = int(self.width * step / self.steps)
        bar = "#" * done + "." * (self.width - done)
        sys.stderr.write(
            f"\r  joint {joint + 1} [{bar}] {step}/{self.steps}  MSE train {train:.4f} "
            f"held-out {val:.4f}  {time.perf_counter() - self.t0:.0f} s "
        )
        if step >= self.steps:
            sys.stderr.write("\n")
        sys.stderr.flush()


def run(args) -> int:

    if not args.out.endswith(".npz"):
        raise EhaarmError(f"--out must name a .npz file, got {args.out!r}")
    check_outputs({"--out": args.out, "--plot": args.plot})
    nodes = parse_nodes(args.nodes)
    if not 1 <= args.steps <= MAX_STEPS:
        raise EhaarmError(
            f"--steps must be a whole number of steps in [1, {MAX_STEPS}] (each a full-batch "
            f"step over every sample: {MAX_STEPS} take hours), got {args.steps}"
        )
    check_seed(args.seed, "seed")
    if not (args.lr > 0 and math.isfinite(args.lr)):
        raise EhaarmError(f"--lr must be a positive number, got {args.lr}")
    data = DataConfig(rollouts=args.rollouts, t1=args.horizon, seed=args.seed)
    data.check()
    # all rollouts are held in memory at once (samples every 10 ms, 8-D inputs)
    if args.horizon * args.rollouts > 20_000:
        raise EhaarmError(
            f"--rollouts x --horizon = {args.rollouts * args.horizon:g} s of data is more than the "
            "20000 s this command holds in memory; use fewer or shorter rollouts"
        )
    t0 = time.perf_counter()
    print(
        f"collecting {args.rollouts} TBC rollouts of {args.horizon:g} s ...",
        file=sys.stderr,
        flush=True,
    )
    res = pretrain(
        nodes,
        steps=args.steps,
        seed=args.seed,
        train_centres=args.train_centres,
        data=data,
        lr=args.lr,
        progress=_Progress(args.steps, not args.quiet),
        end_stops=args.end_stops,
    )
    total = time.perf_counter() - t0
    meta = dict(res.meta)
    meta["package_version"] = __version__
    # as typed when run from the shell; the full canonical form (every default spelled out)
    # reproduces the run whatever the defaults become
    meta["command"] = (
        ("ehaarm " + " ".join(shlex.quote(a) for a in sys.argv[1:])) if _from_cli() else _argv(args)
    )
    meta["command_canonical"] = _argv(args)
    meta["training"]["total_wall_s"] = total
    files = {args.out: weights_bytes(res.nets, res.weights, meta)}
    if args.plot:
        title = (
            f"W(0) pretraining on {res.meta['provenance']['rollouts']} TBC rollouts (seed "
            f"{args.seed}); MSE of F_i / std(F_i)"
        )
        files[args.plot] = figure_bytes(plot_training(res, title=title), args.plot)
    write_all(files)  # all of them or none
    m, ls = meta["mse"], meta["lstsq_weights_only"]
    prov = meta["provenance"]
    print(
        f"data: {prov['rollouts']} rollouts ({prov['holdout']['count']} held out), "
        f"{prov['samples']['train']} train / {prov['samples']['val']} held-out samples, "
        f"{prov['failed_rollouts']} failed; collected in {meta['training']['collect_s']:.1f} s"
    )
    for j in range(2):
        print(
            f"joint {j + 1} ({nodes[j]} nodes): MSE of F/{res.target_scale[j]:.2f} N m: train "
            f"{m['train_norm'][j]:.4f}, held-out {m['val_norm'][j]:.4f} (goal {m['goal_norm'][j]:g}: "
            f"{'met' if m['goal_met_val'][j] else 'NOT met'}); raw held-out {m['val_raw_Nm2'][j]:.2f} N^2 m^2; "
            f"least squares {ls[j]['train_mse_norm']:.4f} (Adam gap {100 * ls[j]['gap_rel']:+.2f} %); "
            f"{res.results[j].step_s * 1e3:.2f} ms/step"
        )
    print(f"  total {total:.1f} s; wrote {args.out}")
    if args.plot:
        print(f"  wrote {args.plot}")
    return 0


def _from_cli() -> bool:
    return bool(sys.argv) and sys.argv[0].endswith("ehaarm")


def _argv(args) -> str:
    """The command line that reproduces this run, rebuilt from the parsed options."""
    parts = [
        "ehaarm",
        "pretrain",
        "--nodes",
        args.nodes,
        "--steps",
        str(args.steps),
        "--seed",
        str(args.seed),
        "--lr",
        repr(args.lr),
        "--rollouts",
        str(args.rollouts),
        "--horizon",
        repr(args.horizon),
    ]
    if args.train_centres:
        parts.append("--train-centres")
    if not args.end_stops:
        parts.append("--no-end-stops")
    parts += ["--out", args.out]
    if args.plot:
        parts += ["--plot", args.plot]
    return " ".join(shlex.quote(p) for p in parts)
