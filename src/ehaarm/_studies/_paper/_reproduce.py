"""The paper's study (``ehaarm reproduce``): its plan, every scenario of docs/model.md with
the controllers the paper compares there (:func:`plan_runs`), running it and scoring it
claim by claim (:func:`reproduce`). The figures and REPORT.md: :mod:`._report`."""

from __future__ import annotations

import dataclasses
import functools
import re
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._compute import run_many
from ..._control._backstepping import Backstepping
from ..._control._gains import (
    BENCH_CONTROLLERS,
    BENCH_PLANTS,
    applicable_gains,
    bench_gains,
    bench_gains_path,
    load_gains_file,
)
from ..._errors import EhaarmError, read_json
from ..._io import (
    OutputFolder,
    json_text,
    load_npz,
    shipped_weights_path,
    trajectory_bytes,
    write_all,
)
from ..._model import deliverable_speed, rod_speed
from ..._registry import make_controller
from ..._simulate import (
    SCENARIOS,
    STEADY_FROM_S,
    program_key,
    run,
    summary_dict,
    trajectory_arrays,
)
from ..._units import BAR, DEG
from ..._version import __version__
from ._claims import score_claims
from ._report import (
    FLOW_CAP,
    LIMIT_WINDOW_S,
    RAILS_FRACTION,
    figure_files,
    figure_names,
    programs_text,
    render_report,
)

# (scenario, controller, gain set) of the paper's comparisons, in its order; "bench" is the
# controller's shipped 5 ms set. The claims are scored on these runs.
COMPARISONS = (
    ("sim-pid", "pid", "paper"),
    ("sim-pid", "annc", "paper"),
    ("sim-tbc", "tbc", "paper"),
    ("sim-tbc", "annc", "paper"),
    ("sim-uncertain", "tbc", "paper"),
    ("sim-uncertain", "annc", "paper"),
    ("bench-a", "annc", "bench"),
    ("bench-b", "pid", "paper"),
    ("bench-b", "tbc", "bench"),
    ("bench-b", "annc", "bench"),
)
RUNS = COMPARISONS + (
    # what the paper's simulation gains do at 5 ms (C3 T = 10)
    ("bench-a", "annc", "paper"),
    ("bench-b", "tbc", "paper"),
    # diagnosis of claim 3: the same runs started on the demand, q(0) = q_d(0), at rest
    ("sim-uncertain", "tbc", "paper", "demand"),
    ("sim-uncertain", "annc", "paper", "demand"),
    # diagnosis of claim 5: the ANNC with its weights leaking towards W(0) instead of zero
    ("sim-tbc", "annc", "paper", "rest", "prior"),
)
# the paper's bench comparisons (claim 6) on the realistic bench (docs/model.md's options)
REAL_RUNS = (
    ("bench-a-real", "annc", "bench"),
    ("bench-b-real", "pid", "paper"),
    ("bench-b-real", "tbc", "bench"),
    ("bench-b-real", "annc", "bench"),
    # with the gain sets tuned on the realistic bench
    ("bench-a-real", "annc", "real"),
    ("bench-b-real", "tbc", "real"),
    ("bench-b-real", "annc", "real"),
)
# (realistic scenario, controller): each effect switched off in turn (Scenario.ablation)
ABLATION = (("bench-b-real", "tbc"), ("bench-a-real", "annc"))
# the gain sets each ablation case runs with: the shipped bench sets of the paper's bench
# plant and of the realistic bench (ehaarm.bench_gains)
ABLATION_GAINS = ("bench", "real")
T1 = 20.0  # the study's horizon [s]
QUICK_T1 = 4.0  # the quick study's (its steady window: the second half)


def training_record(w0_meta: dict | None) -> dict | None:
    """The held-out MSE per joint, the goals and the target normalisation from W(0)'s meta."""
    mse = (w0_meta or {}).get("mse") or {}
    if "val_norm" not in mse:
        return None
    return {
        "mse_heldout": list(mse["val_norm"]),
        "nodes": w0_meta.get("nodes"),
        "goal": mse.get("goal_norm", [0.1, 0.15]),
        "mse_heldout_raw_Nm2": mse.get("val_raw_Nm2"),
        "normalisation": w0_meta.get("target_normalisation", ""),
        "command": w0_meta.get("command", ""),
    }


