"""The main job: every scenario of docs/model.md with the controllers the paper compares there,
the figures, ``claims.json`` and ``REPORT.md``."""

from __future__ import annotations

import functools
import json
import math
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from ..._compute import run_many
from ..._control._backstepping import Backstepping
from ..._control._gains import (
    BENCH_CONTROLLERS,
    applicable_gains,
    bench_gains,
    bench_gains_path,
    load_gains_file,
)
from ..._errors import EhaarmError
from ..._io import atomic_write_text, json_default, load_npz, save_trajectory, shipped_weights_path
from ..._plots import plot_estimates, plot_pressures, plot_tracking, save_figure
from ..._registry import make_controller
from ..._simulate import SCENARIOS, STEADY_FROM_S, run, summary_dict, trajectory_arrays
from ..._units import DEG
from ..._version import __version__
from . import _claims as C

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
)
# (realistic scenario, controller): each effect switched off in turn (Scenario.ablation)
ABLATION = (("bench-b-real", "tbc"), ("bench-a-real", "annc"))
QUICK_T1 = 4.0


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
        + ("_from-demand" if start == "demand" else "")
        + ("_leak-prior" if leak == "prior" else "")
        + (f"_{variant.replace(' ', '-')}" if variant else "")
    )


def _plan_runs() -> list:
    """(scenario, controller, gain set, start, leak, label, ablation variant or "") of every
    run: :data:`RUNS`,
    :data:`REAL_RUNS` and the ablation's variants (its "none" variant is the paper's bench
    run of :data:`RUNS`, not run again)."""
    plan = []
    for sc_name, ctrl, gset, *variant in RUNS + REAL_RUNS:
        start, leak = (list(variant) + ["rest", "zero"][len(variant) :])[:2]
        label = _label(sc_name, ctrl, gset, start, leak)
        plan.append((SCENARIOS[sc_name], ctrl, gset, start, leak, label, ""))
    for sc_name, ctrl in ABLATION:
        for v, sc in SCENARIOS[sc_name].ablation().items():
            if v != "none":
                label = _label(sc_name, ctrl, "bench", variant=v)
                plan.append((sc, ctrl, "bench", "rest", "zero", label, v))
    return plan


def ablation_label(case, variant: str) -> str:
    """The run label of an ablation variant ("all effects", "without ...", "none")."""
    sc_name, ctrl = case
    if variant == "all effects":
        return _label(sc_name, ctrl, "bench")
    if variant == "none":
        return _label(sc_name.removesuffix("-real"), ctrl, "bench")
    return _label(sc_name, ctrl, "bench", variant=variant)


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


