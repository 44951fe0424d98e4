"""The paper's claims, split into every statement the paper makes for them,
each scored by code from trajectories.

A claim is the conjunction of its statements. Each statement quotes the paper word for word
(sections IV-V of the paper, text and figure captions), and carries its own measure (a
function of the trajectory dicts of :func:`ehaarm._simulate.trajectory_arrays`), time window,
threshold (a named constant below, whose comment cites the sentence it comes from), measured
value and verdict: ``holds`` True, False, or None where it cannot be scored (a quantity we do
not simulate, a counterfactual run the study does not make, a run that is not in the study).
A claim is reproduced only when every scorable statement holds; its verdict is None when no
statement can be scored.

Nothing here is prose written for a verdict: where a statement fails, its ``reason`` is built
from numbers computed from the trajectories (saturation, time on the end stops, envelope
margin, the terms of the backstepping law (21)/(30) where the caller supplies them).

Entry point: :func:`score_claims`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from ..._control._ppc import margin_within
from ..._simulate import saturated
from ..._units import BAR, DEG

# ----------------------------------------------------------------------------- thresholds
# Each threshold is fixed by the sentence it is taken from, before any run was scored; the
# paper's numbers are claims to check, not targets.

# IV-A: "As the time t < 5 s, the dynamic tracking performances ... of PID are better than
# ANNC" -- the dynamic window. IV-B: "After 5 s, the tracking errors of two joint angles are
# restricted in 1°" -- the same 5 s boundary. (In a horizon shorter than 10 s, as with
# ``--quick``, the boundary moves to the steady-state start.)
DYNAMIC_UNTIL_S = 5.0
# IV-A: "... which surpass 100 mA near the initial zero time": "near" = the first 0.5 s.
NEAR_ZERO_S = 0.5
# IV-A: "which surpass 100 mA near the initial zero time".
PID_START_MA = 100.0
# IV-A: "the steady-state errors of ANNC |e_i| < 2°".
IVA_STEADY_DEG = 2.0
# IV-B: "the dynamic and steady tracking errors of ANNC are similar to TBC": "similar" = the
# two RMS errors within a factor of 2 of each other.
SIMILAR_FACTOR = 2.0
# IV-B: "After 5 s, the tracking errors of two joint angles are restricted in 1°".
IVB_AFTER5_DEG = 1.0
# IV-B: "the control current magnitude of TBC is still larger than ANNC, which surpasses 20 mA".
IVB_TBC_MA = 20.0
# IV-C: "the control saturation emerges in the shoulder joint motion by TBC": saturated
# (|u_cmd| > umax) at more than this fraction of the saved times, i.e. at any.
SAT_EMERGES_FRAC = 0.0
# IV-C: "the control current output by the two servo valves of EHAs is satisfactory":
# saturated at most 5 % of the run (1 s in 20 s) on each joint.
SATISFACTORY_SAT_FRAC = 0.05
# IV-C: "the adaptive weight estimation law is adopted to self-tune every node weight": every
# node's weight moves from W(0) by more than this at some time [N m].
WEIGHT_MOVED_NM = 1e-3
# Fig. 6 (IV-B): "goals are selected as 0.1 and 0.15 ... by the selected 68 and 57 network
# nodes".
MSE_GOALS = (0.1, 0.15)
PAPER_NODES = (68, 57)
# Fig. 9 (IV-B): "the model estimation error can be constrained in a satisfactory
# neighborhood by ANNC": relative RMS of W'S - F below 0.2 in steady state. Also used for
# Fig. 24 (V-B), "which indicates the robustness of ANNC".
F_TRACK_REL_RMS = 0.2
# V-A: "The steady tracking errors ... are less than 4°"; V-B: "Two steady errors of ANNC are
# less than 4°". Also the band a joint must settle into for "the dynamic response".
BENCH_STEADY_DEG = 4.0
# V-A: "... the control current saturation of ± 20 mA in the initial response time of ANNC":
# the initial response = the first 5 s (the "approximately 2–5 s" of pressure preparation).
INITIAL_RESPONSE_S = 5.0
# V-A: "After 10 s ... the control current magnitudes of two servo valves are periodically
# regulated": u(t + T) - u(t), T = 4 s the common period of the V-A demands
# (33 sin(0.5 pi t), 34 sin(pi t)), has an RMS below 0.2 of u's RMS.
BENCH_A_PERIOD_S = 4.0
PERIODIC_REL = 0.2
# V-A: "the cylinder chamber pressures ... are less than 50 bar" (with chambers, --rod-mm).
CHAMBER_BAR = 50.0
# V-B: "some angle chatters emerge in two joint responses" and "some control chatters also
# emerges in PID rather than the other two controllers": chatter = the RMS of a signal's
# content above 5 Hz (ten times the fastest bench demand, 0.5 Hz) in steady state, above
# 0.1 deg for an angle error (what shows on the error axes of Figs. 21-22, a few deg) and
# above 1 mA for a current (5 % of the 20 mA rail of Fig. 23).
CHATTER_HZ = 5.0
ANGLE_CHATTER_DEG = 0.1
CURRENT_CHATTER_MA = 1.0
# V-B: "the control current of elbow actuator approaches the control saturation": the elbow's
# peak applied |u| in steady state reaches 90 % of umax.
APPROACH_FRAC = 0.9
# The evidence before an envelope violation or a stop covers this many seconds.
EVIDENCE_S = 1.0

_TOL = 1e-6
_MISSING = "run not in this study"


# ----------------------------------------------------------------------------- data types
@dataclasses.dataclass
class Statement:
    """One checkable statement of the paper and its score."""

    key: str
    quote: str
    where: str
    measure: str
    window: str
    threshold: str
    value: object = None
    holds: object = None  # True, False or None (not scorable)
    reason: str = ""
    evidence: dict = dataclasses.field(default_factory=dict)

    def to_json(self) -> dict:
        return {
            "quote": self.quote,
            "where": self.where,
            "measure": self.measure,
            "window": self.window,
            "threshold": self.threshold,
            "value": _clean(self.value),
            "holds": self.holds,
            "reason": self.reason,
            "evidence": _clean(self.evidence),
        }


@dataclasses.dataclass
class Claim:
    id: int
    text: str
    paper_section: str
    statements: list

    @property
    def reproduced(self):
        """True if every scorable statement holds, False if one fails, None if none is scorable."""
        scored = [s.holds for s in self.statements if s.holds is not None]
        if not scored:
            return None
        return all(scored)

    @property
    def checks(self) -> list:
        """The statements (the name of the former per-claim checks)."""
        return self.statements

    def statement(self, key: str) -> Statement:
        for s in self.statements:
            if s.key == key:
                return s
        raise KeyError(key)

    def to_json(self) -> dict:
        return {
            "id": self.id,
            "text": self.text,
            "paper_section": self.paper_section,
            "reproduced": self.reproduced,
            "statements": [
                {"id": f"S{self.id}.{k}", **s.to_json()}
                for k, s in enumerate(self.statements, start=1)
            ],
        }


@dataclasses.dataclass(frozen=True)
class Context:
    t1: float
    steady_from: float
    umax: float
    training: object = None


def _clean(x):
    """JSON-safe: numpy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def _r(x, nd=3):
    """Round a scalar or a sequence (non-finite kept)."""
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_r(v, nd) for v in x]
    x = float(x)
    return round(x, nd) if math.isfinite(x) else x


def _f(x, nd=3) -> str:
    """'a / b' for a per-joint pair, 'a' for a scalar."""
    if isinstance(x, (list, tuple, np.ndarray)):
        return " / ".join(_f(v, nd) for v in x)
    x = float(x)
    return f"{x:.{nd}f}" if math.isfinite(x) else ("never" if x > 0 else "-inf")


# ----------------------------------------------------------------------------- measures
def run_name(label: str) -> str:
    """'sim-uncertain_tbc_from-demand' -> 'sim-uncertain TBC (from-demand)'."""
    parts = label.split("_")
    out = parts[0] + (" " + parts[1].upper() if len(parts) > 1 else "")
    return out + (f" ({', '.join(parts[2:])})" if len(parts) > 2 else "")


