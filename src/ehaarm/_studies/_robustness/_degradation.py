"""The robustness degradation curve: the probability that each requirement holds against the
size of the uncertainty, and the probabilistic robustness margin.

At radius r every varied factor is drawn in [1 - r, 1 + r] (uniform; lognormal: its 2.5 % /
97.5 % quantiles at 1 / (1 + r) and 1 + r, median 1) from the same sample keys at every
radius (common random numbers): sample i's factor is 1 + r u_i, or (1 + r)^(z_i / 1.96), with
the same u_i in [-1, 1] (z_i normal) at every r, so that neighbouring points of the curve
differ by the radius only. Each radius is one sweep, in its own resumable folder
``radius_<r>``. The margin is the largest tested radius whose one-sided lower confidence bound
on the probability is at least 1 - risk, each bound at level 1 - (1 - C) / K for K radii
(Bonferroni), so that all K bounds hold together with probability C."""

from __future__ import annotations

import dataclasses
import math
import operator
import re
from pathlib import Path

import numpy as np

from ..._errors import EhaarmError, SpecError, parse_float, read_json
from ..._errors import template_text as _text
from ..._io import OutputFolder, atomic_write_text, json_text
from ..._plots import pyplot, save_figure
from ..._simulate import OK
from ._config import SweepConfig
from ._sampling import VarySpec
from ._stats import DEFAULT_CONFIDENCE, clopper_pearson, lower_bound
from ._store import SWEEP_FILES, load_results, run_sweep

# per-sample quantities a requirement may bound: (description, unit, function of results)
REQUIREMENT_METRICS = {
    "steady_e": ("steady max |e|, worse joint", "deg", lambda r: np.max(r["steady_max_e"], 1)),
    "rms_e": ("RMS e, worse joint", "deg", lambda r: np.max(r["rms_e"], 1)),
    "peak_u": ("peak applied |u|, worse joint", "mA", lambda r: np.max(r["peak_u"], 1)),
    "sat_frac": ("fraction of time saturated", "-", lambda r: r["sat_frac"]),
    "min_margin": ("minimum envelope margin", "-", lambda r: r["min_margin"]),
}
_OPS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}
_REQ = re.compile(r"\s*([a-z_]+)\s*(<=|>=|<|>)\s*(\S+)\s*", re.A)


@dataclasses.dataclass(frozen=True)
class Requirement:
    """``envelope`` (the run reached t1 inside the PPC envelope), or ``name op value`` on a
    per-sample metric, e.g. ``steady_e<2`` (deg). A sample meets a metric requirement only if
    it ran to the end (status ok) and the inequality holds; failed or violating samples do
    not."""

    text: str

    def __post_init__(self):
        if self.text == "envelope":
            return
        m = _REQ.fullmatch(self.text)

        if not m or m.group(1) not in REQUIREMENT_METRICS:
            raise SpecError(
                "require",
                "{require} expects NAME<VALUE (or <=, >, >=) with NAME one of "
                f"{', '.join(REQUIREMENT_METRICS)}, e.g. 'steady_e<2'; got "
                f"{_text(repr(self.text))}",
            )
        try:
            v = parse_float(m.group(3), "the bound")
        except EhaarmError as err:
            raise SpecError(
                "require", f"{{require}} {_text(repr(self.text))}: {_text(err)}"
            ) from None
        if not math.isfinite(v):
            raise SpecError(
                "require", f"{{require}} {_text(repr(self.text))}: the bound must be finite"
            )

    def met(self, r: dict) -> np.ndarray:
        ok = r["status"] == OK
        if self.text == "envelope":
            return ok & r["envelope_held"].astype(bool)
        name, op, value = _REQ.fullmatch(self.text).groups()
        v = np.asarray(REQUIREMENT_METRICS[name][2](r), float)
        with np.errstate(invalid="ignore"):
            return ok & np.isfinite(v) & _OPS[op](v, float(value))

    @property
    def label(self) -> str:
        if self.text == "envelope":
            return "envelope held"
        name = _REQ.fullmatch(self.text).group(1)
        return f"{self.text} {REQUIREMENT_METRICS[name][1]}"


def at_radius(cfg: SweepConfig, r: float) -> SweepConfig:
    """The sweep at radius r: the same names, seed and samples, every range set by r."""
    v = cfg.vary
    if v.dist == "uniform":
        lo, hi = 1.0 - r, 1.0 + r
    else:
        lo, hi = 1.0 / (1.0 + r), 1.0 + r
    vary = VarySpec(
        names=v.names,
        lo=(lo,) * len(v.names),
        hi=(hi,) * len(v.names),
        dist=v.dist,
        paper_sample0=v.paper_sample0,
        radius=r,
    )
    return dataclasses.replace(cfg, vary=vary)


