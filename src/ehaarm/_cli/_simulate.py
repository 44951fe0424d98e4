"""``ehaarm simulate``: one scenario, one controller, a trajectory file and a plot."""

from __future__ import annotations

import argparse
import os

import numpy as np

from .. import (
    EhaarmError,
    __version__,
    check_engine,
    figure_bytes,
    format_run_summary,
    plot_estimates,
    plot_tracking,
    run_scenario,
    summary_dict,
    trajectory_arrays,
    trajectory_bytes,
    write_all,
)
from ..sweep import (
    FALSIFY_FILES,
    config_from_folder,
    format_replay,
    replay_sample,
    replay_worst,
)
from ._options import (
    add_common_run_options,
    check_outputs,
    integer,
    note_unused_gains,
    run_spec,
)

HELP = "simulate one scenario with one controller"


EPILOG = """\
--scenario (required) names the run, or --from-sweep DIR --sample I replays sample I of a
sweep: its factors, scenario, gains, W(0), saturation and horizon come from the sweep's own
records (the options that would set them are refused). --engine fixed (default) runs it on
the sweep's fixed-step engine, so its metrics equal the sweep's; --engine adaptive on the
adaptive solver, printing how its metrics compare with the sweep's.
"""

# the options a replay takes from the sweep (their defaults: None, [] or False)
_FROM_SWEEP = (
    "--scenario",
    "--scale",
    "--umax",
    "--t1",
    "--q0",
    "--w0",
    "--gains",
    "--sample-period",
    "--no-end-stops",
    "--supply-bar",
    "--supply-rise",
    "--rod-mm",
    "--delay",
    "--valve-hz",
    "--valve-zeta",
    "--noise-deg",
    "--noise-bar",
    "--encoder-counts",
    "--sensor-seed",
    "--pressure-reading",
    "--leak-to",
)


def add_parser(sub) -> None:

    p = sub.add_parser(
        "simulate",
        help=HELP,
        description=HELP,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_common_run_options(p)
    p.add_argument(
        "--controller",
        default=None,
        help="pid, tbc or annc (required, except for a replay of a one-controller sweep)",
    )
    p.add_argument("--out", required=True, metavar="FILE.npz", help="trajectory file to write")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="also write a figure")
    p.add_argument(
        "--from-sweep",
        default=None,
        metavar="DIR",
        help="replay a sample of the sweep in DIR (with --sample)",
    )
    p.add_argument(
        "--sample", type=integer, default=None, help="with --from-sweep: the sample's index"
    )
    p.add_argument(
        "--engine",
        default=None,
        help="with --from-sweep: fixed (default, the sweep's own) or adaptive; with "
        "--from-falsify: adaptive (default) or fixed",
    )
    p.add_argument(
        "--from-falsify",
        default=None,
        metavar="FILE",
        help="replay the worst plant of a falsification (its falsify.json)",
    )
    p.add_argument(
        "--method",
        default=None,
        help="with --from-falsify: the worst plant of this method's search (default: of all)",
    )
    p.set_defaults(func=run)


