"""``ehaarm tune``: the tuning study of the library (``tune_study``: CMA-ES or Adam on
log-gains through the closed loop, held-out comparison, the improved decision and the gains
document) from the command line; it writes the gains file and a plot of loss against step,
and prints the held-out table."""

from __future__ import annotations

import math
import shlex
import sys

import equinox as eqx
import jax
import jax.numpy as jnp

from .. import (
    BAR,
    DEG,
    EhaarmError,
    RunSpec,
    SolverOptions,
    check_annc_only,
    check_controller_name,
    check_engine,
    check_scale,
    figure_bytes,
    get_gains,
    get_scenario,
    json_text,
    make_controller,
    parse_float,
    set_gains,
    w0_source,
    write_all,
)
from ..sweep import cpu_workers, set_cpu_devices
from ..tune import (
    DEFAULT_PERTURB,
    DEFAULT_TUNE,
    METHODS,
    LossWeights,
    format_table,
    gradient_mode,
    initial_theta,
    load_gains_file,
    make_param,
    make_problem,
    parse_objective,
    plot_history,
    tune_study,
)
from ._options import (
    add_cpu_options,
    add_end_stops_option,
    add_hydraulics_options,
    add_pressure_reading_option,
    check_outputs,
    integer,
    note_unused_gains,
    number,
    parse_period,
    parse_umax,
    plant_fields,
)

HELP = (
    "tune controller gains over perturbed plants: CMA-ES (default) or Adam on the gradient "
    "through the closed loop"
)