def t_end(tr) -> float:
    return float(tr["t"][-1]) if np.size(tr["t"]) else -math.inf


def mask(tr, a, b, right_open=False):
    t = tr["t"]
    m = t >= a - 1e-9
    return m & ((t < b - 1e-9) if right_open else (t <= b + 1e-9))


def rms(x, m) -> list:
    if not m.any():
        return [math.nan, math.nan]
    return np.sqrt(np.mean(np.asarray(x)[m] ** 2, axis=0)).tolist()


def peak(x, m) -> list:
    if not m.any():
        return [math.nan, math.nan]
    return np.abs(np.asarray(x)[m]).max(axis=0).tolist()


def rms_e_deg(tr, m) -> list:
    return [v / DEG for v in rms(tr["e"], m)]


def max_e_deg(tr, m) -> list:
    return [v / DEG for v in peak(tr["e"], m)]


def saturated_fraction(tr, umax, m) -> list:
    """Fraction of the saved times in ``m`` with |u_cmd_i| > umax, per joint."""
    if not m.any() or not math.isfinite(umax):
        return [0.0, 0.0] if m.any() else [math.nan, math.nan]
    return np.asarray(saturated(tr["u_cmd"][m], umax)).mean(axis=0).tolist()


def margin_series(tr) -> np.ndarray:
    """Distance to the envelope as a fraction of its half-width, min over joints (> 0 inside)."""
    return np.asarray(margin_within(tr["e"], tr["bound_lo"], tr["bound_hi"], axis=1))


def hf_rms(x, dt, fc) -> list:
    """RMS of the content of x (N, 2) above fc [Hz]: linear trend removed, Hann window,
    one-sided power spectrum above fc, normalised by the window's energy."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if n < 8:
        return [math.nan, math.nan]
    k = np.arange(n)
    coef = np.polyfit(k, x, 1)
    xd = x - (np.outer(k, coef[0]) + coef[1])
    w = np.hanning(n)
    spec = np.abs(np.fft.rfft(xd * w[:, None], axis=0)) ** 2
    f = np.fft.rfftfreq(n, dt)
    c = np.full(f.shape, 2.0)
    c[0] = 1.0
    if n % 2 == 0:
        c[-1] = 1.0
    hf = f > fc
    ms = (c[hf, None] * spec[hf]).sum(axis=0) / (n * np.sum(w**2))
    return np.sqrt(ms).tolist()


def settle_time(tr, band_rad) -> list:
    """Per joint: the earliest saved time after which |e_i| <= band to the end (inf if not)."""
    out = []
    for j in range(2):
        inside = np.abs(tr["e"][:, j]) <= band_rad
        if not inside.size or not inside[-1]:
            out.append(math.inf)
            continue
        bad = np.flatnonzero(~inside)
        out.append(float(tr["t"][0] if bad.size == 0 else tr["t"][bad[-1] + 1]))
    return out


def periodic_rel(x, t, a, b, period) -> list:
    """RMS of x(t + T) - x(t) over a <= t <= b - T, relative to x's RMS there, per joint."""
    dt = float(t[1] - t[0])
    k = int(round(period / dt))
    m = (t >= a - 1e-9) & (t <= b - period + 1e-9)
    idx = np.flatnonzero(m)
    idx = idx[idx + k < len(t)]
    if idx.size < 2:
        return [math.nan, math.nan]
    d = x[idx + k] - x[idx]
    return (np.sqrt(np.mean(d**2, axis=0)) / np.sqrt(np.mean(x[idx] ** 2, axis=0))).tolist()


def f_rel_rms(tr, m) -> list:
    if not m.any():
        return [math.nan, math.nan]
    d = tr["F_hat"][m] - tr["F_true"][m]
    return (
        np.sqrt(np.mean(d**2, axis=0)) / np.sqrt(np.mean(tr["F_true"][m] ** 2, axis=0))
    ).tolist()


def envelope_record(tr, t1) -> dict:
    """Inside the envelope at every saved time and reached t1? With min margin, its time and
    the first saved time outside (None if none)."""
    mg = margin_series(tr)
    out = mg <= 0
    i = int(np.argmin(mg))
    e, lo, hi = tr["e"][i], tr["bound_lo"][i], tr["bound_hi"][i]
    per_joint = np.minimum(e - lo, hi - e) / (0.5 * (hi - lo))
    return {
        "min_margin_joint": int(np.argmin(per_joint)) + 1,
        "held": bool(not out.any() and t_end(tr) >= t1 - _TOL),
        "min_margin": float(mg[i]),
        "min_margin_t_s": float(tr["t"][i]),
        "first_outside_s": float(tr["t"][np.argmax(out)]) if out.any() else None,
        "reached_s": t_end(tr),
    }


_LAW = (("-r z1", "law_rz1"), ("F", "law_F"), ("-C2 z2", "law_c2z2"))


def window_evidence(tr, label, a, b, umax) -> dict:
    """Computed evidence for run ``label`` over [a, b]: saturation, end-stop contact,
    envelope margin and, where the trajectory carries them, the three terms of alpha2."""
    m = mask(tr, a, b)
    ev = {"run": run_name(label), "window_s": [_r(a, 3), _r(b, 3)]}
    if not m.any():
        return ev
    dt = float(tr["t"][1] - tr["t"][0]) if len(tr["t"]) > 1 else 0.0
    if math.isfinite(umax):
        ev["umax_mA"] = umax
        ev["saturated_fraction"] = _r(saturated_fraction(tr, umax, m))
    ev["peak_u_cmd_mA"] = _r(peak(tr["u_cmd"], m), 2)
    if "tau_contact" in tr:
        ev["on_end_stops_s"] = _r((np.asarray(tr["tau_contact"])[m] != 0).sum(axis=0) * dt, 3)
    mg = margin_series(tr)[m]
    i = int(np.argmin(mg))
    ev["min_margin"] = _r(mg[i], 4)
    ev["min_margin_t_s"] = _r(tr["t"][m][i], 3)
    if all(k in tr for _, k in _LAW):
        terms = {name: _r(rms(tr[k], m), 2) for name, k in _LAW}
        ev["law_terms_rms_Nm"] = terms
        ev["largest_law_term"] = [max(terms, key=lambda n, j=j: terms[n][j]) for j in range(2)]
    return ev


def evidence_text(ev: dict) -> str:
    if "min_margin" not in ev:
        return f"{ev['run']}: no saved samples in {ev['window_s']} s."
    a, b = ev["window_s"]
    parts = []
    if "saturated_fraction" in ev:
        s = [100 * v for v in ev["saturated_fraction"]]
        parts.append(f"|u_cmd| > {ev['umax_mA']:g} mA {_f(s, 1)} % of the time")
    parts.append(f"peak |u_cmd| {_f(ev['peak_u_cmd_mA'], 1)} mA")
    if "on_end_stops_s" in ev:
        parts.append(f"on an end stop {_f(ev['on_end_stops_s'], 2)} s")
    parts.append(f"envelope margin min {ev['min_margin']:.4f} at {ev['min_margin_t_s']:.2f} s")
    if "law_terms_rms_Nm" in ev:
        terms = ", ".join(f"{n} {_f(v, 2)}" for n, v in ev["law_terms_rms_Nm"].items())
        parts.append(
            f"alpha2 terms (RMS, N m) {terms}, largest {' / '.join(ev['largest_law_term'])}"
        )
    return f"{ev['run']} in [{a:g}, {b:g}] s (joint 1 / 2): " + "; ".join(parts) + "."


def _joints(flags) -> str:
    j = [str(i + 1) for i, f in enumerate(flags) if f]
    return ("joint " if len(j) == 1 else "joints ") + " and ".join(j)


# ----------------------------------------------------------------------------- statements
@dataclasses.dataclass(frozen=True)
class Spec:
    """How one statement is scored. ``window(ctx)`` gives (a, b, right_open); ``score`` maps
    (runs, (a, b, right_open), ctx) to (value, holds, reason, evidence)."""

    claim: int
    key: str
    quote: str
    where: str
    runs: tuple
    measure: str
    threshold: str
    window: Callable | None = None
    score: Callable | None = None
    unscorable: str = ""  # why it cannot be scored (then ``score`` may still give a value)
    about_stopping: bool = False  # a run that stops is a failure of this statement itself
    # an event ("saturation emerges", "surpasses 20 mA"): seen before a stop, it holds
    event: bool = False
    diagnosis: tuple = ()  # optional runs reported beside the verdict
    needs_training: bool = False
    window_text: Callable | None = None  # when the window's text is not (a, b)
    # signals a run must record for the statement to be scorable at all (else ``score``
    # gives its own reason, whether or not the run stopped)
    needs_signals: tuple = ()


