"""``ehaarm sweep``: Monte Carlo robustness sweeps over parametric uncertainty."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .. import EhaarmError, get_scenario, parse_float, parse_int, read_json
from ..sweep import (
    ABSOLUTE,
    DEFAULT_RANGE,
    DEFAULT_VARY,
    MAX_SAMPLES,
    SOBOL_NOTE,
    FastSolver,
    Requirement,
    SweepConfig,
    VarySpec,
    check_confidence,
    check_radius_names,
    cpu_workers,
    format_degradation,
    format_sobol,
    format_summary,
    hoeffding_samples,
    init_distributed,
    parse_vary,
    run_degradation,
    run_sweep,
    set_cpu_devices,
)
from ..tune import load_gains_file
from ._options import (
    add_cpu_options,
    add_end_stops_option,
    add_hydraulics_options,
    add_overwrite_option,
    folder_inputs,
    paper_gains,
    parse_umax,
    plant_fields,
)

HELP = "Monte Carlo robustness sweep over parametric uncertainty"

EPILOG = """\
Each sample i draws its factors from fold_in(PRNGKey(seed), i) and is computed in a vmapped
block of exactly --block samples by the same program: the numbers do not depend on --chunk
or on the number of devices or hosts (bitwise). Sample 0 is the paper's IV-C case with the
default ranges. --dist lognormal: median sqrt(LO*HI), LO and HI the 2.5 % / 97.5 % quantiles.

Devices: the batch is sharded over all local devices (GPUs, or on a CPU host one JAX device
per core: --cpu-devices, default all cores; an XLA_FLAGS=--xla_force_host_platform_device_count
already set is respected). On a CPU-only host with 2 or more cores the blocks run instead in
one worker process per core, each pinned to its core with one JAX device (--cpu-workers,
default auto; 0: in this process): 2x faster on 2 cores, because devices in one process share
XLA's thread pool. The numbers do not depend on the worker count either (bitwise); the two
modes compile the block program for different thread pools and may differ in float32
rounding.
Hosts (jax.distributed; each process owns the chunks k % P == p and writes its own chunk
files into the shared --out; process 0 waits for all of them and writes the summary):
  host0$ ehaarm sweep --samples 100000 --out /shared/run --coordinator host0:8476 --num-processes 2 --process-id 0
  host1$ ehaarm sweep --samples 100000 --out /shared/run --coordinator host0:8476 --num-processes 2 --process-id 1
