"""The main job: every scenario of SPEC section 3 with the controllers the paper compares there,
the figures, ``claims.json`` and ``REPORT.md``."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from . import _claims as C
from ._errors import EhaarmError
from ._gains import bench_gains_path, load_gains_file
from ._io import atomic_write_text, load_npz, save_trajectory, shipped_weights_path
from ._plots import plot_estimates, plot_pressures, plot_tracking, save_figure
from ._run import make_controller, run, summary_dict, trajectory_arrays
from ._scenarios import SCENARIOS, STEADY_FROM_S

# (scenario, controller, gain set) in the paper's order; "bench" is the shipped 5 ms set.
RUNS = (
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
    # what the paper's simulation gains do at 5 ms (C3 T = 10)
    ("bench-a", "annc", "paper"),
    ("bench-b", "tbc", "paper"),
    # diagnosis of claim 3: the same runs started on the demand, q(0) = q_d(0), at rest
    ("sim-uncertain", "tbc", "paper", "demand"),
    ("sim-uncertain", "annc", "paper", "demand"),
    # diagnosis of claim 5: the ANNC with its weights leaking towards W(0) instead of zero
    ("sim-tbc", "annc", "paper", "rest", "prior"),
)
QUICK_T1 = 4.0
PAPER = {
    1: "Sec. IV-A, Figs. 3-5: ANNC |e_i| < 2 deg in steady state; PID currents surpass 100 mA near t = 0; "
    "ANNC has better (smaller) steady errors than PID.",
    2: "Sec. IV-B, Figs. 7-10: after 5 s both errors within 1 deg; TBC current larger than ANNC's and surpasses 20 mA.",
    3: "Sec. IV-C, Figs. 11-13: errors restricted in the PPC by TBC and ANNC; saturation at the shoulder by TBC; "
    "TBC currents larger than ANNC's.",
    4: "Fig. 6: MSE goals 0.1 and 0.15 reached with 68 and 57 nodes.",
    5: "Fig. 9: model estimation error constrained in a satisfactory neighbourhood.",
    6: "Sec. V, Figs. 17-24: steady errors of ANNC less than 4 deg on the bench.",
}


def training_record(w0_meta: dict | None) -> dict | None:
    """The held-out MSE per joint, the goals and the target normalisation from W(0)'s meta."""
    mse = (w0_meta or {}).get("mse") or {}
    if "val_norm" not in mse:
        return None
    return {
        "mse_heldout": list(mse["val_norm"]),
        "goal": mse.get("goal_norm", [0.1, 0.15]),
        "mse_heldout_raw_Nm2": mse.get("val_raw_Nm2"),
        "normalisation": w0_meta.get("target_normalisation", ""),
        "command": w0_meta.get("command", ""),
    }


def _label(scenario, ctrl, gains, start="rest", leak="zero"):
    paper_at_bench = gains == "paper" and scenario.startswith("bench") and ctrl != "pid"
    return (
        f"{scenario}_{ctrl}"
        + ("_paper-gains" if paper_at_bench else "")
        + ("_from-demand" if start == "demand" else "")
        + ("_leak-prior" if leak == "prior" else "")
    )


