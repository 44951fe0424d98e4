"""A sweep's summary table, its JSON and text forms, and its plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..._simulate._closed_loop import ENVELOPE, OK, STATUS_NAMES
from ._config import SweepConfig

# ----------------------------------------------------------------------------- summary
# (label, function of the results dict -> per-sample scalar, unit)
SUMMARY_METRICS = (
    ("steady |e1|", lambda r: r["steady_max_e"][:, 0], "deg"),
    ("steady |e2|", lambda r: r["steady_max_e"][:, 1], "deg"),
    ("rms e1", lambda r: r["rms_e"][:, 0], "deg"),
    ("rms e2", lambda r: r["rms_e"][:, 1], "deg"),
    ("peak |u1|", lambda r: r["peak_u"][:, 0], "mA"),
    ("peak |u2|", lambda r: r["peak_u"][:, 1], "mA"),
    ("sat frac", lambda r: r["sat_frac"], "-"),
    ("int u1^2", lambda r: r["u2_int"][:, 0], "mA^2 s"),
    ("int u2^2", lambda r: r["u2_int"][:, 1], "mA^2 s"),
    ("min margin", lambda r: r["min_margin"], "-"),
    ("on stop 1", lambda r: r["t_contact"][:, 0], "s"),
    ("on stop 2", lambda r: r["t_contact"][:, 1], "s"),
)


def summarize(results: dict, names) -> dict:
    """Per controller: status counts; median and 95th percentile of each metric over the
    samples that ran to the end (status ok) only; envelope-held rate and saturation rate over
    the samples that did not fail (ok or envelope violated); and, per metric, the varied
    parameter with the largest |Spearman rank correlation|."""
    from scipy.stats import spearmanr

    summary = {}
    for ctrl, r in results.items():
        st = r["status"]
        ok = st == OK
        failed = (st != OK) & (st != ENVELOPE)
        judged = ~failed
        held = ok & r["envelope_held"].astype(bool)
        # a run that left the envelope (usually on the rail) still counts as saturated
        sat = judged & (r["sat_frac"] > 0)
        entry = {
            "samples": int(st.size),
            "status": {STATUS_NAMES[c]: int(np.sum(st == c)) for c in STATUS_NAMES},
            "failures": int(np.sum(failed)),
            "envelope_held_rate": float(np.sum(held) / max(np.sum(judged), 1)),
            "saturation_rate": float(np.sum(sat) / max(np.sum(judged), 1)),
            "metrics": {},
        }
        for label, fn, unit in SUMMARY_METRICS:
            v = np.asarray(fn(r), float)[ok]
            v = v[np.isfinite(v)]
            d = {
                "unit": unit,
                "n": int(v.size),
                "median": float(np.median(v)) if v.size else float("nan"),
                "p95": float(np.percentile(v, 95)) if v.size else float("nan"),
            }
            if v.size >= 3:
                x = r["factors"][ok][np.isfinite(np.asarray(fn(r), float)[ok])]
                rho = []
                for j in range(x.shape[1]):
                    if np.ptp(x[:, j]) == 0 or np.ptp(v) == 0:
                        rho.append(0.0)
                    else:
                        rho.append(float(spearmanr(x[:, j], v).statistic))
                j = int(np.argmax(np.abs(rho)))
                d["driver"] = names[j]
                d["driver_rank_corr"] = rho[j]
            entry["metrics"][label] = d
        summary[ctrl] = entry
    return summary


def format_summary(summary: dict) -> str:
    lines = []
    for ctrl, e in summary.items():
        st = e["status"]
        lines.append(
            f"{ctrl.upper()}: {e['samples']} samples; ok {st['ok']}, envelope violated "
            f"{st['PPC envelope violated']}, failures {e['failures']} (non-finite "
            f"{st['non-finite state']}, solver {st['solver failure']}); envelope held "
            f"{100 * e['envelope_held_rate']:.1f} %, saturated {100 * e['saturation_rate']:.1f} %"
        )
        lines.append(
            f"  {'metric (ok samples)':22s} {'median':>10s} {'p95':>10s}  driver (rank corr.)"
        )
        for label, d in e["metrics"].items():
            drv = f"{d['driver']} ({d['driver_rank_corr']:+.2f})" if "driver" in d else ""
            lines.append(
                f"  {label + ' [' + d['unit'] + ']':22s} {d['median']:10.4g} {d['p95']:10.4g}  {drv}"
            )
    return "\n".join(lines)


def _metric_panels():
    """A figure with one panel per summary metric, five to a row."""
    from ..._plots import _plt

    n, cols = len(SUMMARY_METRICS), 5
    rows = -(-n // cols)
    return _plt().subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), constrained_layout=True)


def plot_distributions(results: dict):
    """Histograms of each summary metric per controller (ok samples only)."""
    fig, axes = _metric_panels()
    for ax, (label, fn, unit) in zip(np.ravel(axes), SUMMARY_METRICS):
        for ctrl, r in results.items():
            v = np.asarray(fn(r), float)[r["status"] == OK]
            v = v[np.isfinite(v)]
            if v.size:
                ax.hist(v, bins=min(30, max(5, v.size // 4)), histtype="step", label=ctrl.upper())
        ax.set_xlabel(f"{label} [{unit}]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle("metric distributions (samples that ran to the end)")
    return fig


def plot_drivers(results: dict, summary: dict, names):
    """Each metric against the varied parameter with the largest |rank correlation| (per
    metric, taken from the first controller that has one)."""
    fig, axes = _metric_panels()
    for ax, (label, fn, unit) in zip(np.ravel(axes), SUMMARY_METRICS):
        driver = next(
            (
                summary[c]["metrics"][label].get("driver")
                for c in summary
                if "driver" in summary[c]["metrics"][label]
            ),
            None,
        )
        if driver is None:
            ax.set_axis_off()
            continue
        j = list(names).index(driver)
        for ctrl, r in results.items():
            ok = r["status"] == OK
            ax.plot(
                r["factors"][ok, j], np.asarray(fn(r), float)[ok], ".", ms=3, label=ctrl.upper()
            )
            bad = ~ok
            if np.any(bad):
                ax.plot(r["factors"][bad, j], np.zeros(np.sum(bad)), "x", ms=4, color="r")
        ax.set_xlabel(f"{driver} factor")
        ax.set_ylabel(f"{label} [{unit}]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle("each metric against the parameter that matters most (x: stopped samples)")
    return fig


def write_outputs(out, cfg: SweepConfig, results: dict, summary: dict) -> None:
    from ..._io import atomic_write_text, save_npz
    from ..._plots import save_figure

    out = Path(out)
    for ctrl, r in results.items():
        save_npz(
            out / f"results_{ctrl}.npz",
            {**r, "names": np.asarray(cfg.vary.names)},
            {"controller": ctrl, "settings": cfg.to_dict()},
            "sweep results",
        )
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    atomic_write_text(out / "summary.txt", format_summary(summary) + "\n")
    save_figure(plot_distributions(results), out / "dist.png")
    save_figure(plot_drivers(results, summary, cfg.vary.names), out / "drivers.png")