def real_bench_claim(trajs: dict, *, t1: float, steady_from: float):
    """Claim 6's statements scored on the realistic bench runs (:data:`REAL_RUNS`), which
    stand in for the paper's bench runs of the same controllers."""
    runs = {
        _label(sc, ctrl, g).replace("-real", ""): trajs[_label(sc, ctrl, g)]
        for sc, ctrl, g in REAL_RUNS
    }
    claims = C.score_claims(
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
    import re

    if isinstance(x, str):
        return re.sub(r"\bbench-([ab])\b(?!-real)", r"bench-\1-real", x)
    if isinstance(x, dict):
        return {_real_names(k): _real_names(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_real_names(v) for v in x)
    return x


def reproduce(out: Path, *, quick: bool = False, log=print, w0=None, gains=None) -> dict:
    """Run :data:`RUNS` into ``out``. ``gains``: a gains file used by the TBC and ANNC in
    every run that is not a 'paper gains' reference (default: the paper's gains on sim-*,
    the controller's shipped bench set on bench-*)."""
    out = Path(out)
    t_start = time.perf_counter()
    bench = {c: bench_gains(c) for c in BENCH_CONTROLLERS}
    bench_docs = {c: json.loads(bench_gains_path(c).read_text()) for c in BENCH_CONTROLLERS}
    user = load_gains_file(gains) if gains is not None else None
    w0_path = Path(w0) if w0 else shipped_weights_path()
    w0_meta = load_npz(w0_path, "weights")[1] if w0_path.is_file() else None
    t1 = QUICK_T1 if quick else 20.0
    steady_from = t1 / 2 if quick else STEADY_FROM_S
    plan = []
    for sc, ctrl, gset, start, leak, label, variant in _plan_runs():
        # the user's gains replace the set of every run whose controller they apply to
        if (
            user is not None
            and not label.endswith("_paper-gains")
            and applicable_gains(make_controller(ctrl, w0=w0), user)
        ):
            gset = "user"
        g = {"bench": bench.get(ctrl), "user": user}.get(gset)
        plan.append((sc, ctrl, gset, start, leak, label, g, variant))
    if user is not None and not any(p[2] == "user" for p in plan):
        raise EhaarmError(
            f"none of the gains in {str(gains)!r} ({', '.join(user)}) is a gain of PID, TBC "
            "or ANNC; give a gains file from ehaarm tune"
        )
    # refuse a bad W(0) or gains file before anything is written
    for _, ctrl, _, _, leak, _, g, _ in plan:
        make_controller(ctrl, w0=w0, gains=g, leak_to=leak)
    out.mkdir(parents=True, exist_ok=True)

    def job(sc, ctrl, start, leak, gains):
        q0 = None if start == "rest" else (np.asarray(sc.demand()(0.0)) / DEG).tolist()
        controller = make_controller(ctrl, w0=w0, gains=gains, leak_to=leak)
        res = run(
            sc,
            ctrl,
            controller=controller,
            t1=t1,
            gains=gains,
            w0=w0,
            steady_from=steady_from,
            q0_deg=q0,
            leak_to=leak,
        )
        return res, controller, summary_dict(res)

    finished = []

    def done(i, result):
        res, _, d = result
        finished.append(i)
        log(
            f"[{len(finished):2d}/{len(plan)}] {plan[i][5]:44s} {d['status']:22s} steady |e| "
            f"{d['steady_max_abs_e_deg'][0]:7.3f} {d['steady_max_abs_e_deg'][1]:7.3f} deg, "
            f"peak u {d['peak_u_mA'][0]:7.1f} {d['peak_u_mA'][1]:7.1f} mA  "
            f"({res.wall_s:.1f} s + compile {res.compile_s:.1f} s)"
        )

    results = run_many(
        [
            functools.partial(job, sc, ctrl, start, leak, gains)
            for sc, ctrl, _, start, leak, _, gains, _ in plan
        ],
        on_done=done,
    )
    trajs, summaries, variants = {}, {}, {}
    for (sc, _, gset, start, leak, label, _, variant), (res, controller, d) in zip(plan, results):
        arrays = trajectory_arrays(res)
        meta = dict(
            res.meta,
            package_version=__version__,
            gain_set=gset,
            summary=d,
            command="ehaarm reproduce" + (" --quick" if quick else ""),
            **({"ablation": variant} if variant else {}),
        )
        save_trajectory(out / f"{label}.npz", arrays, meta)
        trajs[label] = scored_arrays(arrays, controller, res, sc)
        if not variant:
            summaries[label] = (res, d, gset, start if leak == "zero" else f"{start}, leak to W(0)")
        else:  # an ablation variant: its own table
            variants[label] = d

    claims = C.score_claims(
        trajs,
        t1=t1,
        steady_from=steady_from,
        training=training_record(w0_meta),
        umax=float(SCENARIOS["sim-uncertain"].umax),
    )
    atomic_write_text(
        out / "claims.json", json.dumps([c.to_json() for c in claims], indent=2) + "\n"
    )
    real = real_bench_claim(trajs, t1=t1, steady_from=steady_from)
    done = {**{k: v[1] for k, v in summaries.items()}, **variants}
    ablation = {
        f"{sc_name}:{ctrl}": {
            v: ablation_row(
                done[ablation_label((sc_name, ctrl), v)], trajs[ablation_label((sc_name, ctrl), v)]
            )
            for v in ["all effects", *SCENARIOS[sc_name].ablation()]
        }
        for sc_name, ctrl in ABLATION
    }
    atomic_write_text(
        out / "bench_real.json",
        json.dumps(
            {
                "options": SCENARIOS["bench-b-real"].options,
                "claim": real.to_json(),
                "ablation": ablation,
            },
            indent=2,
            default=json_default,
        )
        + "\n",
    )
    figures = write_figures(out, trajs)
    elapsed = time.perf_counter() - t_start
    report = render_report(
        summaries,
        claims,
        figures,
        bench_docs,
        real=real,
        ablation=ablation,
        quick=quick,
        t1=t1,
        steady_from=steady_from,
        elapsed=elapsed,
    )
    atomic_write_text(out / "REPORT.md", report)
    log(
        f"wrote {out}/REPORT.md, claims.json, {len(figures)} figures, {len(trajs)} trajectories "
        f"in {elapsed:.0f} s"
    )
    return {"claims": claims, "summaries": summaries, "trajs": trajs, "elapsed_s": elapsed}


FIGURES = (
    (
        "fig03-05_sim-pid.png",
        ("sim-pid_pid", "sim-pid_annc"),
        "Figs. 3-5, sim-pid (IV-A): PID vs ANNC",
        0,
    ),
    (
        "fig07-10_sim-tbc.png",
        ("sim-tbc_tbc", "sim-tbc_annc"),
        "Figs. 7-8, 10, sim-tbc (IV-B): TBC vs ANNC",
        0,
    ),
    (
        "fig11-13_sim-uncertain.png",
        ("sim-uncertain_tbc", "sim-uncertain_annc"),
        "Figs. 11-13, sim-uncertain (IV-C): TBC vs ANNC, perturbed plant, 20 mA",
        20.0,
    ),
    (
        "fig17-19_bench-a.png",
        ("bench-a_annc",),
        "Figs. 17-19, bench-a (V-A): ANNC, 5 ms ZOH, bench gains, 20 mA",
        20.0,
    ),
    (
        "fig21-23_bench-b.png",
        ("bench-b_pid", "bench-b_tbc", "bench-b_annc"),
        "Figs. 21-23, bench-b (V-B): PID, TBC, ANNC, 5 ms ZOH, 20 mA",
        20.0,
    ),
    (
        "fig21-23_bench-b-real.png",
        ("bench-b-real_pid", "bench-b-real_tbc", "bench-b-real_annc"),
        "bench-b-real: PID, TBC, ANNC on the realistic bench (supply, valve, delay, sensors)",
        20.0,
    ),
    (
        "bench_paper-gains.png",
        ("bench-a_annc_paper-gains", "bench-b_tbc_paper-gains"),
        "The paper's simulation gains at 5 ms (C3 T = 10)",
        20.0,
    ),
)
ESTIMATES = (
    ("fig09_sim-tbc_estimate.png", "sim-tbc_annc", "Fig. 9, sim-tbc: ANNC estimate W'S against F"),
    (
        "fig14_sim-uncertain_weights.png",
        "sim-uncertain_annc",
        "Figs. 9/14, sim-uncertain: estimate and weights",
    ),
    ("fig24_bench-b_estimate.png", "bench-b_annc", "Fig. 24, bench-b: ANNC estimate"),
)


def write_figures(out: Path, trajs: dict) -> list:
    written = []
    for fname, labels, title, umax in FIGURES:
        runs = {lab.split("_", 1)[1].upper(): trajs[lab] for lab in labels}
        save_figure(plot_tracking(runs, title=title, umax=umax or None), out / fname)
        written.append(fname)
    for fname, label, title in ESTIMATES:
        save_figure(plot_estimates(trajs[label], title=title), out / fname)
        written.append(fname)
    save_figure(
        plot_pressures({"ANNC": trajs["bench-a_annc"]}, title="Fig. 20, bench-a: load pressures"),
        out / "fig20_bench-a_pressures.png",
    )
    written.append("fig20_bench-a_pressures.png")
    return written


def _fmt_pair(x, nd):
    return " / ".join("-" if not math.isfinite(v) else f"{v:.{nd}f}" for v in x)


def render_report(
    summaries, claims, figures, bench_docs, *, real, ablation, quick, t1, steady_from, elapsed
) -> str:
    lines = ["# Reproduction report", ""]
    lines += [
        f"Generated by `ehaarm reproduce{' --quick' if quick else ''}`: horizon {t1:g} s, steady state "
        f"t >= {steady_from:g} s, continuous-time control for sim-*, 5 ms zero-order hold for bench-*. "
        f"Runs start at rest on the lower end stops, p_L = 0 (the default initial state; the paper gives none), "
        f"except the two 'on demand' diagnosis runs, which start at rest at q(0) = q_d(0). Wall time {elapsed:.0f} s on this machine.",
        "",
    ]
    lines += [
        "## Runs",
        "",
        "| scenario | controller | gains | start | status | steady max abs e (deg, j1 / j2) | RMS e (deg) | "
        "peak applied u (mA) | saturated time | PPC envelope held |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res, d, gset, start in summaries.values():
        sc, ctrl = res.meta["scenario"], res.meta["controller"]
        status = d["status"] + ("" if d["status"] == "ok" else f" at {d['t_stop_s']:.3f} s")
        lines.append(
            f"| {sc} | {ctrl.upper()} | {gset} | {start.replace('rest', 'on the stops').replace('demand', 'on demand')} | {status} | {_fmt_pair(d['steady_max_abs_e_deg'], 3)} | "
            f"{_fmt_pair(d['rms_e_deg'], 3)} | {_fmt_pair(d['peak_u_mA'], 1)} | "
            f"{100 * d['saturated_fraction']:.1f} % | {'yes' if d['envelope_held'] else 'no'} |"
        )
    lines += [
        "",
        "Steady values are '-' where a run stopped before the steady window. Statistics of a "
        "stopped run cover only the time before the stop.",
        "",
    ]
    lines += render_claims(claims)
    lines += ["", "## Bench gains", ""]
    lines += [
        "The paper's simulation gains are unstable under a 5 ms zero-order hold (C3 T = 2000 x 0.005 = 10): "
        "see the `paper-gains` rows above and `bench_paper-gains.png`. The bench rows use each "
        "controller's shipped set, tuned by `ehaarm tune` from the paper's gains (the PID keeps "
        "the paper's, which are stable at 5 ms):",
        "",
    ]
    for c, doc in bench_docs.items():
        held = (doc.get("heldout") or {}).get("table", {}).get("tuned", {})
        rate = held.get("envelope_held_frac")
        lines.append(
            f"- {c.upper()}, `data/bench_gains_{c}.json`: `{json.dumps(doc.get('gains'))}`; "
            f"made by `{_tuning_command(doc.get('meta', {}).get('command', '?'))}`"
            + (
                f"; on its 256 held-out plants the envelope held on {100 * rate:.1f} %, mean "
                f"loss {held['loss_mean']:.1f} deg^2"
                if rate is not None
                else ""
            )
            + "."
        )
    lines += ["", *render_real_bench(real, ablation, t1=t1, steady_from=steady_from)]
    lines += ["", "## Figures", ""] + [f"- `{f}`" for f in figures] + [""]
    return "\n".join(lines)


def render_real_bench(real, ablation: dict, *, t1: float, steady_from: float) -> list:
    """The realistic bench's section: claim 6's statements on the ``-real`` runs and the
    ablation table (each effect switched off in turn)."""
    opts = SCENARIOS["bench-b-real"].options
    lines = [
        "## The realistic bench",
        "",
        "`bench-a-real` and `bench-b-real` are the bench scenarios with the plant options of "
        "docs/model.md: "
        + ", ".join(f"{k} = {v:g}" for k, v in opts.items())
        + ". The paper's bench statements (claim 6) scored on them, each controller with the "
        "gains of its bench row above:",
        "",
        *render_claims([real], summary=False, where=" on the realistic bench"),
        "",
        "### Ablation",
        "",
        f"Each effect switched off in turn ({t1:g} s runs; steady state t >= {steady_from:g} s; "
        "'-' where the run stopped before it; chatter: the RMS of the commanded current's "
        "change per saved step). 'none' is the paper's bench plant.",
    ]
    for case, rows in ablation.items():
        sc_name, ctrl = case.split(":")
        lines += [
            "",
            f"{sc_name}, {ctrl.upper()}:",
            "",
            "| effects | envelope held | steady max abs e (deg) | RMS e (deg) | saturated | "
            "chatter (mA) |",
            "|---|---|---|---|---|---|",
        ]
        for v, r in rows.items():
            held = "yes" if r["envelope_held"] else f"no, left at {r['t_stop_s']:.2f} s"
            if not r["envelope_held"] and r["status"] == "ok":
                held = "no"
            lines.append(
                f"| {v} | {held} | {_fmt_pair(r['steady_max_abs_e_deg'], 3)} | "
                f"{_fmt_pair(r['rms_e_deg'], 3)} | {100 * r['saturated_fraction']:.1f} % | "
                f"{_fmt_pair(r['chatter_mA'], 3)} |"
            )
    return lines


def _tuning_command(command: str) -> str:
    """A tuning command without the options that do not change the gains it finds (its
    output paths and --compare files; the file's metadata keeps the whole command)."""
    words, out, skip = command.split(), [], False
    for w in words:
        if skip:
            skip = False
        elif w in ("--out", "--plot", "--compare"):
            skip = True
        else:
            out.append(w)
    return " ".join(out)


_VERDICT = {True: "yes", False: "**no**", None: "n/a"}


def _cell(x) -> str:
    if isinstance(x, dict):
        return "; ".join(f"{k}: {_cell(v)}" for k, v in x.items())
    if isinstance(x, (list, tuple)):
        return " / ".join(_cell(v) for v in x)
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def render_claims(claims, summary: bool = True, where: str = "") -> list:
    """The claims summary (``summary``) and, per claim, its statement table; ``where``
    follows the claim's number in its heading (e.g. " on the realistic bench")."""

    def row(cells):
        return (
            "| " + " | ".join(str(x).replace("|", "\\|").replace("\n", " ") for x in cells) + " |"
        )

    lines = (
        []
        if not summary
        else [
            "## Claims",
            "",
            "Each claim is split into the statements the paper makes for it (quoted word for word). "
            "A claim is reproduced when every scorable statement holds (n/a: none scorable); a "
            "statement is n/a where it cannot be scored (its reason says why). Failing statements "
            "show evidence computed from the trajectories: saturated time (|u_cmd| > umax), time "
            "on the end stops, the envelope margin, and the RMS of the three terms of alpha2 in "
            "(21)/(30) (-r z1, F, -C2 z2, in N m).",
            "",
            "| # | claim | paper | statements held / scorable / all | reproduced |",
            "|---|---|---|---|---|",
        ]
    )
    for c in claims if summary else ():
        sts = c.statements
        scored = [s for s in sts if s.holds is not None]
        held = sum(1 for s in scored if s.holds)
        lines.append(
            row(
                [
                    c.id,
                    c.text,
                    c.paper_section,
                    f"{held} / {len(scored)} / {len(sts)}",
                    _VERDICT[c.reproduced],
                ]
            )
        )
    for c in claims:
        lines += [
            "",
            f"### Claim {c.id}{where} ({c.paper_section}): {_VERDICT[c.reproduced]}",
            "",
            c.text,
            "",
            "| # | the paper says | where | measure | window | threshold | value | holds | "
            "evidence / reason |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for k, s in enumerate(c.statements, start=1):
            j = s.to_json()
            lines.append(
                row(
                    [
                        f"S{c.id}.{k}",
                        f'"{s.quote}"',
                        s.where,
                        s.measure,
                        s.window,
                        s.threshold,
                        _cell(j["value"]),
                        _VERDICT[s.holds],
                        s.reason,
                    ]
                )
            )
    return lines


def main_cli(out, quick, w0=None, gains=None) -> int:
    reproduce(
        Path(out),
        quick=quick,
        w0=w0,
        gains=gains,
        log=lambda s: print(s, flush=True, file=sys.stdout),
    )
    return 0