def add_parser(sub) -> None:
    d = LossWeights()
    p = sub.add_parser("tune", help=HELP, description=HELP)
    p.add_argument(
        "--scenario",
        required=True,
        help="sim-pid, sim-tbc, sim-uncertain, bench-a, bench-b, bench-a-real, bench-b-real",
    )
    p.add_argument("--controller", required=True, help="pid, tbc or annc")
    add_end_stops_option(p)
    add_hydraulics_options(p)
    add_pressure_reading_option(p)
    p.add_argument(
        "--batch", type=integer, default=48, help="training plants per step (default 48)"
    )
    p.add_argument(
        "--steps", type=integer, default=40, help="CMA-ES generations or Adam steps (default 40)"
    )
    p.add_argument(
        "--method",
        default="cmaes",
        help="cmaes (default: CMA-ES, evosax, forward rollouts only; it also moves from a "
        "start whose rollouts all run away, e.g. the paper's gains on the 5 ms bench) or adam "
        "(gradient descent through the closed loop, from a start that holds the envelope)",
    )
    p.add_argument(
        "--engine",
        default="fixed",
        help="fixed (default: the sweep's fixed-step loop, ck45 at 1/1200 s, or 1/4800 s under "
        "continuous control with a supply pressure, float64) or "
        "adaptive (diffrax, the simulate path)",
    )
    p.add_argument(
        "--gradient",
        default=None,
        help="Adam's differentiation mode on the fixed engine: forward (one tangent per "
        "scalar gain), reverse (checkpointed), or auto (default: forward up to 8 scalar "
        "gains, else reverse); the adaptive engine is differentiated in reverse mode",
    )
    add_cpu_options(p)
    p.add_argument(
        "--objective",
        default="mean",
        help="mean (default) of the plants' costs, or cvar:ALPHA, the mean of the worst "
        "ALPHA fraction of them (a robust controller is judged by its tail)",
    )
    p.add_argument(
        "--val-batch",
        type=integer,
        default=None,
        help="validation plants that pick the best step (default: as many as --batch; "
        "disjoint from the training plants)",
    )
    p.add_argument(
        "--population",
        type=integer,
        default=None,
        help="CMA-ES candidates per generation (default max(8, 4 + 3 ln n) for n gains)",
    )
    p.add_argument(
        "--sigma",
        type=number,
        default=None,
        help="CMA-ES initial step in log-gain units (default 1: factors of about e; from the "
        "paper's C3 = 2000 on the 5 ms bench the search must travel a factor of about 20)",
    )
    p.add_argument(
        "--seed", type=integer, default=1, help="seed of the training plants (default 1)"
    )
    p.add_argument(
        "--tune",
        default=None,
        metavar="NAME,...",
        help="gains to tune, from C1, C2, C3, rho0, rho_inf, lambda, Gamma, eta, kp, ki, kd "
        "(default: " + "; ".join(k + ": " + ",".join(v) for k, v in DEFAULT_TUNE.items()) + ")",
    )
    p.add_argument(
        "--gains", default=None, metavar="FILE", help="starting gains JSON (default: the paper's)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a starting gain, after --gains (repeatable; e.g. --set C3=150)",
    )
    p.add_argument(
        "--sample-period",
        default=None,
        metavar="SECONDS",
        help="zero-order-hold controller period, or 'none' (default: the scenario's)",
    )
    p.add_argument(
        "--umax", default=None, help="current saturation in mA or 'inf' (default: the scenario's)"
    )
    p.add_argument(
        "--t1", type=number, default=None, help="horizon in s (default: the scenario's, 20)"
    )
    p.add_argument(
        "--save-dt", type=number, default=0.01, help="cost integration grid in s (default 0.01)"
    )
    p.add_argument(
        "--lr", type=number, default=None, help="Adam learning rate on log-gains (default 0.05)"
    )
    p.add_argument(
        "--w-u",
        type=number,
        default=d.w_u,
        help=f"weight of int u^2 [deg^2/mA^2] (default {d.w_u:g})",
    )
    p.add_argument(
        "--w-sat",
        type=number,
        default=d.w_sat,
        help=f"weight of int (|u_cmd| - umax)_+^2 [deg^2/mA^2] (default {d.w_sat:g})",
    )
    p.add_argument(
        "--w-env",
        type=number,
        default=d.w_env,
        help=f"weight of the PPC envelope barrier [deg^2] (default {d.w_env:g})",
    )
    p.add_argument(
        "--w-stab",
        type=number,
        default=d.w_stab,
        help="weight of the sampled pressure loop's instability [deg^2 per e-fold of growth "
        f"per period] (default {d.w_stab:g}; 0 turns it off)",
    )
    p.add_argument(
        "--delta",
        type=number,
        default=d.delta,
        help=f"barrier margin, fraction of the envelope half-width (default {d.delta:g})",
    )
    p.add_argument(
        "--error-from",
        type=number,
        default=d.error_from,
        help="start of the error integral in s (default 0: include the transient)",
    )
    p.add_argument(
        "--perturb",
        default=None,
        metavar="NAME,...",
        help="plant parameters drawn per plant (default m1,m2,mf,I1,I2,L1,L2,mu)",
    )
    p.add_argument(
        "--range", default="0.5,1.5", metavar="LO,HI", help="uniform factor range (default 0.5,1.5)"
    )
    p.add_argument(
        "--w0",
        default=None,
        metavar="FILE",
        help="ANNC W(0) (.npz; default: the shipped data/w0.npz)",
    )
    p.add_argument(
        "--accel-tau",
        type=number,
        default=None,
        metavar="SECONDS",
        help="ANNC velocity-filter time constant (default: the controller's 2 ms; with "
        "sampled control it must be >= half the period, see the error message)",
    )
    p.add_argument(
        "--fixed-dt",
        type=number,
        default=None,
        metavar="SECONDS",
        help="fixed-step Tsit5 of this step instead of the adaptive default",
    )
    p.add_argument(
        "--heldout", type=integer, default=256, help="held-out plants (default 256; 0 skips)"
    )
    p.add_argument(
        "--heldout-seed", type=integer, default=0, help="seed of the held-out plants (default 0)"
    )
    p.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="GAINS.json",
        help="also evaluate this gains file on the held-out plants (repeatable; e.g. the "
        "shipped src/ehaarm/data/bench_gains_tbc.json)",
    )
    p.add_argument("--out", required=True, metavar="GAINS.json", help="gains file to write")
    p.add_argument(
        "--plot",
        default=None,
        metavar="FILE.png",
        help="loss-against-step figure (default: next to --out, _loss.png)",
    )
    p.set_defaults(func=run, field_flags={"dt": "--fixed-dt"})