def _w_run(c):
    return 0.0, c.t1, False


def _w_steady(c):
    return c.steady_from, c.t1, False


def _w_dyn(c):
    return 0.0, min(DYNAMIC_UNTIL_S, c.steady_from), True


def _w_after5(c):
    return min(DYNAMIC_UNTIL_S, c.steady_from), c.t1, False


def _w_near0(c):
    return 0.0, NEAR_ZERO_S, False


def _w_initial(c):
    return 0.0, min(INITIAL_RESPONSE_S, c.steady_from), False


def _window_text(a, b, right_open) -> str:
    if a <= 0:
        return f"0 <= t {'<' if right_open else '<='} {b:g} s"
    return f"{a:g} s <= t {'<' if right_open else '<='} {b:g} s"


STATEMENTS: list = []


def _spec(**kw):
    def deco(fn):
        STATEMENTS.append(Spec(score=fn, **kw))
        return fn

    return deco


def _null(**kw):
    STATEMENTS.append(Spec(**kw))


def _compare(runs, w, ctx, key_fn, less: str, more: str, unit: str, what: str, nd=3):
    """holds iff key_fn(runs[less]) < key_fn(runs[more]) on both joints."""
    a, b, ro = w
    vl = key_fn(runs[less], mask(runs[less], a, b, ro))
    vm = key_fn(runs[more], mask(runs[more], a, b, ro))
    value = {run_name(less): _r(vl, nd), run_name(more): _r(vm, nd)}
    bad = [not (x < y) for x, y in zip(vl, vm)]
    if any(bad):
        evs = [window_evidence(runs[k], k, a, b, _umax(k, runs[k], ctx)) for k in (less, more)]
        reason = (
            f"{what} of {run_name(less)} {_f(vl, nd)} {unit} is not below {run_name(more)}'s "
            f"{_f(vm, nd)} {unit} on {_joints(bad)}. " + " ".join(evidence_text(e) for e in evs)
        )
        return value, False, reason, {"runs": evs}
    return value, True, "", {}


def _below(runs, w, ctx, label, key_fn, limit, unit, what, nd=3):
    """holds iff key_fn(run) < limit on both joints."""
    a, b, ro = w
    tr = runs[label]
    v = key_fn(tr, mask(tr, a, b, ro))
    bad = [not (x < limit) for x in v]
    if any(bad):
        ev = window_evidence(tr, label, a, b, _umax(label, tr, ctx))
        m = mask(tr, a, b, ro)
        at = [float(tr["t"][m][np.argmax(np.abs(tr["e"][m][:, j]))]) for j in range(2)]
        reason = (
            f"{what} of {run_name(label)} {_f(v, nd)} {unit} (largest at t = {_f(at, 2)} s) is not "
            f"below {limit:g} {unit} on {_joints(bad)}. " + evidence_text(ev)
        )
        return _r(v, nd), False, reason, ev
    return _r(v, nd), True, "", {}


def _umax(label, tr, ctx) -> float:
    """The run's current limit: its own ``umax`` entry if it has one, else ``ctx.umax`` on
    the scenarios the paper saturates (IV-C and V), none on IV-A and IV-B."""
    if "umax" in tr:
        return float(np.asarray(tr["umax"]))
    return ctx.umax if label.startswith(("sim-uncertain", "bench")) else math.inf


def _envelope(runs, ctx, labels, diagnosis=()):
    """Both (all) runs inside the envelope at every saved time up to t1."""
    value, fails, evs = {}, [], []
    for lab in labels:
        tr = runs[lab]
        rec = envelope_record(tr, ctx.t1)
        value[run_name(lab)] = {k: _r(v, 4) if isinstance(v, float) else v for k, v in rec.items()}
        if not rec["held"]:
            tv = rec["first_outside_s"] if rec["first_outside_s"] is not None else rec["reached_s"]
            status = tr.get("status")
            how = (
                f"left the envelope at t = {tv:.2f} s"
                if rec["first_outside_s"] is not None
                else f"stopped at t = {tv:.2f} s ({status or 'before t1 = ' + format(ctx.t1, 'g') + ' s'})"
            )
            ev = window_evidence(tr, lab, max(0.0, tv - EVIDENCE_S), tv, _umax(lab, tr, ctx))
            evs.append(ev)
            fails.append(
                f"{run_name(lab)} {how}; over its run the margin fell to {rec['min_margin']:.4f} at "
                f"{rec['min_margin_t_s']:.2f} s (joint {rec['min_margin_joint']}). In the "
                f"{EVIDENCE_S:g} s before: " + evidence_text(ev)
            )
    notes = []
    for lab in diagnosis:
        if lab in runs:
            rec = envelope_record(runs[lab], ctx.t1)
            value[run_name(lab) + " [diagnosis]"] = {
                k: _r(v, 4) if isinstance(v, float) else v for k, v in rec.items()
            }
            notes.append(
                f"diagnosis: {run_name(lab)} {'held' if rec['held'] else 'did not hold'} the "
                f"envelope (min margin {rec['min_margin']:.4f} at {rec['min_margin_t_s']:.2f} s, "
                f"reached {rec['reached_s']:.2f} s)"
            )
    reason = " ".join(fails + [("; ".join(notes) + ".") if notes else ""]).strip()
    return value, not fails, reason, {"runs": evs}


# -- claim 1: IV-A, PID vs ANNC (sim-pid) ----------------------------------------------------
_P1, _A1 = "sim-pid_pid", "sim-pid_annc"


@_spec(
    claim=1,
    key="pid_dynamic_better",
    quote="As the time t < 5 s, the dynamic tracking performances $\\Delta q_i(i=1,2)$ of PID "
    "are better than ANNC.",
    where="IV-A, Figs. 3-4",
    runs=(_P1, _A1),
    measure="RMS |e_i| [deg] over the window, each joint: PID's below ANNC's on both joints "
    "(better = smaller RMS tracking error)",
    threshold="PID / ANNC < 1 on both joints",
    window=_w_dyn,
)
def _s1_dyn(runs, w, ctx):
    return _compare(runs, w, ctx, rms_e_deg, _P1, _A1, "deg", "RMS |e|")


@_spec(
    claim=1,
    key="pid_current_more",
    quote="However, the two control currents u_i (i=1,2) of the PID controller are more "
    "consumed than that of ANNC",
    where="IV-A, Fig. 5",
    runs=(_P1, _A1),
    measure="RMS applied current u_i [mA] over the run, each joint (more consumed = larger RMS "
    "current): ANNC's below PID's on both joints",
    threshold="ANNC / PID < 1 on both joints",
    window=_w_run,
)
def _s1_cur(runs, w, ctx):
    return _compare(runs, w, ctx, lambda tr, m: rms(tr["u"], m), _A1, _P1, "mA", "RMS u", 2)


@_spec(
    claim=1,
    key="pid_over_100mA",
    quote="which surpass 100 mA near the initial zero time",
    where="IV-A, Fig. 5",
    runs=(_P1,),
    measure="PID peak applied |u_i| [mA] in the first NEAR_ZERO_S, each joint (both currents)",
    threshold=f"> {PID_START_MA:g} mA on both joints (PID_START_MA)",
    window=_w_near0,
)
def _s1_100(runs, w, ctx):
    a, b, _ = w
    tr = runs[_P1]
    v = peak(tr["u"], mask(tr, a, b))
    bad = [not (x > PID_START_MA) for x in v]
    if any(bad):
        ev = window_evidence(tr, _P1, a, b, _umax(_P1, tr, ctx))
        e0 = np.abs(tr["e"][0]) / DEG
        return (
            _r(v, 1),
            False,
            f"PID peak |u| {_f(v, 1)} mA is not above {PID_START_MA:g} mA on {_joints(bad)}; the "
            f"initial error |e(0)| is {_f(e0, 2)} deg. " + evidence_text(ev),
            ev,
        )
    return _r(v, 1), True, "", {}