def run(args) -> int:

    if not args.out.endswith(".npz"):
        raise EhaarmError(f"--out must name a .npz file, got {args.out!r}")
    if args.from_falsify is not None:
        if args.from_sweep is not None or args.sample is not None:
            raise EhaarmError(
                "--from-falsify replays a falsification: leave out --from-sweep, --sample"
            )
        return _replay_falsify(args)
    if args.method is not None:
        raise EhaarmError("--method applies to a falsification's replay: add --from-falsify FILE")
    if args.from_sweep is not None or args.sample is not None:
        args.engine = args.engine or "fixed"
        return _replay(args)
    if args.engine is not None:
        raise EhaarmError("--engine applies to a replay: add --from-sweep DIR --sample I")
    if args.scenario is None:
        raise EhaarmError("name a --scenario (or replay a sweep's sample with --from-sweep)")
    if args.controller is None:
        raise EhaarmError("name a --controller: pid, tbc or annc")
    est = None
    if args.plot:
        stem, dot, suffix = args.plot.rpartition(".")
        est = f"{stem}_estimates.{suffix}" if dot else args.plot + "_estimates"
    # the ANNC's second figure is planned with the others: every output is checked first
    outputs = {"--out": args.out, "--plot": args.plot}
    if args.controller == "annc":
        outputs["--plot (estimates)"] = est
    check_outputs(outputs, {"--w0": args.w0, "--gains": args.gains})
    spec = run_spec(args)
    if args.gains not in (None, "paper"):
        note_unused_gains(args.controller, spec.gains, args.gains)
    scenario = spec.scenario_obj
    res = run_scenario(spec)
    arrays = trajectory_arrays(res)
    if arrays["t"].shape[0] < 2:
        raise EhaarmError(
            f"the run stopped at t = {res.meta['t_stop_s']:g} s ({res.meta['status']}) before "
            "its second saved time: nothing to save"
            + (" (are the --scale factors physical?)" if args.scale else "")
            + (
                f" (are the gains of {args.gains} physical?)"
                if args.gains not in (None, "paper")
                else ""
            )
        )
    meta = dict(res.meta)
    meta["package_version"] = __version__
    meta["summary"] = summary_dict(res)
    files = {args.out: trajectory_bytes(arrays, meta)}
    if args.plot:
        title = f"{scenario.name} ({scenario.paper}), {args.controller.upper()}: {scenario.demand_text()}"
        fig = plot_tracking(
            {args.controller.upper(): arrays}, title=title, umax=res.meta["umax_mA"]
        )
        files[args.plot] = figure_bytes(fig, args.plot)
        if "F_hat" in arrays:
            fig = plot_estimates(arrays, title=f"{scenario.name}: ANNC model estimate")
            files[est] = figure_bytes(fig, est)
    write_all(files)  # all of them or none
    print(format_run_summary(res))
    for path in files:
        print(f"  wrote {path}")
    return 0


def _replay_falsify(args) -> int:
    """``--from-falsify FILE``: the worst plant of a falsification, re-simulated."""
    given = {k: v for k, v in _given(args).items() if v is not None}
    if given:
        raise EhaarmError(
            f"{', '.join(given)}: a replay takes these from the falsification's records; "
            "leave them out"
        )
    if args.save_dt is not None:
        raise EhaarmError("--save-dt: a replay saves on the falsification's grid; leave it out")
    engine = args.engine or "adaptive"
    check_engine(engine)
    folder = os.path.dirname(os.path.realpath(args.from_falsify))
    own = {os.path.join(folder, name) for name in FALSIFY_FILES}
    for what, path in (("--out", args.out), ("--plot", args.plot)):
        if path is not None and os.path.realpath(path) in own:
            raise EhaarmError(
                f"{what} {path!r} is a file of the falsification beside {args.from_falsify!r} "
                "(the command wrote it); write it elsewhere"
            )
    check_outputs({"--out": args.out, "--plot": args.plot}, {"--from-falsify": args.from_falsify})
    rep, rec = replay_worst(args.from_falsify, args.method, engine)
    if rep.arrays["t"].shape[0] < 2:
        raise EhaarmError(
            f"the worst plant stopped at t = {rep.t_stop:g} s ({rep.status}) before its second "
            "saved time: nothing to save"
        )
    meta = {
        "package_version": __version__,
        "controller": rep.controller,
        "status": rep.status,
        "t_stop_s": rep.t_stop,
        "plant": rep.plant,
        "replay": {
            "falsify": str(args.from_falsify),
            "method": args.method,
            "engine": engine,
            "factors": rep.factors,
            "search": rec,
        },  # fmt: skip
    }
    files = {args.out: trajectory_bytes(rep.arrays, meta)}
    if args.plot:
        fig = plot_tracking({rep.controller.upper(): rep.arrays},
                            title=f"the worst plant of {args.from_falsify} ({engine})")  # fmt: skip
        files[args.plot] = figure_bytes(fig, args.plot)
    write_all(files)
    margin = float(np.asarray(rep.metrics["min_margin"]))
    print(
        f"worst plant ({rep.controller.upper()}, {engine} engine): {rep.status} at t = "
        f"{rep.t_stop:g} s; smallest margin {margin:.4f} (the search's: {rec['margin']:.4f})"
    )
    for path in files:
        print(f"  wrote {path}")
    return 0