# the options of one search method (given with the other, they would change nothing)
METHOD_OPTIONS = {"adam": ("--lr", "--gradient"), "cmaes": ("--population", "--sigma")}
METHOD_NAMES = {"adam": "Adam", "cmaes": "CMA-ES"}


def _names(text, what):
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise EhaarmError(f"{what} expects NAME,NAME,..., got {text!r}")
    return names


def _parse_set(text):
    name, sep, value = text.partition("=")
    try:
        v = parse_float(value, "--set")
    except EhaarmError:
        v = math.nan
    if not sep or not name or not (v > 0 and math.isfinite(v)):
        raise EhaarmError(
            f"--set expects NAME=VALUE with a positive VALUE (e.g. C3=150), got {text!r}"
        )
    return name, v


def _pair(text, what):
    try:
        lo, hi = (parse_float(x, what) for x in text.split(","))
    except (EhaarmError, ValueError):
        raise EhaarmError(f"{what} expects LO,HI, got {text!r}") from None
    return lo, hi


def loss_plot_path(args) -> str:
    return args.plot or (args.out[:-5] + "_loss.png")


def setup(args):
    """Validate the options and build (controller, problem, names, settings, start gains,
    factor range)."""
    scenario = get_scenario(args.scenario)
    check_controller_name(args.controller)
    if args.batch < 1:
        raise EhaarmError(f"--batch must be a positive number of plants, got {args.batch}")
    if args.steps < 0:
        raise EhaarmError(f"--steps must be >= 0, got {args.steps}")
    if args.heldout < 0:
        raise EhaarmError(f"--heldout must be >= 0, got {args.heldout}")
    if args.heldout and args.heldout_seed == args.seed:
        raise EhaarmError("--heldout-seed must differ from --seed (held-out plants must be new)")
    if args.lr is not None and not (args.lr > 0 and math.isfinite(args.lr)):
        raise EhaarmError(f"--lr must be a positive number, got {args.lr}")
    if args.method not in METHODS:
        raise EhaarmError(f"--method must be one of {', '.join(METHODS)}, got {args.method!r}")
    check_engine(args.engine)
    parse_objective(args.objective)
    if args.val_batch is not None and args.val_batch < 1:
        raise EhaarmError(f"--val-batch must be a positive number of plants, got {args.val_batch}")
    if args.population is not None and args.population < 2:
        raise EhaarmError(f"--population must be >= 2, got {args.population}")
    if args.sigma is not None and not (args.sigma > 0 and math.isfinite(args.sigma)):
        raise EhaarmError(f"--sigma must be a positive number, got {args.sigma}")
    for method, options in METHOD_OPTIONS.items():  # another method's options change nothing
        given = [o for o in options if getattr(args, o.lstrip("-")) is not None]
        if given and args.method != method:
            raise EhaarmError(
                f"{' and '.join(given)} {'set' if len(given) > 1 else 'sets'} "
                f"{METHOD_NAMES[method]}'s search, not {METHOD_NAMES[args.method]}'s: add "
                f"--method {method}, or drop {'them' if len(given) > 1 else 'it'}"
            )
    args.lr = 0.05 if args.lr is None else args.lr
    args.sigma = 1.0 if args.sigma is None else args.sigma
    args.gradient = "auto" if args.gradient is None else args.gradient
    if args.fixed_dt is not None and args.engine != "adaptive":
        raise EhaarmError("--fixed-dt sets the adaptive engine's solver: add --engine adaptive")
    if not args.out.endswith(".json"):
        raise EhaarmError(f"--out must name a .json file, got {args.out!r}")
    check_outputs(
        {"--out": args.out, "--plot": loss_plot_path(args)},
        {
            "--gains": args.gains,
            "--w0": args.w0,
            **{f"--compare ({i + 1})": c for i, c in enumerate(args.compare)},
        },
    )
    start = load_gains_file(args.gains) if args.gains else {}
    note_unused_gains(args.controller, start, args.gains)
    start.update(dict(_parse_set(t) for t in args.set))
    check_annc_only(args.controller, w0=args.w0)
    if args.compare and not args.heldout:
        raise EhaarmError(
            "--compare evaluates gain sets on the held-out plants, and --heldout 0 draws none: "
            "give --heldout N (N > 0), or drop --compare"
        )
    ctrl = make_controller(args.controller, w0=args.w0, gains=start)
    names = _names(args.tune, "--tune") if args.tune else list(DEFAULT_TUNE[args.controller])
    make_param(ctrl, names)  # checks the names against the controller
    perturb = _names(args.perturb, "--perturb") if args.perturb else list(DEFAULT_PERTURB)
    for n in perturb:
        check_scale(n, 1.0)
    lo, hi = _pair(args.range, "--range")
    if not (0 < lo <= hi and math.isfinite(hi)):
        raise EhaarmError(f"--range needs 0 < LO <= HI, got {args.range!r}")
    period = "scenario" if args.sample_period is None else parse_period(args.sample_period)
    if args.accel_tau is not None:
        if args.controller != "annc":
            raise EhaarmError("--accel-tau applies to the ANNC only")
        if not (args.accel_tau > 0 and math.isfinite(args.accel_tau)):
            raise EhaarmError(
                f"--accel-tau must be a positive number of seconds, got {args.accel_tau}"
            )
        ctrl = eqx.tree_at(lambda c: c.model.accel_tau, ctrl, jnp.asarray(args.accel_tau))
    # (a sampled ANNC slows its velocity filter to the sample period itself: NeuralModel.sampled)
    solver = SolverOptions() if args.fixed_dt is None else SolverOptions(max_steps=10**7)
    weights = LossWeights(
        w_u=args.w_u,
        w_sat=args.w_sat,
        w_env=args.w_env,
        delta=args.delta,
        error_from=args.error_from,
        w_stab=args.w_stab,
    ).check()
    umax = None if args.umax is None else parse_umax(args.umax)
    spec = RunSpec(
        scenario=scenario,
        t1=args.t1,
        umax=umax,
        sample_period=period,
        **({} if args.save_dt is None else {"save_dt": args.save_dt}),
        end_stops=args.end_stops,
        engine=args.engine,
        dt=args.fixed_dt,
        pressure_reading=args.pressure_reading,
        **plant_fields(args),
    )
    problem = make_problem(spec, solver=solver, weights=weights, perturb=perturb)
    period = spec.period
    spec.check_start(problem.plant, ctrl.ppc, problem.demand)
    grad_mode = gradient_mode(
        initial_theta(ctrl, make_param(ctrl, names)), args.gradient, args.engine
    )
    settings = {
        "scenario": scenario.name,
        "controller": args.controller,
        "tuned": names,
        "batch": args.batch,
        "steps": args.steps,
        "seed": args.seed,
        "learning_rate": args.lr,
        "t1_s": problem.t1,
        "save_dt_s": problem.save_dt,
        "sample_period_s": period,
        "umax_mA": float(problem.umax),
        "loss_weights": {
            "w_u_deg2_per_mA2": weights.w_u,
            "w_sat_deg2_per_mA2": weights.w_sat,
            "w_env_deg2": weights.w_env,
            "delta": weights.delta,
            "error_from_s": weights.error_from,
            "w_stab_deg2": weights.w_stab,
        },
        "perturb": perturb,
        "end_stops": args.end_stops,
        # the plant options as tuned on: given or the scenario's own
        "supply_bar": None
        if (hyd := problem.plant.hydraulics) is None
        else float(hyd.supply) / BAR,
        "supply_rise_s": 0.0 if hyd is None else float(hyd.rise),
        "rod_mm": None if hyd is None or hyd.rod is None else float(hyd.rod) * 1e3,
        "sensors": None
        if problem.plant.sensors is None
        else {
            "noise_deg": float(problem.plant.sensors.noise_q) / DEG,
            "noise_bar": float(problem.plant.sensors.noise_p) / BAR,
            "encoder_counts": (
                None
                if math.isinf(c := float(problem.plant.sensors.counts))
                else c  # (strict JSON has no Infinity)
            ),
            "sensor_seed": spec.sensor_seed,
        },
        "delay_s": problem.plant.delay,
        "scenario_options": scenario.options,
        "valve_hz": None if (valve := problem.plant.valve) is None else float(valve.hz),
        "valve_zeta": None if valve is None else float(valve.zeta),
        "factor_range": [lo, hi],
        "method": args.method,
        "engine": args.engine,
        "objective": args.objective,
        "val_batch": args.val_batch or args.batch,
        "solver": solver.to_dict()
        if args.engine == "adaptive"
        else {"fixed_step": "ck45", "dt_s": problem.dt, "dtype": "float64"},
        "adjoint": None
        if args.method != "adam"
        else "diffrax.RecursiveCheckpointAdjoint"
        if args.engine == "adaptive"
        else f"{grad_mode} mode through the fixed-step loop",
        "accel_tau_s": float(ctrl.model.accel_tau) if args.controller == "annc" else None,
        "start_gains_file": args.gains,
    }
    return ctrl, problem, names, settings, start, (lo, hi)


