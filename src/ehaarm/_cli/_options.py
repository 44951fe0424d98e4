"""The options and checks that several commands share: plant and run options, their
parsing, and the planning of output files (checked before any work)."""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

from .. import (
    FIGURE_FORMATS,
    PLANT_OPTIONS,
    EhaarmError,
    RunSpec,
    check_writable,
    make_controller,
    parse_float,
    parse_int,
)
from ..tune import bench_gains, load_gains_file


def number(text: str) -> float:
    """argparse type of a numeric option: ASCII digits only (see parse_float)."""
    return parse_float(text, "a number")


def integer(text: str) -> int:
    """argparse type of an integer option: ASCII digits only."""
    return parse_int(text, "an integer")


def parse_scale(text: str) -> tuple[str, float]:

    name, sep, value = text.partition("=")
    if not sep or not name:
        raise EhaarmError(f"--scale expects NAME=FACTOR (e.g. m1=1.5), got {text!r}")
    return name, parse_float(value, f"--scale {name}")  # (the RunSpec checks the factor)


def parse_umax(text: str) -> float:
    """--umax as a number (the RunSpec checks its range)."""
    try:
        return parse_float(text, "--umax")
    except EhaarmError:
        raise EhaarmError(f"--umax expects a current in mA or 'inf', got {text!r}") from None


