"""Claim-level scoring: the verdict is the conjunction of the scorable statements, missing runs
make statements unscorable, every quote is the paper's, and the reasons are computed."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from ehaarm._studies._paper import _claims as C

from .test_statements import DT, SF, T1, UMAX, mk, win

PAPER = Path(__file__).parents[2] / "shared" / "paper.md"
LABELS = (
    "sim-pid_pid",
    "sim-pid_annc",
    "sim-tbc_tbc",
    "sim-tbc_annc",
    "sim-uncertain_tbc",
    "sim-uncertain_annc",
    "bench-a_annc",
    "bench-b_pid",
    "bench-b_tbc",
    "bench-b_annc",
)


def all_runs(**kw):
    return {lab: mk(**kw) for lab in LABELS}


def scored(trajs, training=None, t1=T1):
    return C.score_claims(trajs, t1=t1, steady_from=SF, training=training, umax=UMAX)


def _st(holds):
    return C.Statement("k", "q", "w", "m", "win", "thr", holds=holds)


@pytest.mark.parametrize(
    "verdicts,expected",
    [
        ([True, True, None], True),
        ([True, False, None], False),
        ([False], False),
        ([None, None], None),
        ([], None),
    ],
)
def test_reproduced_is_the_conjunction_of_scorable_statements(verdicts, expected):
    c = C.Claim(1, "t", "IV-A", [_st(h) for h in verdicts])
    assert c.reproduced is expected and c.to_json()["reproduced"] is expected


def test_claim_verdicts_from_real_scoring():
    for c in scored(all_runs(), {"mse_heldout": [0.05, 0.1], "nodes": [68, 57]}):
        hs = [s.holds for s in c.statements if s.holds is not None]
        assert c.reproduced is (all(hs) if hs else None)
        assert any(s.holds is None for s in c.statements) or c.id == 3


def test_no_runs_no_verdicts():
    claims = scored({})
    assert [c.id for c in claims] == [1, 2, 3, 4, 5, 6]
    assert all(c.reproduced is None for c in claims)
    for c in claims:
        for s in c.statements:
            assert s.holds is None and s.reason


def test_missing_run_gives_null_with_reason():
    trajs = all_runs()
    del trajs["bench-b_tbc"]
    st = {s.key: s for c in scored(trajs) for s in c.statements}
    for key in ("bench_b_pid_steady_least", "bench_b_annc_better_than_tbc"):
        assert st[key].holds is None
        assert st[key].reason.startswith("run not in this study")
        assert "bench-b_tbc" in st[key].reason
    assert st["bench_b_annc_steady_4deg"].holds is not None  # does not need the TBC


def test_subset_without_diagnosis_runs():
    """The readings study passes no diagnosis runs: the statements are scored without them."""
    trajs = all_runs()
    with_diag = {
        **trajs,
        "sim-uncertain_tbc_from-demand": mk(),
        "sim-uncertain_annc_from-demand": mk(),
        "sim-tbc_annc_leak-prior": mk(),
    }
    a = [[s.holds for s in c.statements] for c in scored(trajs)]
    b = [[s.holds for s in c.statements] for c in scored(with_diag)]
    assert a == b
    s = next(s for c in scored(with_diag) for s in c.statements if s.key == "both_in_envelope")
    assert "diagnosis" in s.reason


def test_stopped_run_makes_windowed_statements_false():
    trajs = {**all_runs(), "sim-tbc_annc": mk(t_end=6.0)}
    st = {s.key: s for c in scored(trajs) for s in c.statements}
    for key in ("after_5s_within_1deg", "tbc_current_larger", "estimate_in_neighbourhood"):
        assert st[key].holds is False, key
        assert "sim-tbc ANNC stopped at t = 6.00 s" in st[key].reason
    # a window the run did reach is scored as usual
    trajs = {**all_runs(), "sim-pid_pid": mk(t_end=3.0, u0=150)}
    st = {s.key: s for c in scored(trajs) for s in c.statements}
    assert st["pid_over_100mA"].holds is True
    assert st["pid_dynamic_better"].holds is False


def test_law_terms_in_the_evidence():
    """Where the trajectory carries the terms of alpha2, a failing statement's reason gives
    their RMS over the failing window."""
    tr = mk(err=(3.0, 1.0))
    t = tr["t"]
    tr["law_rz1"] = np.stack([2 * np.sin(t), np.cos(t)], 1)
    tr["law_F"] = np.stack([10 + 0 * t, 3 * np.cos(t)], 1)
    tr["law_c2z2"] = np.stack([np.sin(5 * t), 4 * np.sin(t)], 1)
    s = next(
        s for c in scored({"sim-pid_annc": tr}) for s in c.statements if s.key == "annc_steady_2deg"
    )
    assert s.holds is False
    m = win(tr, SF, T1)
    terms = s.evidence["law_terms_rms_Nm"]
    for name, key in (("-r z1", "law_rz1"), ("F", "law_F"), ("-C2 z2", "law_c2z2")):
        np.testing.assert_allclose(terms[name], np.sqrt(np.mean(tr[key][m] ** 2, 0)), atol=0.01)
    assert s.evidence["largest_law_term"] == ["F", "-C2 z2"]
    assert "alpha2 terms (RMS, N m)" in s.reason and "largest F / -C2 z2" in s.reason


def test_envelope_violation_evidence():
    tr = mk(u_amp=30, umax=UMAX)
    i = int(round(8.0 / DT))
    tr["e"][i, 0] = tr["bound_hi"][i, 0] * 1.2
    tr["tau_contact"][i - 20 : i - 4, 0] = 5.0  # 16 samples: 0.8 s
    s = next(
        s
        for c in scored({"sim-uncertain_annc": tr})
        for s in c.statements
        if s.key == "annc_in_envelope_IVC"
    )
    assert s.holds is False
    ev = s.evidence["runs"][0]
    m = win(tr, 7.0, 8.0)
    np.testing.assert_allclose(
        ev["saturated_fraction"], (np.abs(tr["u_cmd"][m]) > UMAX).mean(0), atol=1e-3
    )
    np.testing.assert_allclose(ev["on_end_stops_s"], [0.8, 0.0], atol=1e-9)
    assert ev["min_margin_t_s"] == pytest.approx(8.0) and ev["min_margin"] < 0
    assert (
        "left the envelope at t = 8.00 s" in s.reason and "on an end stop 0.80 / 0.00 s" in s.reason
    )


def test_json_schema():
    claims = scored(all_runs(), {"mse_heldout": [0.2, 0.1], "nodes": [68, 57]})
    doc = json.loads(json.dumps([c.to_json() for c in claims], allow_nan=False))
    for c in doc:
        assert set(c) == {"id", "text", "paper_section", "reproduced", "statements"}
        assert c["reproduced"] in (True, False, None) and c["text"] and c["paper_section"]
        for s in c["statements"]:
            assert {
                "quote",
                "where",
                "measure",
                "window",
                "threshold",
                "value",
                "holds",
                "reason",
            } <= set(s)
            assert s["holds"] in (True, False, None)
            if s["holds"] is not True:
                assert s["reason"], s["quote"]


def test_specs_are_complete():
    keys = [s.key for s in C.STATEMENTS]
    assert len(keys) == len(set(keys))
    assert sorted({s.claim for s in C.STATEMENTS}) == [1, 2, 3, 4, 5, 6]
    for s in C.STATEMENTS:
        assert s.quote and s.where and s.measure and s.threshold
        assert s.unscorable or s.score is not None


@pytest.mark.skipif(not PAPER.is_file(), reason="the paper's text is not in this checkout")
def test_quotes_are_verbatim():
    text = re.sub(r"\s+", " ", PAPER.read_text())
    for s in C.STATEMENTS:
        assert re.sub(r"\s+", " ", s.quote) in text, s.key


def test_helpers_against_numpy():
    tr = mk(e_ripple=0.2)
    v = C.hf_rms(tr["e"] / (math.pi / 180), DT, 5.0)
    np.testing.assert_allclose(v, [0.2 / math.sqrt(2)] * 2, rtol=0.03)
    assert C.settle_time(mk(err=1.0), 4 * math.pi / 180) == [0.0, 0.0]
    assert C.settle_time(mk(err=5.0, tau=(1e9, 1e9)), 4 * math.pi / 180) == [math.inf] * 2


def test_a_numerical_stop_is_not_scorable_and_an_event_before_a_stop_holds():
    """A solver failure says nothing about the paper: its statements are n/a. An event that
    happened before an envelope violation (the TBC's saturation at the shoulder) holds."""
    tr = mk(t_end=6.0)
    tr["status"] = "solver failure"
    st = {s.key: s for c in scored({**all_runs(), "sim-tbc_annc": tr}) for s in c.statements}
    assert st["after_5s_within_1deg"].holds is None
    assert "solver failure" in st["after_5s_within_1deg"].reason
    sat = mk(t_end=3.0, u_amp=30.0, umax=UMAX)
    sat["status"] = "PPC envelope violated"
    st = {s.key: s for c in scored({**all_runs(), "sim-uncertain_tbc": sat}) for s in c.statements}
    assert st["tbc_saturates_shoulder"].holds is True
    calm = mk(t_end=3.0, u_amp=5.0, umax=UMAX)
    calm["status"] = "PPC envelope violated"
    st = {s.key: s for c in scored({**all_runs(), "sim-uncertain_tbc": calm}) for s in c.statements}
    assert st["tbc_saturates_shoulder"].holds is False
    assert "stopped at t = 3.00 s" in st["tbc_saturates_shoulder"].reason
