"""The options and checks that several commands share: plant and run options, their
parsing, and the planning of output files (checked before any work)."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import jax

from .. import (
    FIGURE_FORMATS,
    EhaarmError,
    Sensors,
    Valve,
    check_controller_name,
    check_input_file,
    check_scale,
    get_scenario,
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
    factor = parse_float(value, f"--scale {name}")
    check_scale(name, factor)
    return name, factor


def parse_umax(text: str) -> float:
    try:
        v = parse_float(text, "--umax")
    except EhaarmError:
        raise EhaarmError(f"--umax expects a current in mA or 'inf', got {text!r}") from None
    if math.isnan(v) or v < 0:
        raise EhaarmError(f"--umax must be >= 0 mA or 'inf', got {text!r}")
    return v


def parse_pair(text: str, what: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        vals = tuple(parse_float(p, what) for p in parts)
    except EhaarmError:
        vals = ()
    if len(vals) != 2 or not all(math.isfinite(v) for v in vals):
        raise EhaarmError(f"{what} expects two numbers DEG,DEG (e.g. 29.84,47.85), got {text!r}")
    return vals


def parse_period(text: str) -> float | None:
    if text.lower() in ("none", "0", "continuous"):
        return None
    try:
        v = parse_float(text, "--sample-period")
    except EhaarmError:
        raise EhaarmError(f"--sample-period expects seconds or 'none', got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise EhaarmError(f"--sample-period must be a positive number of seconds, got {text!r}")
    return v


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


def check_output_path(path: str, what: str) -> None:
    """Refuse, before any work, an output path that is a folder or whose folder cannot be
    made."""

    p = Path(path)
    if p.is_dir():
        raise EhaarmError(f"{what} {path!r} is a folder; name a file")
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise EhaarmError(f"{what} {path!r}: folder {str(parent)!r} is not writable")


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
        help="the servo valve's supply pressure in bar (orifice flow: the valve cannot drive "
        "the load pressure beyond it; the bench's pump gives 50); default: the scenario's, "
        "none (the paper's linear load-pressure model (2)-(3)) but for the -real ones (50)",
    )
    p.add_argument(
        "--supply-rise",
        type=number,
        default=None,
        metavar="SECONDS",
        help="with --supply-bar (or a -real scenario's own supply): the supply pressure builds "
        "up linearly from 0 over this time, as the bench's pump and accumulators do (V-A: "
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
        "(sampled control only; default: the scenario's, none (the static valve of (41)) but "
        "for the -real ones (100))",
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


def hydraulics_from_args(args, scenario):
    """The ``Hydraulics`` of --supply-bar, --supply-rise and --rod-mm (None without them:
    the scenario's own), each replacing its own part of the ``scenario``'s
    (``Scenario.hydraulics``). One line if out of range."""
    rise = 0.0 if args.supply_rise is None else args.supply_rise
    return scenario.hydraulics(args.supply_bar, rise, getattr(args, "rod_mm", None))


def sensor_seed(args) -> int:
    """--sensor-seed (default 0), checked to [0, 2^32): PRNGKey takes 32 bits, so seeds
    beyond would alias."""
    seed = getattr(args, "sensor_seed", None)
    seed = 0 if seed is None else seed
    if not 0 <= seed < 2**32:
        raise EhaarmError(f"--sensor-seed must be an integer in [0, 2^32), got {seed}")
    return seed


def sensors_from_args(args, key=None):
    """The ``Sensors`` of --noise-deg, --noise-bar and --encoder-counts (None when all are
    off); ``key``: the noise's key data (default: from --sensor-seed). One line if out of
    range."""

    check_sensor_options(args)
    if not (args.noise_deg or args.noise_bar or args.encoder_counts is not None):
        return None
    if key is None:
        key = jax.random.key_data(jax.random.PRNGKey(sensor_seed(args)))
    return Sensors(key=key).with_options(args.noise_deg, args.noise_bar, args.encoder_counts)


def valve_from_args(args):
    """The ``Valve`` of --valve-hz and --valve-zeta (None without --valve-hz)."""

    hz, zeta = args.valve_hz, 0.7 if args.valve_zeta is None else args.valve_zeta
    if not (zeta > 0 and math.isfinite(zeta)):
        raise EhaarmError(f"--valve-zeta must be a positive damping ratio, got {zeta}")
    if hz is None:
        return None
    if not (hz > 0 and math.isfinite(hz)):
        raise EhaarmError(f"--valve-hz must be a positive number of Hz, got {hz}")
    return Valve(hz=hz, zeta=zeta)


def delay_from_args(args) -> float | None:
    """--delay [s] (None without it: the scenario's)."""
    if args.delay is None:
        return None
    if not (args.delay >= 0 and math.isfinite(args.delay)):
        raise EhaarmError(f"--delay must be a number of seconds >= 0, got {args.delay}")
    return float(args.delay)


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
        help="controller gains JSON file (from ehaarm tune)",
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
        default=0.01,
        help="spacing of the saved time grid in s (default 0.01)",
    )
    p.add_argument(
        "--leak-to",
        choices=("zero", "prior"),
        default="zero",
        help="ANNC leakage in (29): towards zero as printed (default) or towards W(0)",
    )


def resolve_common(args) -> dict:
    """Validate the shared options; raises EhaarmError on the first problem."""

    scenario = get_scenario(args.scenario)
    ctrl = getattr(args, "controller", None)
    if ctrl is not None:
        check_controller_name(ctrl)
    pairs = [parse_scale(s) for s in args.scale]
    names = [n for n, _ in pairs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise EhaarmError(f"--scale names {', '.join(twice)} twice; give each parameter once")
    scales = dict(pairs)
    if args.w0 is not None:
        check_input_file(Path(args.w0), "W(0) file")
    if args.t1 is not None and not (args.t1 > 0 and math.isfinite(args.t1)):
        raise EhaarmError(f"--t1 must be a positive number of seconds, got {args.t1}")
    if not (args.save_dt > 0 and math.isfinite(args.save_dt)):
        raise EhaarmError(f"--save-dt must be a positive number of seconds, got {args.save_dt}")
    return {
        "scenario": scenario,
        "scales": scales,
        "umax": None if args.umax is None else parse_umax(args.umax),
        "t1": args.t1,
        "q0_deg": None if args.q0 is None else parse_pair(args.q0, "--q0"),
        "w0": args.w0,
        "gains": _gains_for(args, scenario),
        "sample_period": "scenario"
        if args.sample_period is None
        else parse_period(args.sample_period),
        "save_dt": args.save_dt,
        "leak_to": args.leak_to,
        "end_stops": args.end_stops,
        "hydraulics": hydraulics_from_args(args, scenario),
        "valve": valve_from_args(args),
        "sensors": sensors_for(args, scenario),
        "delay": delay_from_args(args),
    }


def check_sensor_options(args) -> None:
    """One line if --noise-deg, --noise-bar or --encoder-counts is out of range."""
    for flag, v in (("--noise-deg", args.noise_deg), ("--noise-bar", args.noise_bar)):
        if v is not None and not (v >= 0 and math.isfinite(v)):
            raise EhaarmError(f"{flag} must be a standard deviation >= 0, got {v}")
    c = args.encoder_counts
    if c is not None and not (c >= 1 and math.isfinite(c) and c == int(c)):
        raise EhaarmError(f"--encoder-counts must be a whole number of counts >= 1, got {c}")


def sensors_for(args, scenario):
    """The sensors of a run: the scenario's own (a -real one's) with each sensor option
    that is given replacing its own part, keyed by --sensor-seed; None when neither has any."""

    own = scenario.plant_options().get("sensors")
    if own is None:
        return sensors_from_args(args)
    check_sensor_options(args)
    key = jax.random.key_data(jax.random.PRNGKey(sensor_seed(args)))
    return dataclasses.replace(own, key=key).with_options(
        args.noise_deg, args.noise_bar, args.encoder_counts
    )


def _gains_for(args, scenario):
    """The gains a run uses: a file, the paper's ('paper'), or by default the shipped bench
    set for TBC/ANNC on a sampled scenario (the paper's C3 = 2000 is unstable at 5 ms)."""

    if args.gains == "paper":
        return None
    if args.gains is not None:
        return load_gains_file(args.gains)
    sampled = scenario.sample_period is not None and args.sample_period is None
    if sampled:
        return bench_gains(getattr(args, "controller", None))
    return None