@_spec(
    claim=1,
    key="annc_envelope_IVA",
    quote="Since the weighted performance function $\\rho(t)$ is exponentially attenuated, the "
    "dynamic tracking error of ANNC is restricted in $\\underline{k}_i \\rho_i(t) < e_i(t) < "
    "\\bar{k}_i \\rho_i(t)$ mentioned in (11).",
    where="IV-A, Figs. 3-4",
    runs=(_A1,),
    measure="ANNC's e_i strictly inside (k_lo rho(t), k_hi rho(t)) at every saved time, both "
    "joints, and the run reached t1",
    threshold="envelope margin > 0 at every saved time",
    window=_w_run,
    about_stopping=True,
)
def _s1_env(runs, w, ctx):
    return _envelope(runs, ctx, (_A1,))


@_spec(
    claim=1,
    key="annc_steady_2deg",
    quote="the steady-state errors of ANNC $|e_i| < 2^{\\circ}$",
    where="IV-A, Figs. 3-4",
    runs=(_A1,),
    measure="ANNC max |e_i| [deg] in steady state, each joint",
    threshold=f"< {IVA_STEADY_DEG:g} deg on both joints (IVA_STEADY_DEG)",
    window=_w_steady,
)
def _s1_steady(runs, w, ctx):
    return _below(runs, w, ctx, _A1, max_e_deg, IVA_STEADY_DEG, "deg", "max |e|")


@_spec(
    claim=1,
    key="annc_steady_better_than_pid",
    quote="which has better performances than PID, as shown in Fig. 5.",
    where="IV-A, Figs. 3-5",
    runs=(_P1, _A1),
    measure="max |e_i| [deg] in steady state, each joint (better = smaller): ANNC's below "
    "PID's on both joints",
    threshold="ANNC / PID < 1 on both joints",
    window=_w_steady,
)
def _s1_better(runs, w, ctx):
    return _compare(runs, w, ctx, max_e_deg, _A1, _P1, "deg", "steady max |e|")


_null(
    claim=1,
    key="pid_gains_counterfactual",
    quote="Certainly, the steady tracking error of PID can be further reduced by increasing PID "
    "gains.",
    where="IV-A",
    runs=(_P1,),
    measure="would need PID runs at raised gains",
    threshold="-",
    unscorable="a counterfactual: this study runs the PID at the paper's gains only",
)

# -- claim 2: IV-B, TBC vs ANNC (sim-tbc) ----------------------------------------------------
_T2, _A2 = "sim-tbc_tbc", "sim-tbc_annc"


@_spec(
    claim=2,
    key="annc_similar_to_tbc",
    quote="Since the PPC is considered by both the two controllers, the dynamic and steady "
    "tracking errors of ANNC are similar to TBC",
    where="IV-B, Figs. 7-8",
    runs=(_T2, _A2),
    measure="RMS |e_i| [deg] in the dynamic window (t < 5 s) and in steady state, each joint "
    "(similar = within a factor SIMILAR_FACTOR of each other)",
    threshold=f"1/{SIMILAR_FACTOR:g} <= ANNC / TBC <= {SIMILAR_FACTOR:g}, both joints, both windows",
    window=_w_run,
    window_text=lambda c: _window_text(*_w_dyn(c)) + " and " + _window_text(*_w_steady(c)),
)
def _s2_similar(runs, w, ctx):
    value, bad_txt, evs = {}, [], []
    for name, (a, b, ro) in (("dynamic", _w_dyn(ctx)), ("steady", _w_steady(ctx))):
        vt = rms_e_deg(runs[_T2], mask(runs[_T2], a, b, ro))
        va = rms_e_deg(runs[_A2], mask(runs[_A2], a, b, ro))
        ratio = [x / y if y > 0 else math.inf for x, y in zip(va, vt)]
        value[name] = {"TBC": _r(vt), "ANNC": _r(va), "ANNC / TBC": _r(ratio)}
        bad = [not (1 / SIMILAR_FACTOR <= q <= SIMILAR_FACTOR) for q in ratio]
        if any(bad):
            bad_txt.append(
                f"{name} ({_window_text(a, b, ro)}): RMS |e| ANNC {_f(va)} deg against TBC "
                f"{_f(vt)} deg, ratio {_f(ratio, 2)} on {_joints(bad)}"
            )
            evs += [window_evidence(runs[k], k, a, b, _umax(k, runs[k], ctx)) for k in (_T2, _A2)]
    if bad_txt:
        reason = "; ".join(bad_txt) + ". " + " ".join(evidence_text(e) for e in evs)
        return value, False, reason, {"runs": evs}
    return value, True, "", {}


@_spec(
    claim=2,
    key="after_5s_within_1deg",
    quote="After 5 s, the tracking errors of two joint angles are restricted in 1°.",
    where="IV-B, Figs. 7-8",
    runs=(_T2, _A2),
    measure="max |e_i| [deg] after 5 s, each joint, of the TBC and of the ANNC",
    threshold=f"< {IVB_AFTER5_DEG:g} deg on both joints of both runs (IVB_AFTER5_DEG)",
    window=_w_after5,
)
def _s2_1deg(runs, w, ctx):
    value, reasons, evs, ok = {}, [], [], True
    for lab in (_T2, _A2):
        v, h, r, ev = _below(runs, w, ctx, lab, max_e_deg, IVB_AFTER5_DEG, "deg", "max |e|")
        value[run_name(lab)] = v
        if not h:
            ok = False
            reasons.append(r)
            evs.append(ev)
    return value, ok, " ".join(reasons), {"runs": evs} if evs else {}


@_spec(
    claim=2,
    key="tbc_current_larger",
    quote="However, the control current magnitude of TBC is still larger than ANNC",
    where="IV-B, Fig. 10",
    runs=(_T2, _A2),
    measure="RMS applied current u_i [mA] after 5 s ('still': the window of the sentence "
    "before), each joint: ANNC's below TBC's on both joints",
    threshold="ANNC / TBC < 1 on both joints",
    window=_w_after5,
)
def _s2_cur(runs, w, ctx):
    return _compare(runs, w, ctx, lambda tr, m: rms(tr["u"], m), _A2, _T2, "mA", "RMS u", 2)


@_spec(
    claim=2,
    key="tbc_over_20mA",
    event=True,
    quote="which surpasses 20 mA, as shown in Fig. 10.",
    where="IV-B, Fig. 10",
    runs=(_T2,),
    measure="TBC peak applied |u_i| [mA] after 5 s, largest over the joints",
    threshold=f"> {IVB_TBC_MA:g} mA (IVB_TBC_MA)",
    window=_w_after5,
)
def _s2_20(runs, w, ctx):
    a, b, _ = w
    tr = runs[_T2]
    v = peak(tr["u"], mask(tr, a, b))
    if not max(v) > IVB_TBC_MA:
        ev = window_evidence(tr, _T2, a, b, _umax(_T2, tr, ctx))
        return (
            _r(v, 2),
            False,
            f"TBC peak |u| {_f(v, 2)} mA after {a:g} s stays at or below {IVB_TBC_MA:g} mA. "
            + evidence_text(ev),
            ev,
        )
    return _r(v, 2), True, "", {}


_null(
    claim=2,
    key="ppc_consumes_capability",
    quote="Thus, the PPC (11) consumes obvious control capability by TBC without adaptive weight "
    "estimation law.",
    where="IV-B, Fig. 10",
    runs=(_T2,),
    measure="would need TBC runs without the PPC",
    threshold="-",
    unscorable="a causal reading of the current comparison: this study runs no controller "
    "without the PPC",
)

# -- claim 3: IV-C, perturbed plant, 20 mA (sim-uncertain) -----------------------------------
_T3, _A3 = "sim-uncertain_tbc", "sim-uncertain_annc"
_D3 = ("sim-uncertain_tbc_from-demand", "sim-uncertain_annc_from-demand")