@eqx.filter_jit
def _law_terms_jit(ctrl, demand, ts, q, qdot, cstate):
    def at(t, q, qdot, c):
        a1, a1dot, z1, r = ctrl.alpha1_and_rate(t, q, qdot, demand)
        f = ctrl.model.estimate(q, qdot, a1, a1dot, c)
        return {"law_rz1": -r * z1, "law_F": f, "law_c2z2": -ctrl.c2 * (qdot - a1)}

    return jax.vmap(at)(ts, q, qdot, cstate)


def law_terms(ctrl, res, demand) -> dict:
    """The three terms of alpha2 in (21)/(30), -r z1, F (model term or W'S) and -C2 z2 [N m],
    re-evaluated on the run's saved grid (its valid part), for a backstepping controller;
    alpha2 = (sum of the terms) / (A_p l). Empty for the PID. Kept out of the trajectory
    file: the scorer's evidence."""
    if not isinstance(ctrl, Backstepping):
        return {}
    r = res.rollout
    c = ctrl.sampled(r.sample_period) if r.sample_period is not None else ctrl
    n = int(np.asarray(r.valid).sum())
    terms = _law_terms_jit(c, demand, r.ts, r.q, r.qdot, r.ctrl)
    return {k: np.asarray(v)[:n] for k, v in terms.items()}


def scored_arrays(arrays: dict, ctrl, res, scenario) -> dict:
    """A run's trajectory arrays with the scorer's extra keys (not in the file): the law's
    terms, the status and the current rail."""
    return {
        **arrays,
        **law_terms(ctrl, res, scenario.demand()),
        "status": res.meta["status"],
        "umax": float(scenario.umax),
    }


def _label(scenario, ctrl, gains, start="rest", leak="zero", variant=""):
    paper_at_bench = gains == "paper" and scenario.startswith("bench") and ctrl != "pid"
    return (
        f"{scenario}_{ctrl}"
        + ("_paper-gains" if paper_at_bench else "")
        + ("_real-gains" if gains == "real" else "")
        + ("_from-demand" if start == "demand" else "")
        + ("_leak-prior" if leak == "prior" else "")
        + (f"_{variant.replace(' ', '-')}" if variant else "")
    )


@dataclasses.dataclass(frozen=True)
class PlannedRun:
    """One run of the study."""

    label: str  # the run's name, and its trajectory file's (``<label>.npz``)
    scenario: object  # the :class:`ehaarm._simulate.Scenario` it runs
    controller: str  # "pid", "tbc" or "annc"
    gain_set: str  # "paper", "bench" (the controller's shipped 5 ms set) or "user"
    gains: dict | None  # that set's gains (None: the controller's own, the paper's)
    start: str = "rest"  # "rest" (on the lower end stops) or "demand" (q(0) = q_d(0))
    leak: str = "zero"  # the ANNC's leakage target: "zero" or "prior" (W(0))
    variant: str = ""  # the ablation variant ("without ..."); "" for the other runs


def plan_runs(*, w0=None, gains=None) -> list[PlannedRun]:
    """Every run of the study, in its order: :data:`RUNS`, :data:`REAL_RUNS` and the
    variants of each :data:`ABLATION` case (its "none" variant is the paper's bench run of
    :data:`RUNS`, not run again). ``gains``: a gains file whose gains replace, in every run
    that is not a 'paper gains' reference (label ``*_paper-gains``), the set of each
    controller they apply to (that run's ``gain_set`` is then "user"); an error if they
    apply to none. ``w0``: the ANNC's W(0) file (default: the shipped one), used here only
    to tell which gains apply."""
    bench = {c: bench_gains(c) for c in BENCH_CONTROLLERS}
    real = {c: bench_gains(c, "real") for c in BENCH_CONTROLLERS}
    user = load_gains_file(gains) if gains is not None else None
    runs = []
    for sc_name, ctrl, gset, *variant in RUNS + REAL_RUNS:
        start, leak = (list(variant) + ["rest", "zero"][len(variant) :])[:2]
        label = _label(sc_name, ctrl, gset, start, leak)
        runs.append(PlannedRun(label, SCENARIOS[sc_name], ctrl, gset, None, start, leak))
    for gset in ABLATION_GAINS:
        for sc_name, ctrl in ABLATION:
            for v, sc in SCENARIOS[sc_name].ablation().items():
                if v != "none" or gset != "bench":  # (bench's "none" is a run of RUNS)
                    label = _label(sc_name, ctrl, gset, variant=v)
                    runs.append(PlannedRun(label, sc, ctrl, gset, None, variant=v))
    plan = []
    for r in runs:
        gset = r.gain_set
        if (
            user is not None
            and not r.label.endswith("_paper-gains")
            and applicable_gains(make_controller(r.controller, w0=w0), user)
        ):
            gset = "user"
        g = {"bench": bench.get(r.controller), "real": real.get(r.controller), "user": user}
        g = g.get(gset)
        plan.append(dataclasses.replace(r, gain_set=gset, gains=g))
    if user is not None and not any(r.gain_set == "user" for r in plan):
        raise EhaarmError(
            f"none of the gains in {str(gains)!r} ({', '.join(user)}) is a gain of PID, TBC "
            "or ANNC; give a gains file from ehaarm tune"
        )
    return plan


