"""The held-out check of a controller: its cost and metrics on plants drawn apart from the
training and validation plants (:func:`evaluate`), one summary row of them
(:func:`summarise`) and a Markdown table of such rows (:func:`format_table`).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..._compute import kept_jit
from ..._simulate import metrics
from .._robustness._sampling import DEFAULT_RANGE
from .._robustness._stats import clopper_pearson
from ._loss import rollout_cost
from ._param import format_values
from ._problem import Problem, draw_plants


@kept_jit
def _eval_chunk(controller, problem: Problem, factors):
    def one(f):
        plant, r, s = problem.rollout(controller, f)
        cost = rollout_cost(r, s, controller, problem.weights, problem.umax)
        m = metrics(r, s, problem.umax)
        return cost, m, r.status

    return eqx.filter_vmap(one)(factors)


def evaluate(
    controller,
    problem: Problem,
    *,
    n: int = 256,
    seed: int = 0,
    chunk: int = 16,
    factor_range=DEFAULT_RANGE,
) -> dict:
    """Held-out check: cost and metrics of ``controller`` on ``n`` plants drawn with
    ``seed`` (vmapped ``simulate`` + ``metrics``, in chunks of ``chunk`` plants).

    Returns per-plant arrays (numpy): loss parts, steady_max_e (n, 2) [deg], rms_e,
    peak_u [mA], sat_frac, envelope_held, status."""
    factors = jnp.asarray(draw_plants(seed, n, problem.perturb, factor_range))
    out: dict = {}
    for i in range(0, n, chunk):
        f = factors[i : i + chunk]
        if f.shape[0] < chunk:  # pad the last chunk so that one compilation serves all
            f = jnp.concatenate([f, jnp.broadcast_to(f[-1:], (chunk - f.shape[0], f.shape[1]))])
        cost, m, status = _eval_chunk(controller, problem, f)
        k = min(chunk, n - i)
        rows = {
            **{f"loss_{p}": v for p, v in cost.items()},
            "steady_max_e": m.steady_max_e,
            "rms_e": m.rms_e,
            "peak_u": m.peak_u,
            "sat_frac": m.sat_frac,
            "min_margin": m.min_margin,
            "envelope_held": m.envelope_held & (status == 0),
            "status": status,
        }
        for key, v in rows.items():
            out.setdefault(key, []).append(np.asarray(v)[:k])
    return {k: np.concatenate(v) for k, v in out.items()}


def paired_change(before, after, confidence: float = 0.95) -> dict:
    """The change of the loss from ``before`` to ``after``, the same plants' losses under two
    gain sets: the mean of the per-plant differences after - before and its two-sided
    Student-t interval at ``confidence`` (``scipy.stats.ttest_rel``; the plants are the
    samples, so their spread from one to the next cancels). With fewer than 2 plants, or
    a non-finite loss, the interval is (nan, nan)."""
    d = np.asarray(after, float) - np.asarray(before, float)
    lo = hi = math.nan
    if d.size >= 2 and np.all(np.isfinite(d)):
        if np.all(d == d[0]):  # no spread: the difference is exact
            lo = hi = float(d[0])
        else:
            # scipy.stats adds seconds to the package's import; only this comparison needs it
            from scipy.stats import ttest_rel

            ci = ttest_rel(np.asarray(after, float), np.asarray(before, float))
            lo, hi = (float(x) for x in ci.confidence_interval(confidence))
    return {
        "plants": int(d.size),
        "mean": float(np.mean(d)) if d.size else math.nan,
        "confidence": confidence,
        "ci": [lo, hi],
    }


def summarise(ev: dict) -> dict:
    """One row of the held-out table."""
    tot = ev["loss_total"]
    ok = ev["status"] == 0
    e = ev["steady_max_e"]
    if np.all(np.isnan(e)):  # no steady window (t1 < 10 s) or no run that finished
        ok = np.zeros_like(ok)
    return {
        "plants": int(tot.size),
        "loss_mean": float(np.mean(tot)),
        "loss_median": float(np.median(tot)),
        "loss_p90": float(np.percentile(tot, 90)),
        "loss_worst": float(np.max(tot)),
        "envelope_held_frac": float(np.mean(ev["envelope_held"])),
        # exact 95 % Clopper-Pearson interval of the envelope-held rate
        "envelope_held_ci": list(
            clopper_pearson(int(np.sum(ev["envelope_held"])), int(tot.size), 0.95)
        ),
        "ok_frac": float(np.mean(ok)),
        "steady_max_e_deg_median": np.nanmedian(e, axis=0).tolist() if ok.any() else [math.nan] * 2,
        "steady_max_e_deg_p90": np.nanpercentile(e, 90, axis=0).tolist()
        if ok.any()
        else [math.nan] * 2,
        "peak_u_mA_max": np.max(ev["peak_u"], axis=0).tolist(),
        "sat_frac_mean": float(np.mean(ev["sat_frac"])),
    }


def format_table(rows: dict) -> str:
    """Markdown table of held-out summaries, one row per label."""
    head = (
        "| gains | plants | loss mean | median | p90 | worst | envelope held [95 % CI] "
        "| steady max e med (deg) | p90 (deg) | peak u max (mA) | sat. frac |"
    )
    lines = [head, "|" + "---|" * 11]
    for label, s in rows.items():
        lo, hi = s.get("envelope_held_ci", (math.nan, math.nan))
        lines.append(
            f"| {label} | {s['plants']} | {s['loss_mean']:.3f} | {s['loss_median']:.3f} | "
            f"{s['loss_p90']:.3f} | {s.get('loss_worst', math.nan):.3f} | "
            f"{100 * s['envelope_held_frac']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] | "
            f"{format_values(s['steady_max_e_deg_median'])} | {format_values(s['steady_max_e_deg_p90'])} | "
            f"{format_values(s['peak_u_mA_max'])} | {s['sat_frac_mean']:.3f} |"
        )
    return "\n".join(lines)