@_spec(
    claim=3,
    key="both_in_envelope",
    quote="The dynamic and steady tracking errors can also be restricted in the PPC (11) by TBC "
    "and ANNC.",
    where="IV-C, Figs. 11-12",
    runs=(_T3, _A3),
    measure="e_i strictly inside (k_lo rho(t), k_hi rho(t)) at every saved time, both joints, "
    "for the TBC and the ANNC, and both runs reached t1 (the runs started on the demand are "
    "reported as a diagnosis)",
    threshold="envelope margin > 0 at every saved time, both runs",
    window=_w_run,
    about_stopping=True,
    diagnosis=_D3,
)
def _s3_env(runs, w, ctx):
    return _envelope(runs, ctx, (_T3, _A3), _D3)


@_spec(
    claim=3,
    key="tbc_saturates_shoulder",
    event=True,
    quote="However, the control saturation emerges in the shoulder joint motion by TBC",
    where="IV-C, Fig. 13",
    runs=(_T3,),
    measure="fraction of the saved times with TBC |u_cmd_1| > umax (joint 1, the shoulder)",
    threshold=f"> {SAT_EMERGES_FRAC:g} (SAT_EMERGES_FRAC)",
    window=_w_run,
)
def _s3_sat(runs, w, ctx):
    a, b, _ = w
    tr = runs[_T3]
    um = _umax(_T3, tr, ctx)
    v = saturated_fraction(tr, um, mask(tr, a, b))
    if not v[0] > SAT_EMERGES_FRAC:
        ev = window_evidence(tr, _T3, a, b, um)
        return (
            _r(v, 4),
            False,
            f"the TBC's shoulder current never exceeds {um:g} mA: peak |u_cmd_1| "
            f"{ev['peak_u_cmd_mA'][0]:.2f} mA. " + evidence_text(ev),
            ev,
        )
    return _r(v, 4), True, "", {}


@_spec(
    claim=3,
    key="tbc_currents_larger",
    quote="Two control currents of TBC u_1 and u_2 are larger than that of ANNC.",
    where="IV-C, Fig. 13",
    runs=(_T3, _A3),
    measure="RMS applied current u_i [mA] over the run, each joint: ANNC's below TBC's on both",
    threshold="ANNC / TBC < 1 on both joints",
    window=_w_run,
)
def _s3_cur(runs, w, ctx):
    return _compare(runs, w, ctx, lambda tr, m: rms(tr["u"], m), _A3, _T3, "mA", "RMS u", 2)


@_spec(
    claim=3,
    key="annc_in_envelope_IVC",
    quote="Even though there exists modeling uncertainties, the dynamic and steady tracking "
    "errors of two joint angles can be still restricted in the PPC",
    where="IV-C, Figs. 11-12",
    runs=(_A3,),
    measure="ANNC's e_i strictly inside the envelope at every saved time, both joints, and the "
    "run reached t1",
    threshold="envelope margin > 0 at every saved time",
    window=_w_run,
    about_stopping=True,
    diagnosis=_D3[1:],
)
def _s3_env_a(runs, w, ctx):
    return _envelope(runs, ctx, (_A3,), _D3[1:])


@_spec(
    claim=3,
    key="annc_current_satisfactory",
    quote="Furthermore, the control current output by the two servo valves of EHAs is satisfactory",
    where="IV-C, Fig. 13",
    runs=(_A3,),
    measure="fraction of the saved times with ANNC |u_cmd_i| > umax, each joint (satisfactory = "
    "saturated at most briefly)",
    threshold=f"<= {SATISFACTORY_SAT_FRAC:g} on both joints (SATISFACTORY_SAT_FRAC)",
    window=_w_run,
)
def _s3_satisf(runs, w, ctx):
    a, b, _ = w
    tr = runs[_A3]
    um = _umax(_A3, tr, ctx)
    v = saturated_fraction(tr, um, mask(tr, a, b))
    bad = [not (x <= SATISFACTORY_SAT_FRAC) for x in v]
    if any(bad):
        ev = window_evidence(tr, _A3, a, b, um)
        return (
            _r(v, 4),
            False,
            f"the ANNC's current is saturated {_f([100 * x for x in v], 1)} % of the run, more than "
            f"{100 * SATISFACTORY_SAT_FRAC:g} % on {_joints(bad)}. " + evidence_text(ev),
            ev,
        )
    return _r(v, 4), True, "", {}


@_spec(
    claim=3,
    key="every_weight_tuned",
    quote="as the adaptive weight estimation law is adopted to self-tune every node weight, as "
    "shown in Fig. 14.",
    where="IV-C, Fig. 14",
    runs=(_A3,),
    measure="for each node j of each network, max over the run of |W_ij(t) - W_ij(0)| [N m]; the "
    "value is the smallest over the nodes, per network",
    threshold=f"> {WEIGHT_MOVED_NM:g} N m for every node (WEIGHT_MOVED_NM)",
    window=_w_run,
)
def _s3_weights(runs, w, ctx):
    tr = runs[_A3]
    v, still = [], []
    for k in ("W1", "W2"):
        W = np.asarray(tr[k])
        moved = np.abs(W - W[0]).max(axis=0)
        v.append(float(moved.min()))
        still.append(int((moved <= WEIGHT_MOVED_NM).sum()))
    if any(still):
        return (
            _r(v, 6),
            False,
            f"{still[0]} of network 1's and {still[1]} of network 2's nodes never move by more than "
            f"{WEIGHT_MOVED_NM:g} N m from W(0) (smallest largest move {_f(v, 6)} N m)",
            {"unmoved_nodes": still},
        )
    return _r(v, 6), True, "", {}


# -- claim 4: Fig. 6, the training of W(0) ----------------------------------------------------
_Q4 = (
    "goals are selected as 0.1 and 0.15, the model-trained errors are asymptotic convergence by "
    "the selected 68 and 57 network nodes, respectively, as shown in Fig. 6."
)


def _s4_joint(j):
    def score(runs, w, ctx):
        tr = ctx.training
        mse = float(tr["mse_heldout"][j])
        nodes = tr.get("nodes")
        n = int(nodes[j]) if nodes is not None else None
        value = {"held-out MSE": _r(mse, 4), "nodes": n}
        why = []
        if not mse <= MSE_GOALS[j]:
            raw = tr.get("mse_heldout_raw_Nm2")
            why.append(
                f"held-out MSE {mse:.4f} ({tr.get('normalisation') or 'as recorded'}"
                + (f"; {float(raw[j]):.2f} N^2 m^2 raw" if raw else "")
                + f") is above the goal {MSE_GOALS[j]:g}"
            )
        if n is not None and n != PAPER_NODES[j]:
            why.append(f"W(0) has {n} nodes, the paper {PAPER_NODES[j]}")
        if why:
            return value, False, f"joint {j + 1}: " + "; ".join(why), {}
        return value, True, "", {}

    return score


for _j in range(2):
    STATEMENTS.append(
        Spec(
            claim=4,
            key=f"mse_goal_joint{_j + 1}",
            quote=_Q4,
            where="IV-B, Fig. 6",
            runs=(),
            measure=f"held-out MSE of network {_j + 1} in the W(0) training record (on the "
            f"record's target normalisation), and its node count ({PAPER_NODES[_j]} in the paper)",
            threshold=f"MSE <= {MSE_GOALS[_j]:g} (MSE_GOALS) with {PAPER_NODES[_j]} nodes",
            window=None,
            score=_s4_joint(_j),
            needs_training=True,
        )
    )

_null(
    claim=4,
    key="mse_asymptotic",
    quote=_Q4,
    where="IV-B, Fig. 6",
    runs=(),
    measure="would need the MSE over the training iterations",
    threshold="-",
    unscorable="'asymptotic convergence' is a property of the training curve; the W(0) record "
    "keeps the final MSE only",
)

# -- claim 5: Fig. 9, W'S tracks F (sim-tbc) --------------------------------------------------
_L5 = "sim-tbc_annc_leak-prior"


