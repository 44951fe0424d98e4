"""The paper's claims (SPEC section 4), each scored by code from trajectories.

Every verdict is computed here from trajectory dicts (SPEC section 5 arrays), never written by
hand. Each claim is a conjunction of named checks; a check carries the paper's statement, the
number we measured and, for the report, the likely reason when it fails.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

_DEG = 180.0 / math.pi

# What "closely" means for Fig. 9: relative RMS of F_hat - F below this, for t >= 10 s.
F_TRACK_REL_RMS = 0.2
# "near t = 0" for the PID's >100 mA currents of Fig. 5.
NEAR_ZERO_S = 0.5


@dataclasses.dataclass
class Check:
    name: str
    passed: bool
    measured: dict
    reason_if_failed: str = ""


@dataclasses.dataclass
class Claim:
    id: int
    text: str
    checks: list

    @property
    def reproduced(self) -> bool:
        return all(c.passed for c in self.checks)

    def to_json(self) -> dict:
        measured = {}
        for c in self.checks:
            for k, v in c.measured.items():
                measured[f"{c.name}: {k}"] = v
        return {
            "id": self.id,
            "text": self.text,
            "reproduced": bool(self.reproduced),
            "measured": measured,
            "checks": [{"name": c.name, "passed": bool(c.passed)} for c in self.checks],
        }


# ----------------------------------------------------------------------------- measures
def _after(tr, t_from):
    keep = tr["t"] >= t_from - 1e-12
    return keep


def steady_max_e_deg(tr, t_from) -> list:
    """max |e_i| [deg] for t >= t_from; inf if the run ended before t_from."""
    keep = _after(tr, t_from)
    if not keep.any():
        return [math.inf, math.inf]
    return (np.abs(tr["e"][keep]).max(axis=0) * _DEG).tolist()


def completed(tr, t1) -> bool:
    return bool(tr["t"].size) and bool(tr["t"][-1] >= t1 - 1e-9)


def inside_envelope(tr, t1) -> bool:
    """Inside the PPC envelope at every saved time, and the run reached t1."""
    inside = (tr["e"] > tr["bound_lo"]) & (tr["e"] < tr["bound_hi"])
    return bool(inside.all()) and completed(tr, t1)


def peak_u(tr, t_to=math.inf) -> list:
    keep = tr["t"] <= t_to + 1e-12
    return np.abs(tr["u"][keep]).max(axis=0).tolist()


def rms_u(tr, t_from=0.0) -> list:
    keep = _after(tr, t_from)
    return np.sqrt(np.mean(tr["u"][keep] ** 2, axis=0)).tolist()


def saturated_fraction(tr, umax) -> list:
    sat = np.abs(tr["u_cmd"]) > umax * (1 + 1e-12)
    return sat.mean(axis=0).tolist()


def f_rel_rms(tr, t_from) -> list:
    keep = _after(tr, t_from)
    if not keep.any():
        return [math.inf, math.inf]
    d = tr["F_hat"][keep] - tr["F_true"][keep]
    return (
        np.sqrt(np.mean(d**2, axis=0)) / np.sqrt(np.mean(tr["F_true"][keep] ** 2, axis=0))
    ).tolist()


def _r(x, nd=3):
    return [round(float(v), nd) for v in x]


# ----------------------------------------------------------------------------- claims
def claim1(pid, annc, t1, steady_from) -> Claim:
    e_a, e_p = steady_max_e_deg(annc, steady_from), steady_max_e_deg(pid, steady_from)
    up = peak_u(pid, NEAR_ZERO_S)
    return Claim(
        1,
        "IV-A: ANNC steady errors |e_i| < 2 deg; PID currents exceed 100 mA near t = 0; "
        "PID steady error larger than ANNC's.",
        [
            Check(
                "ANNC steady |e| < 2 deg",
                completed(annc, t1) and max(e_a) < 2.0,
                {"ANNC steady max |e| [deg]": _r(e_a)},
                "the ANNC's steady error exceeds the PPC's rho(inf) k = 2 deg bound or the run stopped",
            ),
            Check(
                "PID > 100 mA near t = 0",
                min(up) > 100.0,
                {f"PID peak |u| for t <= {NEAR_ZERO_S} s [mA]": _r(up, 1)},
                "the PID start-up current depends on the unstated initial state",
            ),
            Check(
                "PID steady error > ANNC's",
                completed(annc, t1) and completed(pid, t1) and all(p > a for p, a in zip(e_p, e_a)),
                {"PID steady max |e| [deg]": _r(e_p), "ANNC steady max |e| [deg]": _r(e_a)},
                "on this plant PID's steady error is not larger than the ANNC's on every joint",
            ),
        ],
    )


def claim2(tbc, annc, t1, after_s=5.0) -> Claim:
    e_t, e_a = steady_max_e_deg(tbc, after_s), steady_max_e_deg(annc, after_s)
    up_t = peak_u(tbc)
    r_t, r_a = rms_u(tbc), rms_u(annc)
    return Claim(
        2,
        "IV-B: after 5 s, TBC and ANNC errors < 1 deg; TBC current exceeds 20 mA; "
        "ANNC's current is smaller than TBC's.",
        [
            Check(
                "TBC |e| < 1 deg after 5 s",
                completed(tbc, t1) and max(e_t) < 1.0,
                {f"TBC max |e| for t >= {after_s:g} s [deg]": _r(e_t)},
                "the TBC did not converge",
            ),
            Check(
                "ANNC |e| < 1 deg after 5 s",
                completed(annc, t1) and max(e_a) < 1.0,
                {f"ANNC max |e| for t >= {after_s:g} s [deg]": _r(e_a)},
                "without the exact model the ANNC's error shrinks only about as fast as the envelope "
                "(k rho(5 s) = 9.6 deg, k rho(10 s) = 2.6 deg); the exact-model TBC's goes to zero",
            ),
            Check(
                "TBC current > 20 mA",
                completed(tbc, t1) and max(up_t) > 20.0,
                {"TBC peak |u| [mA]": _r(up_t, 1)},
                "the TBC current stays below 20 mA",
            ),
            Check(
                "ANNC current < TBC's (RMS, both joints)",
                completed(tbc, t1) and completed(annc, t1) and all(a < t for a, t in zip(r_a, r_t)),
                {"TBC RMS u [mA]": _r(r_t, 2), "ANNC RMS u [mA]": _r(r_a, 2)},
                "on the nominal plant the TBC has the exact model; the ANNC needs no less current "
                "to track the same demand, and its approximation error costs extra correction",
            ),
        ],
    )


def claim3(tbc, annc, t1, umax, from_demand=None) -> Claim:
    """``from_demand``: optional (tbc, annc) runs started on the demand, reported beside
    the verdict as a diagnosis of the start-up (they do not change it)."""
    sat_t = saturated_fraction(tbc, umax)
    r_t, r_a = rms_u(tbc), rms_u(annc)
    diag = {}
    if from_demand is not None:
        diag = {
            "TBC inside envelope when started on the demand": inside_envelope(from_demand[0], t1),
            "ANNC inside envelope when started on the demand": inside_envelope(from_demand[1], t1),
        }
    return Claim(
        3,
        "IV-C: with uncertainty and 20 mA saturation, TBC and ANNC stay inside the PPC "
        "envelope; TBC saturates at the shoulder; ANNC's currents are smaller than TBC's.",
        [
            Check(
                "TBC inside envelope",
                inside_envelope(tbc, t1),
                {"TBC run reached [s]": round(float(tbc["t"][-1]), 2), **diag},
                "from rest at the lower joint limits, the saturated current (20 mA, 44 bar) cannot "
                "supply the start-up effort that the shrinking envelope demands; the error leaves it",
            ),
            Check(
                "ANNC inside envelope",
                inside_envelope(annc, t1),
                {"ANNC run reached [s]": round(float(annc["t"][-1]), 2)},
                "the same start-up saturation; the adaptive weights cannot add actuator authority",
            ),
            Check(
                "TBC saturates at the shoulder",
                sat_t[0] > 0.0,
                {"TBC saturated fraction per joint": _r(sat_t)},
                "the TBC's shoulder current never saturates",
            ),
            Check(
                "ANNC current < TBC's (RMS, both joints)",
                completed(annc, t1) and completed(tbc, t1) and all(a < t for a, t in zip(r_a, r_t)),
                {"TBC RMS u [mA]": _r(r_t, 2), "ANNC RMS u [mA]": _r(r_a, 2)},
                "not comparable when a run stopped; otherwise the ANNC needs as much current",
            ),
        ],
    )


def claim4(training: dict | None) -> Claim:
    """From the W(0) file's training record: held-out MSE per joint against the goals."""
    if not training:
        return Claim(
            4,
            "Fig. 6: training reaches MSE goals 0.1 (joint 1, 68 nodes) and 0.15 (joint 2, 57 nodes).",
            [
                Check(
                    "training record present",
                    False,
                    {},
                    "no pretrained W(0) file with a training record",
                )
            ],
        )
    mse, goal = training["mse_heldout"], training.get("goal", [0.1, 0.15])
    return Claim(
        4,
        "Fig. 6: training reaches MSE goals 0.1 (joint 1, 68 nodes) and 0.15 (joint 2, 57 nodes).",
        [
            Check(
                "joint 1 held-out MSE <= 0.1",
                mse[0] <= goal[0],
                {
                    "held-out MSE joint 1": round(float(mse[0]), 4),
                    "target normalisation": training.get("normalisation", ""),
                    "held-out MSE raw [N^2 m^2]": training.get("mse_heldout_raw_Nm2"),
                    "W(0) made by": training.get("command", ""),
                },
                "the tanh-smoothed Coulomb friction is most of F's variance; Gaussians of sigma^2 = 1 "
                "on fixed centres cannot fit that step (training the centres and widths can)",
            ),
            Check(
                "joint 2 held-out MSE <= 0.15",
                mse[1] <= goal[1],
                {"held-out MSE joint 2": round(float(mse[1]), 4)},
                "as for joint 1: the friction step dominates F2",
            ),
        ],
    )