def _given(args) -> dict:
    """The run options given on the command line that a replay takes from its records."""
    return {
        "--scenario": args.scenario,
        "--scale": args.scale or None,
        "--umax": args.umax,
        "--t1": args.t1,
        "--q0": args.q0,
        "--w0": args.w0,
        "--gains": args.gains,
        "--sample-period": args.sample_period,
        "--no-end-stops": not args.end_stops or None,
        "--supply-bar": args.supply_bar,
        "--supply-rise": args.supply_rise,
        "--rod-mm": args.rod_mm,
        "--delay": args.delay,
        "--valve-hz": args.valve_hz,
        "--valve-zeta": args.valve_zeta,
        "--noise-deg": args.noise_deg,
        "--noise-bar": args.noise_bar,
        "--encoder-counts": args.encoder_counts,
        "--sensor-seed": args.sensor_seed,
        "--pressure-reading": args.pressure_reading,
        "--leak-to": None if args.leak_to == "zero" else args.leak_to,  # (the records' own)
        "--controller": args.controller,
    }


def _replay(args) -> int:
    """``--from-sweep DIR --sample I``: one sample of a sweep, re-simulated."""

    if args.from_sweep is None or args.sample is None:
        raise EhaarmError("a replay needs both --from-sweep DIR and --sample I")
    given = _given(args)
    clash = [k for k in _FROM_SWEEP if given[k] is not None]
    if clash:
        raise EhaarmError(
            f"{', '.join(clash)}: a replay takes these from the sweep's records; leave them out"
        )
    cfg, _ = config_from_folder(args.from_sweep)
    if args.save_dt is not None:
        raise EhaarmError(
            f"--save-dt {args.save_dt:g}: a replay saves on the sweep's grid "
            f"({cfg.solver.save_dt:g} s); leave it out"
        )

    folder = os.path.realpath(args.from_sweep)
    for what, path in (("--out", args.out), ("--plot", args.plot)):
        if path is not None and os.path.realpath(path).startswith(folder + os.sep):
            raise EhaarmError(
                f"{what} {path!r} is inside the sweep folder {args.from_sweep!r}, whose files "
                "the replay reads; write it elsewhere"
            )
    check_outputs({"--out": args.out, "--plot": args.plot})
    rep = replay_sample(args.from_sweep, args.sample, args.controller, args.engine)
    if rep.arrays["t"].shape[0] < 2:
        raise EhaarmError(
            f"sample {rep.sample} stopped at t = {rep.t_stop:g} s ({rep.status}) before its "
            "second saved time: nothing to save"
        )
    meta = {
        "package_version": __version__,
        "scenario": cfg.scenario,
        "controller": rep.controller,
        "status": rep.status,
        "t_stop_s": rep.t_stop,
        "umax_mA": cfg.saturation,
        "plant": rep.plant,
        "replay": {
            "sweep": str(args.from_sweep),
            "sample": rep.sample,
            "engine": rep.engine,
            "factors": rep.factors,
            "metrics_equal_sweep": rep.equal(),
        },
    }
    files = {args.out: trajectory_bytes(rep.arrays, meta)}
    if args.plot:
        fig = plot_tracking(
            {rep.controller.upper(): rep.arrays},
            title=f"{cfg.scenario}, sample {rep.sample} of {args.from_sweep} ({rep.engine})",
            umax=cfg.saturation,
        )
        files[args.plot] = figure_bytes(fig, args.plot)
    write_all(files)
    print(format_replay(rep))
    for path in files:
        print(f"  wrote {path}")
    return 0