def _f_track(label, diagnosis=()):
    def score(runs, w, ctx):
        a, b, _ = w
        tr = runs[label]
        m = mask(tr, a, b)
        v = f_rel_rms(tr, m)
        value = {run_name(label): _r(v)}
        notes = []
        for lab in diagnosis:
            if lab in runs:
                d = f_rel_rms(runs[lab], mask(runs[lab], a, b))
                value[run_name(lab) + " [diagnosis]"] = _r(d)
                notes.append(f"diagnosis: {run_name(lab)} has relative RMS {_f(d)}")
        bad = [not (x < F_TRACK_REL_RMS) for x in v]
        if any(bad):
            W0 = [float(np.linalg.norm(tr[k][0])) for k in ("W1", "W2")]
            Wa = [float(np.linalg.norm(tr[k][m][0])) for k in ("W1", "W2")]
            Wb = [float(np.linalg.norm(tr[k][m][-1])) for k in ("W1", "W2")]
            ev = {
                "rms_F_true_Nm": _r(rms(tr["F_true"], m), 2),
                "rms_F_hat_Nm": _r(rms(tr["F_hat"], m), 2),
                "weight_norm_t0": _r(W0, 2),
                "weight_norm_window_start": _r(Wa, 2),
                "weight_norm_window_end": _r(Wb, 2),
            }
            ev.update(window_evidence(tr, label, a, b, _umax(label, tr, ctx)))
            reason = (
                f"relative RMS of W'S - F {_f(v)} on {_joints(bad)} (RMS F {_f(ev['rms_F_true_Nm'], 2)} "
                f"N m, RMS W'S {_f(ev['rms_F_hat_Nm'], 2)} N m); |W_i| was {_f(W0, 2)} at t = 0, "
                f"{_f(Wa, 2)} at {a:g} s and {_f(Wb, 2)} at {b:g} s. " + evidence_text(ev)
            )
            return value, False, " ".join([reason] + [n + "." for n in notes]), ev
        return value, True, "; ".join(notes), {}

    return score


STATEMENTS.append(
    Spec(
        claim=5,
        key="estimate_in_neighbourhood",
        quote="From Fig. 9, the model estimation error can be constrained in a satisfactory "
        "neighborhood by ANNC.",
        where="IV-B, Fig. 9",
        runs=(_A2,),
        measure="relative RMS of W_i'S_i - F_i (F of the simulated plant, (28)) in steady state, "
        "each joint, sim-tbc ANNC (the ANNC leaking to W(0) is reported as a diagnosis)",
        threshold=f"< {F_TRACK_REL_RMS:g} on both joints (F_TRACK_REL_RMS)",
        window=_w_steady,
        score=_f_track(_A2, (_L5,)),
        diagnosis=(_L5,),
    )
)
_null(
    claim=5,
    key="estimate_error_split",
    quote="includes two elements, i.e., the RBFNN estimation error $\\varepsilon_i(X)$ and the "
    "self-tuning weight error W_i",
    where="IV-B, Fig. 9",
    runs=(_A2,),
    measure="would need the ideal weights W_i of (26)",
    threshold="-",
    unscorable="the ideal weights W_i are not defined in the simulation, so the split of the "
    "estimation error into epsilon_i(X) and the weight error cannot be measured",
)

# -- claim 6: section V, the 5 ms bench -------------------------------------------------------
_BA = "bench-a_annc"
_BP, _BT, _BN = "bench-b_pid", "bench-b_tbc", "bench-b_annc"


@_spec(
    claim=6,
    key="bench_a_envelope",
    quote="The dynamic and steady tracking errors of two joint angles are restricted in the PPC "
    "$[\\underline{k}_i \\rho_i(t) < e_i(t) < \\overline{k}_i \\rho_i(t)]$.",
    where="V-A, Figs. 17-18",
    runs=(_BA,),
    measure="bench-a ANNC's e_i strictly inside the envelope at every saved time, both joints, "
    "and the run reached t1",
    threshold="envelope margin > 0 at every saved time",
    window=_w_run,
    about_stopping=True,
)
def _s6_env(runs, w, ctx):
    return _envelope(runs, ctx, (_BA,))


@_spec(
    claim=6,
    key="bench_a_steady_4deg",
    quote="The steady tracking errors $\\Delta q_i(i=1,2)$ are less than 4°, as shown in Figs. 17 "
    "and 18.",
    where="V-A, Figs. 17-18",
    runs=(_BA,),
    measure="bench-a ANNC max |e_i| [deg] in steady state, each joint",
    threshold=f"< {BENCH_STEADY_DEG:g} deg on both joints (BENCH_STEADY_DEG)",
    window=_w_steady,
)
def _s6_a4(runs, w, ctx):
    return _below(runs, w, ctx, _BA, max_e_deg, BENCH_STEADY_DEG, "deg", "max |e|")


@_spec(
    claim=6,
    key="bench_a_pL1_larger",
    quote="From Fig. 20, since the load pressure of shoulder EHA p_{L1} is larger than that of "
    "elbow actuator p_{L2}",
    where="V-A, Fig. 20",
    runs=(_BA,),
    measure="bench-a ANNC RMS load pressure |p_Li| [bar] over the run, shoulder against elbow",
    threshold="RMS p_L1 > RMS p_L2",
    window=_w_run,
)
def _s6_pl(runs, w, ctx):
    a, b, _ = w
    tr = runs[_BA]
    v = [x / BAR for x in rms(tr["p_L"], mask(tr, a, b))]
    if not v[0] > v[1]:
        return (
            _r(v, 2),
            False,
            f"RMS p_L {_f(v, 2)} bar (joint 1 / 2): the shoulder's is not the larger",
            {},
        )
    return _r(v, 2), True, "", {}


@_spec(
    claim=6,
    key="bench_a_shoulder_slower",
    quote="the dynamic response of shoulder angle is slower than that of the elbow angle",
    where="V-A, Figs. 17-18",
    runs=(_BA,),
    measure="bench-a ANNC settling time [s]: the earliest time after which |e_i| stays within "
    "BENCH_STEADY_DEG to the end of the run (never: inf), shoulder against elbow",
    threshold=f"settling time (band {BENCH_STEADY_DEG:g} deg) of joint 1 > joint 2",
    window=_w_run,
)
def _s6_slow(runs, w, ctx):
    tr = runs[_BA]
    v = settle_time(tr, BENCH_STEADY_DEG * DEG)
    if not (v[0] > v[1]):
        why = (
            "neither joint settles within the band"
            if not math.isfinite(v[1])
            else "the shoulder settles no later than the elbow"
        )
        return _r(v, 2), False, f"settling times {_f(v, 2)} s (joint 1 / 2): {why}", {}
    return _r(v, 2), True, "", {}


_null(
    claim=6,
    key="accumulators",
    quote="Thus, two hydraulic accumulators are used to store energy and improve the flow "
    "velocity in the hydraulic control loop.",
    where="V-A",
    runs=(),
    measure="-",
    threshold="-",
    unscorable="hardware: the simulated EHA has no accumulators or pump (a supply pressure, where "
    "one is modelled, is a given constant)",
)
_null(
    claim=6,
    key="pressure_preparation",
    quote="However, the duration of energy storage integrated with pressure preparation is "
    "approximately",
    where="V-A, Fig. 20",
    runs=(),
    measure="-",
    threshold="-",
    unscorable="hardware: the duration of the bench's pressure preparation is an input of a "
    "simulation, not an outcome (the readings study's supply=50bar-rise builds the supply up "
    "over 3.5 s on the bench runs)",
)


@_spec(
    claim=6,
    key="bench_a_initial_saturation",
    event=True,
    quote="2–5 s, as shown in Fig. 20, which results in the control current saturation of ± 20 "
    "mA in the initial response time of ANNC, as shown in Fig. 19.",
    where="V-A, Fig. 19",
    runs=(_BA,),
    measure="fraction of the saved times in the initial response with bench-a ANNC |u_cmd_i| > "
    "umax, each joint (the effect; its cause, the pressure preparation, is simulated only in the "
    "readings study's supply=50bar-rise)",
    threshold=f"> {SAT_EMERGES_FRAC:g} on at least one joint",
    window=_w_initial,
)
def _s6_sat0(runs, w, ctx):
    a, b, _ = w
    tr = runs[_BA]
    um = _umax(_BA, tr, ctx)
    v = saturated_fraction(tr, um, mask(tr, a, b))
    if not max(v) > SAT_EMERGES_FRAC:
        ev = window_evidence(tr, _BA, a, b, um)
        return (
            _r(v, 4),
            False,
            f"the ANNC's current stays within +-{um:g} mA in the first {b:g} s. "
            + evidence_text(ev),
            ev,
        )
    return _r(v, 4), True, "", {}