def claim5(annc, steady_from, leak_prior=None) -> Claim:
    """``leak_prior``: optional run of the ANNC leaking towards W(0), reported as a diagnosis."""
    rel = f_rel_rms(annc, steady_from)
    diag = (
        {}
        if leak_prior is None
        else {
            "relative RMS with leakage towards W(0) (diagnosis)": _r(
                f_rel_rms(leak_prior, steady_from)
            )
        }
    )
    return Claim(
        5,
        "Fig. 9: the adapted estimate W'S tracks F closely.",
        [
            Check(
                f"relative RMS of W'S - F < {F_TRACK_REL_RMS} after {steady_from:g} s (sim-tbc)",
                max(rel) < F_TRACK_REL_RMS,
                {"relative RMS per joint": _r(rel), **diag},
                "the leakage -Gamma eta W of (29) decays the pretrained W(0) with time constant "
                "1/(Gamma eta) = 2.5 s, faster than the learning term Gamma S z2 (small once z2 is small) "
                "rebuilds it: after 10 s W'S is near zero and the loop tracks on its C2 z2 feedback",
            ),
        ],
    )


def claim6(bench_runs: dict, t1, steady_from) -> Claim:
    checks = []
    for name, tr in bench_runs.items():
        e = steady_max_e_deg(tr, steady_from)
        checks.append(
            Check(
                f"{name} ANNC steady |e| < 4 deg",
                completed(tr, t1) and max(e) < 4.0,
                {
                    f"{name} steady max |e| [deg]": _r(e),
                    f"{name} run reached [s]": round(float(tr["t"][-1]), 2),
                },
                "the 5 ms zero-order hold with the shipped bench gains does not reach it",
            )
        )
    return Claim(
        6, "V: on the 5 ms bench with 20 mA saturation, ANNC steady errors < 4 deg.", checks
    )