def horizon(quick: bool = False) -> tuple[float, float]:
    """(t1, steady_from) [s]: the study's horizon and the start of its steady window."""
    return (QUICK_T1, QUICK_T1 / 2) if quick else (T1, STEADY_FROM_S)


def ablation_label(case, variant: str, gains: str = "bench") -> str:
    """The run label of an ablation variant ("all effects", "without ...", "none") with the
    gain set ``gains`` ("bench" or "real", :data:`ABLATION_GAINS`)."""
    sc_name, ctrl = case
    if variant == "all effects":
        return _label(sc_name, ctrl, gains)
    if variant == "none" and gains == "bench":
        return _label(sc_name.removesuffix("-real"), ctrl, gains)
    return _label(sc_name, ctrl, gains, variant=variant)


def ablation_row(summary: dict, traj: dict) -> dict:
    """One ablation row: the run's summary figures and the commanded current's chatter (the
    RMS of its change per saved step [mA], per joint)."""
    du = np.diff(np.asarray(traj["u_cmd"]), axis=0)
    return {
        "status": summary["status"],
        "t_stop_s": summary["t_stop_s"],
        "envelope_held": summary["envelope_held"],
        "steady_max_abs_e_deg": summary["steady_max_abs_e_deg"],
        "rms_e_deg": summary["rms_e_deg"],
        "saturated_fraction": summary["saturated_fraction"],
        "chatter_mA": np.sqrt(np.mean(du**2, axis=0)).tolist() if len(du) else [0.0, 0.0],
    }


def hydraulic_limits(traj: dict, plant, umax: float) -> dict:
    """Which physical limit of the valve-controlled cylinder a run met in its last
    :data:`LIMIT_WINDOW_S` (before it left the envelope, or of the horizon), per joint: the
    fraction of that time its current was at the rails (``rails``), the largest ratio of
    its rod speed to the speed the valve passes fully open at the load pressure of the
    moment (``flow``, :func:`ehaarm.deliverable_speed`; 1: the flow limit), and the
    smallest distance of a chamber pressure to the supply or to tank (``pressure_bar``).
    ``binds``: "flow" where the current sat at the rails for at least
    :data:`RAILS_FRACTION` of the window with the speed within 10 % of the flow limit,
    "pressure" where it sat at the rails with a chamber within 1 bar of supply or tank,
    "rails" where it sat there with neither, and "none" (the loop itself: its gains,
    delay and sampling) where it did not."""
    t = np.asarray(traj["t"])
    sel = t >= t[-1] - LIMIT_WINDOW_S
    q, qdot, p_L = (np.asarray(traj[k])[sel] for k in ("q", "qdot", "p_L"))
    u = np.asarray(traj["u"])[sel]
    hyd = plant.hydraulics
    speed = np.asarray(
        jax.vmap(lambda x, v: rod_speed(plant.actuator, x, v))(jnp.asarray(q), jnp.asarray(qdot))
    )
    deliver = np.asarray(deliverable_speed(plant, jnp.asarray(p_L), speed >= 0, current=umax))
    rails = np.mean(np.abs(u) >= umax * (1 - 1e-9), axis=0)
    # (FLOW_CAP where the load pressure left no drop over the valve: no flow at all)
    flow = np.minimum(np.max(np.abs(speed) / np.maximum(deliver, 1e-12), axis=0), FLOW_CAP)
    p_s, p_t = float(np.max(hyd.supply)), float(np.max(hyd.tank))
    if "p_a" in traj:  # the chambers against supply and tank
        chambers = [np.asarray(traj[k])[sel] for k in ("p_a", "p_b")]
        margin = np.min([np.minimum(p - p_t, p_s - p).min(axis=0) for p in chambers], axis=0)
    else:  # a symmetric cylinder's load pressure against its bounds, +-(p_s - p_T)
        margin = (p_s - p_t - np.abs(p_L)).min(axis=0)
    binds = []
    for j in range(2):
        if rails[j] < RAILS_FRACTION:
            binds.append("none")
        elif flow[j] >= 0.9:
            binds.append("flow")
        elif margin[j] < BAR:
            binds.append("pressure")
        else:
            binds.append("rails")
    return {
        "window_s": [float(t[sel][0]), float(t[-1])],
        "rails": rails.tolist(),
        "flow": flow.tolist(),
        "pressure_bar": (margin / BAR).tolist(),
        "binds": binds,
    }