def parse_pair(text: str, what: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        vals = tuple(parse_float(p, what) for p in parts)
    except EhaarmError:
        vals = ()
    if len(vals) != 2:
        raise EhaarmError(f"{what} expects two numbers DEG,DEG (e.g. 29.84,47.85), got {text!r}")
    return vals


def parse_period(text: str) -> float | None:
    """--sample-period: seconds, or none (0, continuous): continuous control (the RunSpec
    checks the range)."""
    if text.lower() in ("none", "0", "continuous"):
        return None
    try:
        return parse_float(text, "--sample-period")
    except EhaarmError:
        raise EhaarmError(f"--sample-period expects seconds or 'none', got {text!r}") from None


def check_outputs(outputs: dict, inputs: dict | None = None) -> None:
    """Refuse, before any work, a set of outputs ({option: path}) that would lose a file or
    fail at the end: a folder or an unwritable folder, two outputs at one path, an output
    that is one of the command's inputs ({option: path or None}), a figure whose suffix
    matplotlib does not write."""

    seen = {}
    for what, path in outputs.items():
        if path is None:
            continue
        check_output_path(path, what)
        real = os.path.realpath(path)
        if real in seen:
            raise EhaarmError(
                f"{what} and {seen[real]} name the same file {path!r}; name two files"
            )
        seen[real] = what
        if (
            what.startswith("--plot")
            and Path(path).suffix.lower().lstrip(".") not in FIGURE_FORMATS
        ):
            raise EhaarmError(
                f"{what} {path!r}: a figure is written as {', '.join('.' + f for f in FIGURE_FORMATS)}; "
                "name the file with one of these suffixes"
            )
    for what, path in (inputs or {}).items():
        if path is not None and os.path.realpath(path) in seen:
            out = seen[os.path.realpath(path)]
            raise EhaarmError(
                f"{out} {path!r} is also the input {what}: writing it would destroy it; name another file"
            )


def note_unused_gains(controller: str, gains: dict | None, path) -> None:
    """Say (on stderr) which gains of the file ``path`` the built-in ``controller`` does not
    have: a file may hold several controllers' gains, and each takes its own."""
    if not gains:
        return
    # (the gains the run will refuse are refused here, before any note)
    own = make_controller(controller, gains=gains).gain_table()
    unused = [n for n in gains if n not in own]
    if unused:
        one = len(unused) == 1
        print(
            f"note: {', '.join(unused)} in {path} {'is not a gain' if one else 'are not gains'} "
            f"of the {controller}: {'it is' if one else 'they are'} not used",
            file=sys.stderr,
        )


def folder_inputs(args) -> dict:
    """The files a folder command reads, by option (its --gains unless 'paper', its --w0):
    none may lie in the output folder under a name the command writes."""
    return {"--gains": None if args.gains == "paper" else args.gains, "--w0": args.w0}


def check_output_path(path: str, what: str) -> None:
    """Refuse, before any work, an output path that is a folder or whose folder cannot be
    made."""

    if Path(path).is_dir():
        raise EhaarmError(f"{what} {path!r} is a folder; name a file")
    check_writable(path, what, file=True)


def add_overwrite_option(p) -> None:
    """--overwrite: the same option for every command that writes into a folder."""
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into an output folder that holds files ehaarm did not write (or another "
        "command's outputs), replacing those of the names this command writes (never one of "
        "its own inputs); without it such a folder is refused before any work",
    )


def add_end_stops_option(p) -> None:
    p.add_argument(
        "--no-end-stops",
        dest="end_stops",
        action="store_false",
        help="simulate the arm without its end stops (the joints can pass their ranges)",
    )


def add_cpu_options(p) -> None:
    """--cpu-devices and --cpu-workers: how the batches use a CPU host's cores."""
    p.add_argument(
        "--cpu-devices",
        default="auto",
        help="JAX devices to make of a CPU host's cores (default auto: one per core); "
        "no effect on GPUs",
    )
    p.add_argument(
        "--cpu-workers",
        default="auto",
        help="worker processes, one per core, each pinned with one JAX device (default auto: "
        "one per core on a CPU-only host with 2+ cores, else 0 = run in this process)",
    )


def add_hydraulics_options(p, sensors: bool = True, sensor_seed: bool = True) -> None:
    """The plant's options beyond the paper's model, off by default: the supply pressure
    (``ehaarm.Hydraulics``) and, for sampled control, the transport delay and the sensors
    (``ehaarm.Sensors``; ``sensors=False`` leaves the sensor options out, ``sensor_seed=False``
    the noise's own seed: a sweep draws it from its --seed)."""
    p.add_argument(
        "--supply-bar",
        type=number,
        default=None,
        metavar="BAR",
        help="the servo valve's supply pressure in bar: the plant's actuators become the "
        "valve-controlled cylinder of docs/model.md (orifice flows, piston flow, chamber "
        "volumes along the stroke; the bench's pump gives 50); default: the scenario's, "
        "none (the paper's linear load-pressure model (2)-(3)) but for the -real ones (50)",
    )
    p.add_argument(
        "--supply-rise",
        type=number,
        default=None,
        metavar="SECONDS",
        help="with --supply-bar (or a -real scenario's own supply): the supply pressure builds "
        "up linearly from tank pressure over this time, as the bench's pump and "
        "accumulators do (V-A: "
        "2-5 s); default 0, the full supply from t = 0",
    )
    p.add_argument(
        "--rod-mm",
        type=number,
        default=None,
        metavar="MM",
        help="with a supply pressure: the cylinders' rod diameter in mm, modelling the two "
        "chamber pressures p_a, p_b with the bore's and the annulus' areas (the bench's "
        "UG1511R25/16-80: 16); 0: the symmetric load-pressure model; default: the "
        "scenario's, none but for the -real ones (16)",
    )
    p.add_argument(
        "--delay",
        type=number,
        default=None,
        metavar="SECONDS",
        help="transport delay of the valve command: under sampled control a whole number of "
        "sample periods (exact), under continuous control a first-order Pade approximation "
        "(docs/model.md states its error); default: the scenario's, 0 but for the -real ones",
    )
    p.add_argument(
        "--valve-hz",
        type=number,
        default=None,
        metavar="HZ",
        help="the servo valve's natural frequency in Hz: the spool as a second-order lag "
        "(under sampled control exact over each hold, under continuous control a state of "
        "the solver; default: the scenario's, none (the static valve of (41)) but for the "
        "-real ones (100))",
    )
    p.add_argument(
        "--valve-zeta",
        type=number,
        default=None,
        metavar="Z",
        help="the servo valve's damping ratio, with --valve-hz (default 0.7)",
    )
    if not sensors:
        return
    p.add_argument(
        "--noise-deg",
        type=number,
        default=None,
        metavar="DEG",
        help="standard deviation of the joint angle measurement noise in deg (sampled control "
        "only; the law's velocity is then the measured angle's backward difference; default: "
        "the scenario's, 0; each sensor option replaces only its own part of a -real "
        "scenario's sensors)",
    )
    p.add_argument(
        "--noise-bar",
        type=number,
        default=None,
        metavar="BAR",
        help="standard deviation of the load pressure measurement noise in bar (sampled only; "
        "default: the scenario's, 0 but for the -real ones (0.1))",
    )
    p.add_argument(
        "--encoder-counts",
        type=number,
        default=None,
        metavar="N",
        help="quantise the measured angles to N counts per revolution, a whole number >= 1 "
        "(sampled only; default: the scenario's, none but for the -real ones (10000))",
    )
    if not sensor_seed:
        return
    p.add_argument(
        "--sensor-seed",
        type=integer,
        default=None,
        help="seed of the measurement noise, an integer in [0, 2^32) (default 0; sample k of "
        "a run draws from "
        "fold_in(PRNGKey(seed), k))",
    )


def plant_fields(args) -> dict:
    """The plant options of :func:`add_hydraulics_options` as ``RunSpec`` fields (None: not
    given, the scenario's own)."""
    out = {f: getattr(args, f, None) for f in PLANT_OPTIONS}
    seed = getattr(args, "sensor_seed", None)
    if seed is not None:
        out["sensor_seed"] = seed
    return out


def add_pressure_reading_option(p) -> None:
    """--pressure-reading: ``RunSpec.pressure_reading``."""
    p.add_argument(
        "--pressure-reading",
        default=None,
        metavar="READING",
        help="what the law reads as the load pressure of single-rod cylinders (with --rod-mm "
        "or a -real scenario): force (p_a - alpha p_b, the default) or difference (the "
        "transducers' p_a - p_b, as the paper plots it)",
    )


def add_common_run_options(p) -> None:
    p.add_argument(
        "--scenario",
        default=None,
        help="sim-pid, sim-tbc, sim-uncertain, bench-a, bench-b, bench-a-real, bench-b-real",
    )
    add_end_stops_option(p)
    add_hydraulics_options(p)
    p.add_argument(
        "--scale",
        action="append",
        default=[],
        metavar="NAME=FACTOR",
        help="scale a plant parameter of the simulated plant (repeatable); the "
        "controller keeps the nominal values",
    )
    p.add_argument(
        "--umax", default=None, help="current saturation in mA, or 'inf' (default: the scenario's)"
    )
    p.add_argument("--t1", type=number, default=None, help="horizon in seconds (default 20)")
    p.add_argument(
        "--q0",
        default=None,
        metavar="DEG,DEG",
        help="initial joint angles, inside the joint ranges (default: at rest on the lower "
        "end stops, 29.84,47.85)",
    )
    p.add_argument(
        "--w0",
        default=None,
        metavar="FILE",
        help="ANNC initial weights W(0) (.npz; default: the shipped data/w0.npz)",
    )
    p.add_argument(
        "--gains",
        default=None,
        metavar="FILE",
        help="controller gains JSON file (from ehaarm tune), or 'paper': the paper's (the "
        "default, except on the sampled bench scenarios: there the TBC's and the ANNC's "
        "shipped bench sets)",
    )
    p.add_argument(
        "--sample-period",
        default=None,
        metavar="SECONDS",
        help="zero-order-hold controller period, or 'none' (or 0) for continuous (default: the "
        "scenario's)",
    )
    p.add_argument(
        "--save-dt",
        type=number,
        default=None,
        help="spacing of the saved time grid in s (default 0.01; a replay saves on its "
        "records' grid)",
    )
    add_pressure_reading_option(p)
    p.add_argument(
        "--leak-to",
        choices=("zero", "prior"),
        default="zero",
        help="ANNC leakage in (29): towards zero as printed (default) or towards W(0)",
    )


def run_spec(args) -> RunSpec:
    """The ``RunSpec`` of the shared run options (:func:`add_common_run_options`); a
    :class:`~ehaarm.SpecError` names the field at fault (the command line names its option)."""
    pairs = [parse_scale(s) for s in args.scale]
    names = [n for n, _ in pairs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise EhaarmError(f"--scale names {', '.join(twice)} twice; give each parameter once")
    spec = RunSpec(
        scenario=args.scenario,
        controller=getattr(args, "controller", None),
        w0=args.w0,
        leak_to=args.leak_to,
        t1=args.t1,
        umax=None if args.umax is None else parse_umax(args.umax),
        sample_period="scenario"
        if args.sample_period is None
        else parse_period(args.sample_period),
        **({} if args.save_dt is None else {"save_dt": args.save_dt}),
        q0_deg=None if args.q0 is None else parse_pair(args.q0, "--q0"),
        end_stops=args.end_stops,
        scales=dict(pairs),
        pressure_reading=args.pressure_reading,
        **plant_fields(args),
    )
    gains = _gains_for(args, spec.scenario_obj)
    return spec if gains is None else dataclasses.replace(spec, gains=gains)


def paper_gains(args) -> bool:
    """Whether --gains names the paper's gains ('paper'); refused while a file of that name
    lies in the current folder, which the user may have meant."""
    if args.gains != "paper":
        return False
    if os.path.exists("paper"):
        raise EhaarmError(
            "--gains paper names the paper's gains, and a file 'paper' is in this folder: "
            "give it as ./paper to use the file, or rename it"
        )
    return True


def _gains_for(args, scenario):
    """The gains a run uses: a file, the paper's ('paper'), or by default the shipped bench
    set for TBC/ANNC on a sampled scenario (the paper's C3 = 2000 is unstable at 5 ms)."""

    if paper_gains(args):
        return None
    if args.gains is not None:
        return load_gains_file(args.gains)
    sampled = scenario.sample_period is not None and args.sample_period is None
    if sampled:
        return bench_gains(getattr(args, "controller", None))
    return None