def _command() -> str | None:
    """The command line as typed, for the gains file (None when not run as ``ehaarm``)."""
    if sys.argv and sys.argv[0].endswith("ehaarm"):
        return "ehaarm " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    return None


def run(args) -> int:
    set_cpu_devices(args.cpu_devices)  # before JAX starts: the rollouts split over the cores
    ctrl, problem, names, settings, start, frange = setup(args)
    workers = cpu_workers(args.cpu_workers)
    if workers:
        settings["compute"] = f"{workers} worker process(es)"
    else:
        devices = jax.local_devices()
        settings["compute"] = f"{len(devices)} {devices[0].platform} device(s)"
    compare = {path: load_gains_file(path) for path in args.compare}  # checked before work
    for path, g in compare.items():
        try:
            set_gains(ctrl, g, shared=True, label=f"the {args.controller.upper()}")
        except EhaarmError as err:
            raise EhaarmError(f"--compare {path}: {err}") from None
    w0 = w0_source(args.controller, args.w0)  # now: the file may change during a long run
    # said with the work's first line, once the tuner's own checks have passed (a refusal
    # stays one line)
    pending = [f"rollouts on {settings['compute']}"]

    def progress(line):
        while pending:
            print(pending.pop(), flush=True)
        print(line, flush=True)

    study = tune_study(
        ctrl,
        problem,
        names,
        seed=args.seed,
        factor_range=frange,
        start=start,
        heldout=args.heldout,
        heldout_seed=args.heldout_seed,
        # the paper's gains, set on the very controller that was tuned (same W(0), filter)
        paper=get_gains(make_controller(args.controller)) if args.heldout else None,
        compare=compare,
        settings=settings,
        command=_command(),
        w0=w0,
        progress=progress,
        batch=args.batch,
        steps=args.steps,
        learning_rate=args.lr,
        method=args.method,
        val_batch=args.val_batch,
        objective=parse_objective(args.objective),
        population=args.population,
        sigma=args.sigma,
        gradient=args.gradient,
        workers=workers,
    )
    if study.heldout is not None:
        print(format_table(study.heldout["table"]))
    if study.improved:
        print(f"improved ({study.improved_on})")
    else:
        print(f"no improvement shown ({study.improved_on}): the gains file holds the start gains")
    plot = loss_plot_path(args)
    fig = plot_history(
        study.result.history,
        title=f"ehaarm tune {args.scenario} / {args.controller}: {','.join(names)}",
        method=study.result.method,
    )
    text = json_text(study.document, indent=1)
    write_all({args.out: text.encode(), plot: figure_bytes(fig, plot)})  # both or neither
    print(f"wrote {args.out}")
    print(f"wrote {plot}")
    return 0