def radius_folder(out: Path, r: float) -> Path:
    """The sweep folder of radius ``r`` in ``out``: ``radius_<r>``, with r in its shortest
    exact decimal form (two radii never share a folder)."""
    return Path(out) / f"radius_{float(r)!r}"


# The entries a degradation curve writes into its folder: a sweep per radius and the curve.
DEGRADATION_FILES = ("radius_*", "degradation.json", "degradation.png")
"""The names (``fnmatch`` patterns) a degradation curve writes into its folder."""


def degradation(
    results: dict[float, dict],
    requirements,
    *,
    paper_sample: bool,
    confidence: float = DEFAULT_CONFIDENCE,
    risk: float = 0.05,
) -> dict:
    """The curve and the margin from each radius's results ({r: {controller: results}})."""
    radii = sorted(results)
    level = 1.0 - (1.0 - confidence) / len(radii)
    doc = {
        "radii": radii,
        "confidence": confidence,
        "risk": risk,
        "bound_level": level,
        "bound": "one-sided Clopper-Pearson lower bound at 1 - (1 - confidence) / K "
        "(Bonferroni over the K radii)",
        "controllers": {},
    }
    for ctrl in results[radii[0]]:
        per = {}
        for req in requirements:
            points = []
            for r in radii:
                res = results[r][ctrl]
                rnd = res["index"] != 0 if paper_sample else np.ones(res["index"].shape, bool)
                k, n = int(np.sum(req.met(res) & rnd)), int(np.sum(rnd))
                lo, hi = clopper_pearson(k, n, confidence)
                points.append(
                    {
                        "radius": r,
                        "k": k,
                        "n": n,
                        "probability": k / n if n else float("nan"),
                        "ci": [lo, hi],
                        "lower_bound": lower_bound(k, n, level),
                    }
                )
            passing = [p["radius"] for p in points if p["lower_bound"] >= 1.0 - risk]
            per[req.text] = {
                "label": req.label,
                "points": points,
                "margin": max(passing) if passing else None,
            }
        doc["controllers"][ctrl] = per
    return doc


def samples_to_certify(risk: float, level: float) -> int:
    """The fewest samples whose lower bound at ``level`` can reach 1 - risk: with all n
    meeting the requirement the bound is (1 - level)^(1/n), so n >= ln(1 - level) /
    ln(1 - risk)."""
    return math.ceil(math.log(1.0 - level) / math.log(1.0 - risk))


def format_degradation(doc: dict) -> str:
    """A degradation document (``degradation.json``, from :func:`run_degradation` or
    :func:`degradation`) as text: per controller and requirement the probabilistic
    robustness margin (the largest radius whose lower bound is at least 1 - risk), then each
    radius's probability with its confidence interval, sample count and lower bound, and,
    where no radius can pass, how many samples certifying one would take."""
    lines = [
        f"probabilistic robustness margin: the largest radius whose lower bound "
        f"(level {doc['bound_level']:.4g}) is >= {1 - doc['risk']:g}"
    ]
    for ctrl, per in doc["controllers"].items():
        for d in per.values():
            m = d["margin"]
            lines.append(
                f"{ctrl.upper()} {d['label']}: margin "
                + (f"{m:g}" if m is not None else "none of the radii tested")
            )
            n = min(p["n"] for p in d["points"])
            need = samples_to_certify(doc["risk"], doc["bound_level"])
            if m is None and n < need:
                lines.append(
                    f"  (with {n} random samples no radius can pass: even with every sample "
                    f"meeting it, certifying {1 - doc['risk']:g} at level "
                    f"{doc['bound_level']:.4g} needs >= {need})"
                )
            for p in d["points"]:
                lines.append(
                    f"  r = {p['radius']:<6g} P = {100 * p['probability']:5.1f} % "
                    f"[{100 * p['ci'][0]:.1f}, {100 * p['ci'][1]:.1f}] of {p['n']}, lower bound "
                    f"{100 * p['lower_bound']:.1f} %"
                )
    return "\n".join(lines)