def _w_periodic(c):
    return c.steady_from, c.t1, False


@_spec(
    claim=6,
    key="bench_a_periodic_current",
    quote="After 10 s, two joint angles approach the steady state and the control current "
    "magnitudes of two servo valves are periodically regulated",
    where="V-A, Fig. 19",
    runs=(_BA,),
    measure=f"RMS of u_i(t + {BENCH_A_PERIOD_S:g} s) - u_i(t) over steady state, relative to "
    f"u_i's RMS, each joint ({BENCH_A_PERIOD_S:g} s: the common period of the V-A demands)",
    threshold=f"< {PERIODIC_REL:g} on both joints (PERIODIC_REL)",
    window=_w_periodic,
)
def _s6_periodic(runs, w, ctx):
    a, b, _ = w
    tr = runs[_BA]
    v = periodic_rel(np.asarray(tr["u"]), tr["t"], a, b, BENCH_A_PERIOD_S)
    bad = [not (x < PERIODIC_REL) for x in v]
    if any(bad):
        ev = window_evidence(tr, _BA, a, b, _umax(_BA, tr, ctx))
        return (
            _r(v),
            False,
            f"u changes by {_f(v)} of its RMS over one period on {_joints(bad)}. "
            + evidence_text(ev),
            ev,
        )
    return _r(v), True, "", {}


@_spec(
    claim=6,
    key="chamber_pressures",
    quote="Meanwhile, the cylinder chamber pressures p_{ai} and p_{bi} (i=1,2) of two EHAs are "
    "less than 50 bar, which are constrained by the supply pressure p_s of the pump station.",
    where="V-A, Fig. 20",
    runs=(_BA,),
    measure="bench-a ANNC peak p_ai and p_bi [bar] over the run, each joint (a plant with "
    "chambers, --rod-mm; without them the peak |p_Li|, for reference only)",
    threshold=f"p_a, p_b < {CHAMBER_BAR:g} bar on both joints",
    window=_w_run,
    needs_signals=("p_a", "p_b"),
)
def _s6_chamber(runs, w, ctx):
    a, b, _ = w
    tr = runs[_BA]
    m = mask(tr, a, b)
    if "p_a" not in tr:
        return (
            _r([x / BAR for x in peak(tr["p_L"], m)], 2),
            None,
            "the run models p_L only (no --rod-mm): its chamber pressures p_a, p_b are not "
            "simulated; the value is the peak |p_L|, for which |p_L| < 50 bar is necessary, "
            "not sufficient",
            {},
        )
    v = {k: _r([x / BAR for x in peak(tr[k], m)], 2) for k in ("p_a", "p_b")}
    worst = max(max(v["p_a"]), max(v["p_b"]))
    if worst < CHAMBER_BAR:
        return v, True, "", {}
    return v, False, f"a chamber reaches {worst:.2f} bar", {}


@_spec(
    claim=6,
    key="bench_b_pid_steady_least",
    quote="Although the steady tracking errors of PID are less than the other two controllers",
    where="V-B, Figs. 21-22",
    runs=(_BP, _BT, _BN),
    measure="max |e_i| [deg] in steady state, each joint: PID's below the TBC's and below the "
    "ANNC's on both joints",
    threshold="PID / TBC < 1 and PID / ANNC < 1 on both joints",
    window=_w_steady,
)
def _s6_pid_least(runs, w, ctx):
    v1, h1, r1, e1 = _compare(runs, w, ctx, max_e_deg, _BP, _BT, "deg", "steady max |e|")
    v2, h2, r2, e2 = _compare(runs, w, ctx, max_e_deg, _BP, _BN, "deg", "steady max |e|")
    value = {**v1, **v2}
    evidence = {**e1, **e2, "runs": e1.get("runs", []) + e2.get("runs", [])}
    return value, h1 and h2, " ".join(r for r in (r1, r2) if r), evidence


def _chatter(tr, key, m, scale):
    dt = float(tr["t"][1] - tr["t"][0])
    return [v * scale for v in hf_rms(np.asarray(tr[key])[m], dt, CHATTER_HZ)]


@_spec(
    claim=6,
    key="bench_b_pid_angle_chatter",
    quote="some angle chatters emerge in two joint responses, as shown in Figs. 21 and 22.",
    where="V-B, Figs. 21-22",
    runs=(_BP,),
    measure=f"bench-b PID: RMS of the tracking error's content above {CHATTER_HZ:g} Hz [deg] in "
    "steady state (linear trend removed, Hann window), each joint",
    threshold=f"> {ANGLE_CHATTER_DEG:g} deg on both joints (ANGLE_CHATTER_DEG)",
    window=_w_steady,
)
def _s6_angle_chatter(runs, w, ctx):
    a, b, _ = w
    tr = runs[_BP]
    v = _chatter(tr, "e", mask(tr, a, b), 1.0 / DEG)
    bad = [not (x > ANGLE_CHATTER_DEG) for x in v]
    if any(bad):
        ev = window_evidence(tr, _BP, a, b, _umax(_BP, tr, ctx))
        return (
            _r(v, 4),
            False,
            f"the PID's error above {CHATTER_HZ:g} Hz has RMS {_f(v, 4)} deg, not above "
            f"{ANGLE_CHATTER_DEG:g} deg on {_joints(bad)}. " + evidence_text(ev),
            ev,
        )
    return _r(v, 4), True, "", {}


_null(
    claim=6,
    key="pid_lower_gains_counterfactual",
    quote="Of course, the control gains of PID can be reduced to eliminate these angle chatters, "
    "which may degrade the dynamic and steady performance.",
    where="V-B",
    runs=(_BP,),
    measure="would need bench PID runs at reduced gains",
    threshold="-",
    unscorable="a counterfactual: this study runs the PID at the paper's gains only",
)


@_spec(
    claim=6,
    key="bench_b_annc_steady_4deg",
    quote="Two steady errors of ANNC are less than 4°",
    where="V-B, Figs. 21-22",
    runs=(_BN,),
    measure="bench-b ANNC max |e_i| [deg] in steady state, each joint",
    threshold=f"< {BENCH_STEADY_DEG:g} deg on both joints (BENCH_STEADY_DEG)",
    window=_w_steady,
)
def _s6_b4(runs, w, ctx):
    return _below(runs, w, ctx, _BN, max_e_deg, BENCH_STEADY_DEG, "deg", "max |e|")


@_spec(
    claim=6,
    key="bench_b_annc_better_than_tbc",
    quote="which has more favorable performances than TBC",
    where="V-B, Figs. 21-22",
    runs=(_BT, _BN),
    measure="max |e_i| [deg] in steady state, each joint (more favorable = smaller): ANNC's "
    "below TBC's on both joints",
    threshold="ANNC / TBC < 1 on both joints",
    window=_w_steady,
)
def _s6_better(runs, w, ctx):
    return _compare(runs, w, ctx, max_e_deg, _BN, _BT, "deg", "steady max |e|")


@_spec(
    claim=6,
    key="bench_b_elbow_near_saturation",
    quote="From Fig. 23, the control current of elbow actuator approaches the control "
    "saturation, since the elbow motion frequency is larger",
    where="V-B, Fig. 23",
    runs=(_BP, _BT, _BN),
    measure="peak applied |u_2| [mA] (elbow) in steady state, for each of PID, TBC and ANNC",
    threshold=f">= {APPROACH_FRAC:g} umax for all three (APPROACH_FRAC)",
    window=_w_steady,
)
def _s6_elbow(runs, w, ctx):
    a, b, _ = w
    value, bad, evs = {}, [], []
    for lab in (_BP, _BT, _BN):
        tr = runs[lab]
        um = _umax(lab, tr, ctx)
        v = peak(tr["u"], mask(tr, a, b))[1]
        value[run_name(lab)] = _r(v, 2)
        if not v >= APPROACH_FRAC * um:
            bad.append(f"{run_name(lab)} {v:.2f} mA")
            evs.append(window_evidence(tr, lab, a, b, um))
    if bad:
        return (
            value,
            False,
            f"peak elbow |u| below {APPROACH_FRAC:g} x {ctx.umax:g} mA: {', '.join(bad)}. "
            + " ".join(evidence_text(e) for e in evs),
            {"runs": evs},
        )
    return value, True, "", {}


