"""``ehaarm simulate``: one scenario, one controller, a trajectory file and a plot."""

from __future__ import annotations

from .._errors import EhaarmError
from ._options import add_common_run_options, check_outputs, resolve_common

HELP = "simulate one scenario with one controller"


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help=HELP, description=HELP)
    add_common_run_options(p)
    p.add_argument("--controller", required=True, help="pid, tbc or annc")
    p.add_argument("--out", required=True, metavar="FILE.npz", help="trajectory file to write")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="also write a figure")
    p.set_defaults(func=run)


def run(args) -> int:
    from .._io import trajectory_bytes, write_all
    from .._plots import figure_bytes, plot_estimates, plot_tracking
    from .._simulate._run import format_summary, summary_dict, trajectory_arrays
    from .._simulate._run import run as run_scenario

    if not args.out.endswith(".npz"):
        raise EhaarmError(f"--out must name a .npz file, got {args.out!r}")
    est = None
    if args.plot:
        stem, dot, suffix = args.plot.rpartition(".")
        est = f"{stem}_estimates.{suffix}" if dot else args.plot + "_estimates"
    # the ANNC's second figure is planned with the others: every output is checked first
    outputs = {"--out": args.out, "--plot": args.plot}
    if args.controller == "annc":
        outputs["--plot (estimates)"] = est
    check_outputs(outputs, {"--w0": args.w0, "--gains": args.gains})
    opts = resolve_common(args)
    scenario = opts.pop("scenario")
    res = run_scenario(scenario, args.controller, **opts)
    arrays = trajectory_arrays(res)
    if arrays["t"].shape[0] < 2:
        raise EhaarmError(
            f"the run stopped at t = {res.meta['t_stop_s']:g} s ({res.meta['status']}) before "
            "its second saved time: nothing to save (are the --scale factors physical?)"
        )
    meta = dict(res.meta)
    from .. import __version__

    meta["package_version"] = __version__
    meta["summary"] = summary_dict(res)
    files = {args.out: trajectory_bytes(arrays, meta)}
    if args.plot:
        title = f"{scenario.name} ({scenario.paper}), {args.controller.upper()}: {scenario.demand_text()}"
        fig = plot_tracking({args.controller.upper(): arrays}, title=title, umax=res.meta["umax_mA"])
        files[args.plot] = figure_bytes(fig, args.plot)
        if "F_hat" in arrays:
            fig = plot_estimates(arrays, title=f"{scenario.name}: ANNC model estimate")
            files[est] = figure_bytes(fig, est)
    write_all(files)  # all of them or none
    print(format_summary(res))
    for path in files:
        print(f"  wrote {path}")
    return 0