def plot_degradation(doc: dict):
    """The degradation curves of a :func:`run_degradation` document: per requirement, the
    probability that it holds against the uncertainty's radius with its confidence interval,
    one line per controller; returns the figure."""
    reqs = list(next(iter(doc["controllers"].values())))
    fig, axes = pyplot().subplots(
        1, len(reqs), figsize=(4.2 * len(reqs), 3.4), squeeze=False, constrained_layout=True
    )
    for ax, req in zip(axes[0], reqs):
        for ctrl, per in doc["controllers"].items():
            pts = per[req]["points"]
            r = np.array([p["radius"] for p in pts])
            pr = np.array([p["probability"] for p in pts])
            ci = np.array([p["ci"] for p in pts])
            line = ax.errorbar(
                r,
                pr,
                yerr=[pr - ci[:, 0], ci[:, 1] - pr],
                marker="o",
                capsize=3,
                label=ctrl.upper(),
            )
            m = per[req]["margin"]
            if m is not None:
                ax.axvline(m, ls=":", color=line[0].get_color())
        ax.axhline(
            1 - doc["risk"], color="k", lw=0.8, ls="--", label=f"1 - risk = {1 - doc['risk']:g}"
        )
        ax.set_xlabel("uncertainty radius r (factors in [1 - r, 1 + r])")
        ax.set_ylabel(f"P({per[req]['label']})")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=7)
    fig.suptitle(
        f"robustness degradation ({100 * doc['confidence']:g} % intervals; dotted: margin)"
    )
    return fig


def run_degradation(
    cfg: SweepConfig,
    radii,
    out,
    *,
    requirements=("envelope",),
    risk: float = 0.05,
    confidence: float = DEFAULT_CONFIDENCE,
    log=print,
    **sweep_kw,
) -> dict:
    """One sweep per radius into ``out/radius_<r>`` (each resumable), then
    ``degradation.json`` and ``degradation.png`` in ``out``."""

    if not (0.0 < risk < 1.0):
        raise SpecError("risk", f"{{risk}} must be in (0, 1), e.g. 0.05; got {risk!r}")
    reqs = [Requirement("envelope")] + [Requirement(t) for t in requirements if t != "envelope"]
    out = Path(out)
    overwrite = sweep_kw.get("overwrite", False)
    inputs = sweep_kw.setdefault("inputs", {"w0": cfg.w0})
    folder = OutputFolder(
        out, "sweep --radius", DEGRADATION_FILES, overwrite=overwrite, inputs=inputs
    )
    for r in radii:  # every radius' folder is checked before the first sweep
        OutputFolder(
            radius_folder(out, r), "sweep", SWEEP_FILES, overwrite=overwrite, inputs=inputs
        )
    cfg.check_controllers()
    if not sweep_kw.get("resume", False):  # (as a sweep into a folder that holds one)
        held = [out / "degradation.json"] + [radius_folder(out, r) / "sweep.json" for r in radii]
        held = [p for p in held if p.exists()]
        if held:
            raise EhaarmError(
                f"{str(out)!r} already holds a degradation curve ({held[0].relative_to(out)}); "
                "pass --resume to continue it, or choose another --out"
            )
    elif (out / "degradation.json").exists():  # a resumed curve is the same study
        old = read_json(out / "degradation.json", "degradation curve")
        try:
            made = (
                sorted(old["radii"]),
                sorted(next(iter(old["controllers"].values()))),
                old["risk"],
            )
        except (TypeError, KeyError, AttributeError, StopIteration):
            made = None
        given = (sorted(float(r) for r in radii), sorted(r.text for r in reqs), risk)
        if made != given:
            raise EhaarmError(
                f"--resume: the curve in {str(out)!r} was made with other radii, requirements "
                "or risk (see its degradation.json); resume it with the same ones, or choose "
                "another --out"
            )
    folder.record()
    log(
        f"{len(radii)} radii: {len(radii)} sweeps of {cfg.samples} samples x "
        f"{len(cfg.labels)} controller(s) = {len(radii) * cfg.samples * len(cfg.labels)} rollouts"
    )
    results = {}
    for r in radii:
        c = at_radius(cfg, r)
        log(f"radius {r:g}: factors in [{c.vary.lo[0]:.4g}, {c.vary.hi[0]:.4g}]")
        run_sweep(c, radius_folder(out, r), confidence=confidence, **sweep_kw)
        results[r] = load_results(radius_folder(out, r), c)
    doc = degradation(
        results, reqs, paper_sample=cfg.vary.paper_sample0, confidence=confidence, risk=risk
    )
    atomic_write_text(out / "degradation.json", json_text(doc))
    save_figure(plot_degradation(doc), out / "degradation.png")
    return doc