(--coordinator auto: let JAX detect SLURM / TPU pods; without --coordinator, --num-processes
and --process-id split the chunks the same way without jax.distributed.) A killed sweep
continues with the same command plus --resume.
"""


def positive_int(text: str, what: str) -> int:
    try:
        v = parse_int(text, what)
    except EhaarmError:
        raise EhaarmError(f"{what} expects a positive integer, got {text!r}") from None
    if v < 1:
        raise EhaarmError(f"{what} must be >= 1, got {v}")
    return v


def add_parser(sub) -> None:

    p = sub.add_parser(
        "sweep",
        help=HELP,
        description=HELP,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scenario",
        default="sim-uncertain",
        help="demands, initial state, horizon and saturation (default sim-uncertain); the "
        "plant is the nominal one times the sampled factors",
    )
    p.add_argument(
        "--controller", default="pid,tbc,annc", help="comma-separated: pid,tbc,annc (default all)"
    )
    add_end_stops_option(p)
    add_hydraulics_options(p, sensor_seed=False)
    p.add_argument(
        "--samples",
        default=None,
        help="number of samples, the paper's case (sample 0) included (default 1000)",
    )
    p.add_argument(
        "--accuracy",
        default=None,
        metavar="EPS",
        help="instead of --samples: enough random samples N for every rate to be within EPS "
        "of the true probability at --confidence (Hoeffding: N >= ln(2/(1-C)) / (2 EPS^2); "
        "e.g. 0.05 at 0.99: 1060)",
    )
    p.add_argument(
        "--confidence",
        default="0.95",
        help="confidence level of the rates' intervals (exact Clopper-Pearson) and of "
        "--accuracy (default 0.95)",
    )
    p.add_argument("--seed", default="0", help="seed of the sample keys (default 0)")
    p.add_argument(
        "--vary",
        action="append",
        default=None,
        metavar="NAME=LO:HI",
        help="vary an arm parameter (or, with --supply-bar, supply) by a factor in [LO, HI], "
        "or valve_hz, valve_zeta, noise_deg, noise_bar, encoder_counts, supply_rise, delay, rod_mm "
        "over absolute values "
        "(repeatable; default: each of m1, m2, mf, I1, I2, L1, L2, mu in [0.5, 1.5])",
    )
    p.add_argument(
        "--radius",
        default=None,
        metavar="R1,R2,...",
        help="a robustness degradation curve: one sweep per radius r in (0, 1), every varied "
        "factor in [1 - r, 1 + r] from the same sample keys (common random numbers); writes "
        "degradation.json / .png and the probabilistic robustness margin (--vary then takes "
        "bare names)",
    )
    p.add_argument(
        "--require",
        action="append",
        default=[],
        metavar="NAME<VALUE",
        help="with --radius: a requirement besides the envelope, e.g. 'steady_e<2' (deg); "
        "NAME: steady_e, rms_e (deg), peak_u (mA), sat_frac, min_margin (repeatable)",
    )
    p.add_argument(
        "--risk",
        default="0.05",
        help="with --radius: the margin is the largest radius whose lower confidence bound "
        "is >= 1 - RISK (default 0.05)",
    )
    p.add_argument(
        "--design",
        default="random",
        help="random (default: sample i from its own key) or sobol: Saltelli's design for "
        "Sobol sensitivity indices (SALib), --samples N base samples (a power of 2), "
        "N (D + 2) rollouts per controller for D varied parameters; writes sobol.json / .png",
    )
    p.add_argument("--dist", default="uniform", help="uniform or lognormal (default uniform)")
    p.add_argument(
        "--no-paper-sample",
        action="store_true",
        help="draw sample 0 like the others instead of the paper's IV-C case",
    )
    p.add_argument(
        "--umax",
        default=None,
        help="current saturation in mA or 'inf' (default: the scenario's, 20 mA)",
    )
    p.add_argument("--t1", default=None, help="horizon in s (default: the scenario's, 20 s)")
    p.add_argument("--chunk", default="1024", help="samples per chunk file (default 1024)")
    p.add_argument(
        "--block",
        default="auto",
        help="samples per vmapped block on a device; chunks are padded to a multiple of "
        "block x devices (default auto: 512 for pid and tbc, 256 for annc, 128 for other "
        "controllers, or N if smaller, and on --resume the folder's own; part of the "
        "settings, like --dt)",
    )
    add_cpu_options(p)
    p.add_argument(
        "--method",
        default="ck45",
        help="fixed-step method: ck45 (default; Carpenter-Kennedy, 5 stages, order 4, stable to "
        "|lambda dt| < 4.66 on the real axis), rk4 (< 2.79), or rkcS (Runge-Kutta-Chebyshev, "
        "S stages, order 2, stable to about 0.65 S^2): only for plants too stiff for ck45 at "
        "the step, with 0.65 S^2 > |lambda dt| (e.g. rkc5 at 1/1200 for |lambda| up to 1.9e4 1/s)",
    )
    p.add_argument(
        "--dt",
        default=None,
        help="fixed step in s, a number or a fraction A/B; a divisor of the 10 ms save step "
        "(default 1/1200, or 1/4800 under continuous control with a supply pressure, whose "
        "valve-controlled cylinder needs it)",
    )
    p.add_argument("--dtype", default="float32", help="float32 (default, fast) or float64")
    p.add_argument(
        "--w0",
        default=None,
        metavar="FILE",
        help="ANNC initial weights (default: shipped data/w0.npz)",
    )
    p.add_argument(
        "--gains",
        default=None,
        metavar="FILE",
        help="controller gains JSON (from ehaarm tune), or 'paper' (default: the paper's; on "
        "the sampled bench scenarios the TBC's and the ANNC's shipped bench sets)",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="folder for chunk files, results, summary and plots",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in --out, skipping finished chunks",
    )
    add_overwrite_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--coordinator",
        default=None,
        metavar="HOST:PORT",
        help="jax.distributed coordinator address, or 'auto'",
    )
    p.add_argument("--num-processes", default=None, help="number of processes (hosts)")
    p.add_argument("--process-id", default=None, help="this process's index")
    p.add_argument(
        "--wait", default="86400", help="process 0: seconds to wait for other processes' chunks"
    )
    # (a sweep runs its scenario's sample period and saves every 0.01 s)
    p.set_defaults(
        func=run,
        field_flags={"sample_period": "the scenario's", "save_dt": "the save step"},
    )


def parse_radii(text: str) -> tuple[float, ...]:
    """--radius R1,R2,...: distinct radii in (0, 1), sorted."""
    radii = tuple(parse_float(t, "--radius") for t in text.split(","))
    if not radii or not all(0.0 < r < 1.0 for r in radii):
        raise EhaarmError(f"--radius expects radii in (0, 1), e.g. 0.1,0.2,0.3; got {text!r}")
    if len(set(radii)) != len(radii):
        raise EhaarmError(f"--radius {text!r} repeats a radius")
    return tuple(sorted(radii))


def parse_step(text):
    """--dt: a number of seconds or a fraction A/B (1/1200 is not a finite decimal)."""
    num, sep, den = text.partition("/")
    if not sep:
        return parse_float(text, "--dt")
    a, b = parse_float(num, "--dt"), parse_float(den, "--dt")
    if b == 0:
        raise EhaarmError(f"--dt {text!r}: the denominator is zero")
    return a / b


def _sample_count(args, vary) -> int:
    """--samples, or the count --accuracy plans (the random samples N, plus the paper's
    case when sample 0 is it)."""

    check_confidence(parse_float(args.confidence, "--confidence"))
    if args.accuracy is None:
        return positive_int("1000" if args.samples is None else args.samples, "--samples")
    if args.samples is not None:
        raise EhaarmError(
            "--samples and --accuracy both set the number of samples; give one of them"
        )
    conf = parse_float(args.confidence, "--confidence")
    n = hoeffding_samples(parse_float(args.accuracy, "--accuracy"), conf)
    total = n + (1 if vary.paper_sample0 else 0)
    if total > MAX_SAMPLES:
        raise EhaarmError(
            f"--accuracy {args.accuracy} needs {n} samples, more than a sweep holds "
            f"({MAX_SAMPLES}); ask for a coarser accuracy"
        )
    print(
        f"--accuracy {args.accuracy} at confidence {conf:g}: {n} random samples (Hoeffding: "
        f"N >= ln(2/{1 - conf:.3g}) / (2 x {parse_float(args.accuracy, '--accuracy'):g}^2))"
        + (", plus the paper's case as sample 0" if vary.paper_sample0 else ""),
        file=sys.stderr,
    )
    return total


def sweep_gains(args):
    """--gains FILE, 'paper' (the paper's), or by default on a sampled (bench) scenario the
    shipped bench set, as ehaarm simulate does (the paper's C3 = 2000 is unstable at 5 ms)."""

    if paper_gains(args):
        return None
    if args.gains is not None:
        return load_gains_file(args.gains)
    if get_scenario(args.scenario).sample_period is not None:
        args.gains_note = (
            f"note: on the sampled scenario {args.scenario} the TBC and ANNC use their shipped "
            "bench gain sets data/bench_gains_tbc.json and data/bench_gains_annc.json (--gains "
            "paper: the paper's)"
        )
        return "bench"
    return None


def config_from_args(args):

    if args.radius is not None and args.vary:
        bad = [t for t in args.vary if "=" in t]
        if bad:
            raise EhaarmError(
                f"--radius sets every range; give --vary a bare name (e.g. --vary m1), got {bad[0]!r}"
            )
        names, _, _ = parse_vary([f"{t}=1:1" for t in args.vary])
        lo, hi = (1.0,) * len(names), (1.0,) * len(names)
    elif args.vary:
        names, lo, hi = parse_vary(args.vary)
    else:
        names = DEFAULT_VARY
        lo, hi = (DEFAULT_RANGE[0],) * len(names), (DEFAULT_RANGE[1],) * len(names)
    if args.design == "sobol":
        if args.radius is not None or args.accuracy is not None:
            raise EhaarmError(
                "--design sobol takes --samples N base samples, not --radius or --accuracy"
            )
        base = positive_int("1024" if args.samples is None else args.samples, "--samples")
        vary = VarySpec(
            names=names,
            lo=lo,
            hi=hi,
            dist=args.dist,
            paper_sample0=False,
            design="sobol",
            base_samples=base,
        )
        print(
            f"--design sobol: {base} base samples x ({len(names)} parameters + 2) = "
            f"{vary.design_samples} rollouts per controller (first and total order)",
            file=sys.stderr,
        )
    elif args.design != "random":
        raise EhaarmError(f"--design must be random or sobol, got {args.design!r}")
    else:
        if args.radius is not None:
            check_radius_names(names)
        # the paper's case has none of the options that vary over absolute ranges
        paper = not args.no_paper_sample and not any(n in ABSOLUTE for n in names)
        vary = VarySpec(names=names, lo=lo, hi=hi, dist=args.dist, paper_sample0=paper)
    seed = parse_int(args.seed, "--seed")
    t1 = None if args.t1 is None else parse_float(args.t1, "--t1")
    dt = None if args.dt is None else parse_step(args.dt)  # (None: the step the runs need)
    solver = FastSolver(dt=dt, dtype=args.dtype, method=args.method)
    samples = vary.design_samples or _sample_count(args, vary)
    fields = plant_fields(args)
    cfg = SweepConfig(
        scenario=args.scenario,
        controllers=tuple(c.strip() for c in args.controller.split(",") if c.strip()),
        samples=samples,
        seed=seed,
        vary=vary,
        umax=None if args.umax is None else parse_umax(args.umax),
        chunk=positive_int(args.chunk, "--chunk"),
        block=None if args.block == "auto" else positive_int(args.block, "--block"),
        t1=t1,
        solver=solver,
        w0=args.w0,
        gains=sweep_gains(args),
        end_stops=args.end_stops,
        **{
            **fields,
            "supply_rise": fields["supply_rise"] or 0.0,
            "valve_zeta": 0.7 if args.valve_zeta is None else args.valve_zeta,
        },
    )
    return cfg


def run(args) -> int:

    set_cpu_devices(args.cpu_devices)
    workers = cpu_workers(args.cpu_workers)
    cfg = config_from_args(args)
    # the gains note goes out with the first message of the work, once the folder's checks
    # (a --resume of other settings) have passed: a refusal stays one line
    pending = [args.gains_note] if getattr(args, "gains_note", None) else []

    def log(message):
        while pending:
            print(pending.pop(), file=sys.stderr)
        print(message, file=sys.stderr)

    nproc = (
        None if args.num_processes is None else positive_int(args.num_processes, "--num-processes")
    )
    if args.process_id is None:
        pid = None
    else:
        pid = parse_int(args.process_id, "--process-id")
    wait = parse_float(args.wait, "--wait")
    if not (wait >= 0 and math.isfinite(wait)):
        raise EhaarmError(f"--wait must be a finite number of seconds >= 0, got {args.wait!r}")
    radii = requirements = risk = None
    if args.radius is not None:
        radii = parse_radii(args.radius)
        requirements = [Requirement(t).text for t in args.require]
        risk = parse_float(args.risk, "--risk")
        if not (0.0 < risk < 1.0):
            raise EhaarmError(f"--risk must be in (0, 1), e.g. 0.05; got {args.risk!r}")
    elif args.require:
        raise EhaarmError("--require applies to a degradation curve: add --radius R1,R2,...")
    index, count = init_distributed(args.coordinator, nproc, pid)
    if radii is not None:
        if count > 1:
            raise EhaarmError("--radius runs on one host; run its radii as separate sweeps")
        doc = run_degradation(
            cfg,
            radii,
            args.out,
            requirements=requirements,
            risk=risk,
            confidence=parse_float(args.confidence, "--confidence"),
            log=log,
            resume=args.resume,
            overwrite=args.overwrite,
            progress=not args.no_progress,
            workers=workers,
            inputs=folder_inputs(args),
        )
        print(format_degradation(doc))
        print(f"  wrote {args.out}/degradation.json, degradation.png, radius_*/")
        return 0
    summary = run_sweep(
        cfg,
        args.out,
        resume=args.resume,
        overwrite=args.overwrite,
        process_index=index,
        process_count=count,
        progress=not args.no_progress,
        wait_s=wait,
        workers=workers,
        log=log,
        confidence=parse_float(args.confidence, "--confidence"),
        inputs=folder_inputs(args),
    )
    if summary is not None:
        if cfg.vary.design == "sobol":
            print(SOBOL_NOTE)
        print(format_summary(summary, args.out))
        if cfg.vary.design == "sobol":
            print(format_sobol(read_json(Path(args.out) / "sobol.json", "sobol.json")))
        print(
            f"  wrote {args.out}/summary.txt, summary.json, results_*.npz, results.parquet, "
            "dist.png, drivers.png, failures.json, failures.png"
            + (", sobol.json, sobol.png" if cfg.vary.design == "sobol" else "")
        )
    return 0