@_spec(
    claim=6,
    key="bench_b_pid_control_chatter",
    quote="Furthermore, some control chatters also emerges in PID rather than the other two "
    "controllers.",
    where="V-B, Fig. 23",
    runs=(_BP, _BT, _BN),
    measure=f"RMS of the applied current's content above {CHATTER_HZ:g} Hz [mA] in steady state "
    "(linear trend removed, Hann window), each joint: the PID's above the threshold on a joint, "
    "the TBC's and the ANNC's below it on both",
    threshold=f"PID > {CURRENT_CHATTER_MA:g} mA on a joint; TBC, ANNC <= {CURRENT_CHATTER_MA:g} mA "
    "on both (CURRENT_CHATTER_MA)",
    window=_w_steady,
)
def _s6_u_chatter(runs, w, ctx):
    a, b, _ = w
    value, why = {}, []
    for lab in (_BP, _BT, _BN):
        tr = runs[lab]
        v = _chatter(tr, "u", mask(tr, a, b), 1.0)
        value[run_name(lab)] = _r(v, 3)
        chat = max(v) > CURRENT_CHATTER_MA
        if (lab == _BP) != chat:
            why.append(
                f"{run_name(lab)} {'chatters' if chat else 'does not chatter'} "
                f"(RMS above {CHATTER_HZ:g} Hz {_f(v, 3)} mA against {CURRENT_CHATTER_MA:g} mA)"
            )
    if why:
        return value, False, "; ".join(why), {}
    return value, True, "", {}


STATEMENTS.append(
    Spec(
        claim=6,
        key="bench_b_estimate_robust",
        quote="which indicates the robustness of ANNC when two joint demands vary with different "
        "motion frequencies",
        where="V-B, Fig. 24",
        runs=(_BN,),
        measure="relative RMS of W_i'S_i - F_i in steady state, each joint, bench-b ANNC (robust = "
        "the estimate tracks F as in Fig. 9)",
        threshold=f"< {F_TRACK_REL_RMS:g} on both joints (F_TRACK_REL_RMS)",
        window=_w_steady,
        score=_f_track(_BN),
    )
)

CLAIMS = {
    1: ("IV-A, Figs. 3-5", "PID against ANNC on the nominal plant (sim-pid)."),
    2: ("IV-B, Figs. 7-8, 10", "TBC against ANNC on the nominal plant (sim-tbc)."),
    3: (
        "IV-C, Figs. 11-14",
        "TBC against ANNC on the perturbed plant with 20 mA saturation (sim-uncertain).",
    ),
    4: ("IV-B, Fig. 6", "The RBFNN training of W(0) reaches the MSE goals."),
    5: ("IV-B, Fig. 9", "The adapted estimate W'S tracks the model term F (sim-tbc)."),
    6: (
        "V, Figs. 17-24",
        "The 5 ms bench with 20 mA saturation: ANNC alone (bench-a), PID, TBC and ANNC (bench-b).",
    ),
}


# ----------------------------------------------------------------------------- scoring
def score_statement(spec: Spec, trajs: dict, ctx: Context) -> Statement:
    win = spec.window(ctx) if spec.window is not None else None
    st = Statement(
        key=spec.key,
        quote=spec.quote,
        where=spec.where,
        measure=spec.measure,
        window=(
            spec.window_text(ctx)
            if spec.window_text is not None
            else _window_text(*win)
            if win
            else ("the W(0) training record" if spec.needs_training else "-")
        ),
        threshold=spec.threshold,
    )
    missing = [lab for lab in spec.runs if lab not in trajs]
    if spec.unscorable:
        st.reason = spec.unscorable
        if spec.score is not None and not missing:
            st.value = spec.score(trajs, win, ctx)[0]
        return st
    if missing:
        st.reason = f"{_MISSING} ({', '.join(missing)})"
        return st
    if spec.needs_training and not ctx.training:
        st.reason = "no W(0) training record in this study"
        return st
    if any(k not in trajs[lab] for lab in spec.runs for k in spec.needs_signals):
        # not scorable on these runs, stopped or not: the score says why
        st.value, st.holds, st.reason, st.evidence = spec.score(trajs, win, ctx)
        return st
    if win is not None:
        a, b, ro = win
        if b <= a or b > ctx.t1 + _TOL:
            st.reason = f"the window {_window_text(a, b, ro)} is not inside this study's horizon"
            return st
        if spec.key == "bench_a_periodic_current" and b - a < BENCH_A_PERIOD_S:
            st.reason = (
                f"the steady window {_window_text(a, b, ro)} is shorter than one period "
                f"({BENCH_A_PERIOD_S:g} s) in this study's horizon"
            )
            return st
        if not spec.about_stopping:
            short = [lab for lab in spec.runs if t_end(trajs[lab]) < b - _TOL]
            numerical = [
                lab
                for lab in short
                if trajs[lab].get("status") not in (None, "PPC envelope violated")
            ]
            if numerical:  # a solver failure says nothing about the paper's statement
                st.reason = "; ".join(
                    f"{run_name(lab)} stopped at t = {t_end(trajs[lab]):.2f} s "
                    f"({trajs[lab]['status']}): not scorable"
                    for lab in numerical
                )
                return st
            if short and spec.event:  # an event seen before the stop still happened
                value, holds, reason, ev = spec.score(
                    trajs, (a, min(b, *map(t_end, (trajs[x] for x in short))), ro), ctx
                )
                if holds:
                    st.value, st.holds, st.reason, st.evidence = value, holds, reason, ev
                    return st
            if short:
                parts = []
                for lab in short:
                    tr, te = trajs[lab], t_end(trajs[lab])
                    status = tr.get("status")
                    ev = window_evidence(
                        tr, lab, max(0.0, te - EVIDENCE_S), te, _umax(lab, tr, ctx)
                    )
                    st.evidence.setdefault("runs", []).append(ev)
                    parts.append(
                        f"{run_name(lab)} stopped at t = {te:.2f} s"
                        + (f" ({status})" if status else "")
                        + f", before the end of the window ({b:g} s). In the {EVIDENCE_S:g} s "
                        f"before: " + evidence_text(ev)
                    )
                st.holds = False
                st.reason = " ".join(parts)
                return st
        empty = [lab for lab in spec.runs if not mask(trajs[lab], a, b, ro).any()]
        if empty:
            st.reason = f"no saved samples in the window ({', '.join(empty)})"
            return st
    value, holds, reason, ev = spec.score(trajs, win, ctx)
    st.value, st.holds, st.reason, st.evidence = value, holds, reason, ev
    if holds is not None and _has_nan(value):
        st.holds, st.reason = None, "no saved samples in the window"
    return st


def _has_nan(x) -> bool:
    if isinstance(x, dict):
        return any(_has_nan(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return any(_has_nan(v) for v in x)
    return isinstance(x, float) and math.isnan(x)


def score_claims(
    trajs: dict, *, t1: float, steady_from: float, training: dict | None, umax: float
) -> list:
    """Every statement of the six claims scored from ``trajs`` (run label -> trajectory dict,
    the arrays of :func:`ehaarm._simulate.trajectory_arrays`, optionally with the extra keys
    ``law_rz1``, ``law_F``, ``law_c2z2`` (the terms -r z1, F, -C2 z2 of alpha2, N m),
    ``status`` and ``umax``). ``t1``: the study's horizon [s]; ``steady_from``: start of the
    steady window [s]; ``training``: the W(0) training record (or None); ``umax``: the current
    limit [mA] of the saturated scenarios (sim-uncertain, bench-*). Runs not in ``trajs`` make
    the statements that need them unscorable."""
    ctx = Context(float(t1), float(steady_from), float(umax), training)
    out = []
    for cid, (section, text) in CLAIMS.items():
        sts = [score_statement(s, trajs, ctx) for s in STATEMENTS if s.claim == cid]
        out.append(Claim(cid, text, section, sts))
    return out