def real_bench_claim(trajs: dict, *, t1: float, steady_from: float, gains: str = "bench"):
    """Claim 6's statements scored on the realistic bench runs (:data:`REAL_RUNS`), which
    stand in for the paper's bench runs of the same controllers: the TBC and the ANNC with
    the gain set ``gains`` ("bench": tuned on the paper's bench plant; "real": on the
    realistic bench), the PID with the paper's gains."""
    runs = {
        _label(sc, ctrl, "bench" if g == gains else g).replace("-real", ""): trajs[
            _label(sc, ctrl, g)
        ]
        for sc, ctrl, g in REAL_RUNS
        if g in (gains, "paper")
    }
    claims = score_claims(
        runs,
        t1=t1,
        steady_from=steady_from,
        training=None,
        umax=float(SCENARIOS["bench-a-real"].umax),
    )
    claim = next(c for c in claims if c.id == 6)
    for st in claim.statements:  # name the runs it was scored on
        for field in ("measure", "reason", "value", "evidence"):
            setattr(st, field, _real_names(getattr(st, field)))
    return claim


def _real_names(x):
    """``x`` (text, or a dict / list of them) with the bench runs' names as the -real ones."""
    if isinstance(x, str):
        return re.sub(r"\bbench-([ab])\b(?!-real)", r"bench-\1-real", x)
    if isinstance(x, dict):
        return {_real_names(k): _real_names(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_real_names(v) for v in x)
    return x


def run_plan(plan: list, *, t1: float, steady_from: float, w0=None, log=print) -> list:
    """Run every :class:`PlannedRun` of ``plan`` (``t1``: the horizon, ``steady_from``: the
    steady window's start [s]; ``w0``: the ANNC's W(0) file) on the compute pool
    (:func:`ehaarm._compute.run_many`): per run, in the plan's order, (its result, its
    controller, its summary dict). ``log``: called with a line per run as it finishes."""

    def arguments(r: PlannedRun) -> tuple:
        q0 = None if r.start == "rest" else (np.asarray(r.scenario.demand()(0.0)) / DEG).tolist()
        controller = make_controller(r.controller, w0=w0, gains=r.gains, leak_to=r.leak)
        return (r.scenario, r.controller), {
            "controller": controller,
            "t1": t1,
            "gains": r.gains,
            "w0": w0,
            "steady_from": steady_from,
            "q0_deg": q0,
            "leak_to": r.leak,
        }

    def job(a, kw):
        res = run(*a, **kw)
        return res, kw["controller"], summary_dict(res)

    finished = []

    def done(i, result):
        res, _, d = result
        finished.append(i)
        log(
            f"[{len(finished):2d}/{len(plan)}] {plan[i].label:44s} {d['status']:22s} steady |e| "
            f"{d['steady_max_abs_e_deg'][0]:7.3f} {d['steady_max_abs_e_deg'][1]:7.3f} deg, "
            f"peak u {d['peak_u_mA'][0]:7.1f} {d['peak_u_mA'][1]:7.1f} mA  "
            f"({res.wall_s:.1f} s + compile {res.compile_s:.1f} s)"
        )

    calls = [arguments(r) for r in plan]
    return run_many(
        [functools.partial(job, a, kw) for a, kw in calls],
        programs=[program_key(*a, **kw) for a, kw in calls],
        on_done=done,
    )


def ablation_table(summaries: dict, trajs: dict) -> dict:
    """bench_real.json's "ablation": per :data:`ABLATION` case ("bench-b-real:tbc") and
    variant, :func:`ablation_row` of its run (``summaries``, ``trajs``: label -> the run's
    summary dict, its trajectory)."""
    return {
        f"{sc_name}:{ctrl}" + ("" if g == "bench" else f":{g}"): {
            v: ablation_row(
                summaries[ablation_label((sc_name, ctrl), v, g)],
                trajs[ablation_label((sc_name, ctrl), v, g)],
            )
            for v in ["all effects", *SCENARIOS[sc_name].ablation()]
        }
        for g in ABLATION_GAINS
        for sc_name, ctrl in ABLATION
    }


@dataclasses.dataclass(frozen=True)
class Reproduction:
    """What :func:`reproduce` ran, scored and wrote."""

    out: Path  # the folder written
    plan: list  # the :class:`PlannedRun` of every run
    claims: list  # the six claims scored (claims.json)
    real: object  # claim 6 scored on the realistic bench (bench_real.json's "claim")
    real_tuned: object  # the same with the sets tuned there ("claim_real_gains")
    limits: dict  # run label -> hydraulic_limits of each realistic run ("limits")
    ablation: dict  # bench_real.json's "ablation"
    summaries: dict  # label -> (result, summary, gain set, start) of each run but ablations
    trajs: dict  # label -> the run's trajectory with the scorer's extra keys
    figures: list  # the figure files' names
    report: str  # REPORT.md's text
    elapsed_s: float  # the wall time [s] (REPORT.md gives it)
    programs: int  # the programs this process built (traced and compiled, or read from the cache)
    compile_s: float  # the time spent building them [s], summed over the runs' threads
    trace_s: float = 0.0  # the tracing and lowering part of it [s]
    loaded: int = 0  # how many of the programs were loaded whole, as an earlier process kept them

    def programs_text(self) -> str:
        """What building the programs cost, in words (the command prints it)."""
        return programs_text(self.programs, self.compile_s, self.trace_s, self.loaded)


def claims_json(claims) -> str:
    """claims.json's text."""
    return json_text([c.to_json() for c in claims])


def bench_real_json(real, ablation: dict, real_tuned=None, limits=None) -> str:
    """bench_real.json's text (``real_tuned``: claim 6 with the sets tuned there;
    ``limits``: run label -> :func:`hydraulic_limits`)."""
    doc = {
        "options": SCENARIOS["bench-b-real"].options,
        "claim": real.to_json(),
        **({} if real_tuned is None else {"claim_real_gains": real_tuned.to_json()}),
        "ablation": ablation,
        **({} if limits is None else {"limits": limits}),
    }
    return json_text(doc)


# The files a reproduction writes besides its trajectories and figures.
REPORT_FILES = ("claims.json", "bench_real.json", "REPORT.md")
"""The files :func:`reproduce` writes besides one trajectory per run and the figures."""


def reproduce(
    out: Path,
    *,
    quick: bool = False,
    log=print,
    w0=None,
    gains=None,
    overwrite: bool = False,
    inputs=None,
) -> Reproduction:
    """The paper's study end to end: every run of its scenarios (section IV's simulations and
    bench cases, the realistic bench and its ablations), the claims scored statement by
    statement, written into the folder ``out``: one trajectory file per run,
    ``claims.json``, ``bench_real.json``, the figures and ``REPORT.md``. ``w0``: the ANNC's
    W(0) file (default: the shipped one); ``gains``: a gains file whose gains replace, in
    every run but the 'paper gains' references, the set of each controller they apply to
    (an error if they apply to none). ``quick``: 4 s horizons (verdicts then on t >= 2 s).
    ``log``: called with a line per finished run. Returns what was run, scored and written
    (``out``, ``claims``, ``trajs``, ``figures``, ``report``, ``elapsed_s`` [s], and the
    ``programs`` built with the ``compile_s`` [s] they took).

    Bad inputs (a W(0) or gains file), a folder that holds files ehaarm did not write
    (unless ``overwrite``; :class:`~ehaarm.OutputFolder`) and an input file inside it under
    a name the study writes (``inputs``: {name: path}, default ``w0`` and ``gains``) are
    refused before any work.
    Nothing is written until every run has finished and every file is made; then they are
    written all together (:func:`~ehaarm.write_all`: each to a temporary file, then all
    renamed into place), so a study that fails part way changes no file of an earlier one.
    An earlier study's files that this one does not write are left as they are."""
    out = Path(out)
    t_start = time.perf_counter()
    bench_docs = {
        (c, plant): read_json(bench_gains_path(c, plant), "bench gain set")
        for plant in BENCH_PLANTS
        for c in BENCH_CONTROLLERS
    }
    plan = plan_runs(w0=w0, gains=gains)
    w0_path = Path(w0) if w0 else shipped_weights_path()
    w0_meta = load_npz(w0_path, "weights")[1] if w0_path.is_file() else None
    t1, steady_from = horizon(quick)
    # refuse a bad W(0) or gains file before anything is written
    for r in plan:
        make_controller(r.controller, w0=w0, gains=r.gains, leak_to=r.leak)
    names = [f"{r.label}.npz" for r in plan] + figure_names() + list(REPORT_FILES)
    inputs = {"w0": w0, "gains": gains} if inputs is None else inputs
    folder = OutputFolder(out, "reproduce", names, overwrite=overwrite, inputs=inputs)
    if (out / "REPORT.md").is_file():  # (said once every check has passed)
        log(f"note: {out} holds an earlier reproduction; its files are replaced")
    results = run_plan(plan, t1=t1, steady_from=steady_from, w0=w0, log=log)
    built = [res.compile_s for res, _, _ in results if res.compile_s > 0]
    traced = sum(res.trace_s for res, _, _ in results)
    loaded = int(sum(res.loaded for res, _, _ in results))
    files, trajs, summaries, variants = {}, {}, {}, {}
    for r, (res, controller, d) in zip(plan, results):
        arrays = trajectory_arrays(res)
        meta = dict(
            res.meta,
            package_version=__version__,
            gain_set=r.gain_set,
            summary=d,
            command="ehaarm reproduce" + (" --quick" if quick else ""),
            **({"ablation": r.variant} if r.variant else {}),
        )
        files[f"{r.label}.npz"] = trajectory_bytes(arrays, meta)
        trajs[r.label] = scored_arrays(arrays, controller, res, r.scenario)
        if not r.variant:
            start = r.start if r.leak == "zero" else f"{r.start}, leak to W(0)"
            summaries[r.label] = (res, d, r.gain_set, start)
        else:  # an ablation variant: its own table
            variants[r.label] = d

    claims = score_claims(
        trajs,
        t1=t1,
        steady_from=steady_from,
        training=training_record(w0_meta),
        umax=float(SCENARIOS["sim-uncertain"].umax),
    )
    files["claims.json"] = claims_json(claims).encode()
    real = real_bench_claim(trajs, t1=t1, steady_from=steady_from)
    real_tuned = real_bench_claim(trajs, t1=t1, steady_from=steady_from, gains="real")
    limits = {
        r.label: hydraulic_limits(trajs[r.label], r.scenario.plant(), float(r.scenario.umax))
        for r in plan
        if r.label in {_label(*run) for run in REAL_RUNS}
    }
    ablation = ablation_table({**{k: v[1] for k, v in summaries.items()}, **variants}, trajs)
    files["bench_real.json"] = bench_real_json(real, ablation, real_tuned, limits).encode()
    pictures = figure_files(trajs)
    files.update(pictures)
    figures = list(pictures)
    elapsed = time.perf_counter() - t_start
    report = render_report(
        summaries,
        claims,
        figures,
        bench_docs,
        real=real,
        real_tuned=real_tuned,
        limits=limits,
        ablation=ablation,
        quick=quick,
        t1=t1,
        steady_from=steady_from,
        elapsed=elapsed,
        programs=(len(built), float(sum(built)), float(traced), int(loaded)),
    )
    files["REPORT.md"] = report.encode()
    folder.record()
    write_all({out / name: data for name, data in files.items()})
    return Reproduction(
        out=out,
        plan=plan,
        claims=claims,
        real=real,
        real_tuned=real_tuned,
        limits=limits,
        ablation=ablation,
        summaries=summaries,
        trajs=trajs,
        figures=figures,
        report=report,
        elapsed_s=elapsed,
        programs=len(built),
        compile_s=float(sum(built)),
        trace_s=float(traced),
        loaded=loaded,
    )