def reproduce(out: Path, *, quick: bool = False, log=print, w0=None, gains=None) -> dict:
    """Run :data:`RUNS` into ``out``. ``gains``: a gains file used by the TBC and ANNC in
    every run that is not a 'paper gains' reference (default: the paper's gains on sim-*,
    the shipped bench set on bench-*)."""
    out = Path(out)
    t_start = time.perf_counter()
    bench_file = bench_gains_path()
    if not bench_file.is_file():
        raise EhaarmError(f"bench gain set {bench_file} is missing; reinstall ehaarm")
    bench = load_gains_file(bench_file)
    bench_doc = json.loads(bench_file.read_text())
    user = load_gains_file(gains) if gains is not None else None
    w0_path = Path(w0) if w0 else shipped_weights_path()
    w0_meta = load_npz(w0_path, "weights")[1] if w0_path.is_file() else None
    t1 = QUICK_T1 if quick else 20.0
    steady_from = t1 / 2 if quick else STEADY_FROM_S
    from . import __version__

    plan = []
    for sc_name, ctrl, gset, *variant in RUNS:
        start, leak = (list(variant) + ["rest", "zero"][len(variant) :])[:2]
        label = _label(sc_name, ctrl, gset, start, leak)
        if user is not None and not label.endswith("_paper-gains"):
            gset = "user"
        plan.append(
            (sc_name, ctrl, gset, start, leak, label, {"bench": bench, "user": user}.get(gset))
        )
    # refuse a bad W(0) or gains file before anything is written
    for _, ctrl, _, _, leak, _, g in plan:
        make_controller(ctrl, w0=w0, gains=g, leak_to=leak)
    out.mkdir(parents=True, exist_ok=True)

    trajs, summaries = {}, {}
    for i, (sc_name, ctrl, gset, start, leak, label, gains) in enumerate(plan, start=1):
        sc = SCENARIOS[sc_name]
        q0 = None if start == "rest" else (np.asarray(sc.demand()(0.0)) * 180 / math.pi).tolist()
        res = run(
            sc, ctrl, t1=t1, gains=gains, w0=w0, steady_from=steady_from, q0_deg=q0, leak_to=leak
        )
        arrays = trajectory_arrays(res)
        meta = dict(
            res.meta,
            package_version=__version__,
            gain_set=gset,
            summary=summary_dict(res),
            command="ehaarm reproduce" + (" --quick" if quick else ""),
        )
        save_trajectory(out / f"{label}.npz", arrays, meta)
        trajs[label] = arrays
        d = summary_dict(res)
        summaries[label] = (res, d, gset, start if leak == "zero" else f"{start}, leak to W(0)")
        log(
            f"[{i:2d}/{len(RUNS)}] {label:28s} {d['status']:22s} steady |e| "
            f"{d['steady_max_abs_e_deg'][0]:7.3f} {d['steady_max_abs_e_deg'][1]:7.3f} deg, "
            f"peak u {d['peak_u_mA'][0]:7.1f} {d['peak_u_mA'][1]:7.1f} mA  "
            f"({res.wall_s:.1f} s + compile {res.compile_s:.1f} s)"
        )

    umax_unc = SCENARIOS["sim-uncertain"].umax
    claims = [
        C.claim1(trajs["sim-pid_pid"], trajs["sim-pid_annc"], t1, steady_from),
        C.claim2(trajs["sim-tbc_tbc"], trajs["sim-tbc_annc"], t1, min(5.0, steady_from)),
        C.claim3(
            trajs["sim-uncertain_tbc"],
            trajs["sim-uncertain_annc"],
            t1,
            umax_unc,
            from_demand=(
                trajs["sim-uncertain_tbc_from-demand"],
                trajs["sim-uncertain_annc_from-demand"],
            ),
        ),
        C.claim4(training_record(w0_meta)),
        C.claim5(trajs["sim-tbc_annc"], steady_from, leak_prior=trajs["sim-tbc_annc_leak-prior"]),
        C.claim6(
            {"bench-a": trajs["bench-a_annc"], "bench-b": trajs["bench-b_annc"]}, t1, steady_from
        ),
    ]
    atomic_write_text(
        out / "claims.json", json.dumps([c.to_json() for c in claims], indent=2) + "\n"
    )
    figures = write_figures(out, trajs)
    elapsed = time.perf_counter() - t_start
    report = render_report(
        summaries,
        claims,
        figures,
        bench_doc,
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
    return {"claims": claims, "summaries": summaries, "elapsed_s": elapsed}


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


def render_report(summaries, claims, figures, bench_doc, *, quick, t1, steady_from, elapsed) -> str:
    lines = ["# Reproduction report", ""]
    lines += [
        f"Generated by `ehaarm reproduce{' --quick' if quick else ''}`: horizon {t1:g} s, steady state "
        f"t >= {steady_from:g} s, continuous-time control for sim-*, 5 ms zero-order hold for bench-*. "
        f"Runs start at rest at the lower joint limits (the default initial state; the paper gives none), "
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
            f"| {sc} | {ctrl.upper()} | {gset} | {start.replace('rest', 'lower limits').replace('demand', 'on demand')} | {status} | {_fmt_pair(d['steady_max_abs_e_deg'], 3)} | "
            f"{_fmt_pair(d['rms_e_deg'], 3)} | {_fmt_pair(d['peak_u_mA'], 1)} | "
            f"{100 * d['saturated_fraction']:.1f} % | {'yes' if d['envelope_held'] else 'no'} |"
        )
    lines += [
        "",
        "Steady values are '-' where a run stopped before the steady window. Statistics of a "
        "stopped run cover only the time before the stop.",
        "",
    ]
    lines += [
        "## Claims",
        "",
        "| # | the paper says | we measured | reproduced | likely reason where not |",
        "|---|---|---|---|---|",
    ]
    for c in claims:
        measured = "; ".join(f"{k} = {v}" for k, v in c.to_json()["measured"].items())
        reasons = "; ".join(ch.reason_if_failed for ch in c.checks if not ch.passed)
        cells = [str(c.id), PAPER[c.id], measured, "yes" if c.reproduced else "**no**", reasons]
        lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    lines += ["", "## Bench gains", ""]
    lines += [
        f"The paper's simulation gains are unstable under a 5 ms zero-order hold (C3 T = 2000 x 0.005 = 10): "
        f"see the `paper-gains` rows above and `bench_paper-gains.png`. The bench rows use the shipped "
        f"set `data/bench_gains.json`: `{json.dumps(bench_doc.get('gains'))}`."
    ]
    if bench_doc.get("rationale") or bench_doc.get("hand_chosen"):
        hc = bench_doc.get("rationale") or bench_doc.get("hand_chosen")
        lines += ["", f"Rationale: {hc if isinstance(hc, str) else json.dumps(hc)}"]
    lines += ["", "## Figures", ""] + [f"- `{f}`" for f in figures] + [""]
    return "\n".join(lines)


def main_cli(out, quick, w0=None, gains=None) -> int:
    reproduce(
        Path(out),
        quick=quick,
        w0=w0,
        gains=gains,
        log=lambda s: print(s, flush=True, file=sys.stdout),
    )
    return 0
