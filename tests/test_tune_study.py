"""The tuning study as a library call: ``ehaarm tune`` writes the gains document that
``ehaarm.tune.tune_study`` returns for the same inputs, and prints its lines; the improved
decision, the document's gains and the held-out rows, without rollouts."""

import json
import re

import pytest

import ehaarm
import ehaarm.tune as tn
from ehaarm._cli._main import main
from ehaarm._control._gains import get_gains
from ehaarm._io import json_default, strict_json
from ehaarm._registry import make_controller
from ehaarm._studies._tuning import _study
from ehaarm._studies._tuning._heldout import paired_change


def _timeless(doc):
    """The document as JSON reads it back, without its wall times."""
    doc = json.loads(json.dumps(strict_json(doc), default=json_default))
    for h in doc["history"]:
        del h["wall_s"], h["elapsed_s"]
    del doc["meta"]["tune_wall_s"]
    return doc


def _untimed(text):
    return re.sub(r"\[\d+\.\d s\]|in \d+ s", "T", text)


def test_the_command_writes_the_library_study(tmp_path, capsys):
    """The cheapest CLI run of tests/test_tune.py (its fixed-cmaes case, so the programs are
    compiled once for both) against tune_study on the same scenario, controller, sizes and
    defaults."""
    out = tmp_path / "g.json"
    argv = ["tune", "--scenario", "sim-pid", "--controller", "pid", "--batch", "2"]
    argv += ["--steps", "1", "--t1", "0.5", "--engine", "fixed", "--method", "cmaes"]
    argv += ["--heldout", "2", "--cpu-workers", "0", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    written = json.loads(out.read_text())

    lines = []
    study = tn.tune_study(
        make_controller("pid"),
        tn.make_problem(ehaarm.get_scenario("sim-pid"), t1=0.5),
        ("kp", "ki", "kd"),
        batch=2,
        steps=1,
        method="cmaes",
        heldout=2,
        paper=get_gains(make_controller("pid")),
        settings=written["settings"],  # the command's record of its flags, written as given
        progress=lines.append,
    )
    assert _timeless(study.document) == _timeless(written)
    assert study.document["meta"]["command"] is None  # not run as `ehaarm` here
    assert study.improved is written["improved"]
    assert study.document["heldout"] == study.heldout
    verdict = "improved" if study.improved else "no improvement shown"
    assert f"{verdict} ({study.improved_on})" in printed
    assert tn.format_table(study.heldout["table"]) in printed
    assert [_untimed(s) for s in lines] == [
        _untimed(s) for s in printed.splitlines() if s.startswith(("step ", "tuned in", "held-out"))
    ]


def _result(best_step=1, before=2.0, after=1.0):
    return tn.TuneResult(
        gains={"kp": [2.0, 2.0]},
        start_gains={"kp": [1.0, 1.0]},
        history=[{"step": 0, "wall_s": 0.0}],
        loss_before=before,
        loss_after=after,
        best_step=best_step,
    )


@pytest.mark.parametrize(
    "best_step,after,losses,want",
    [
        (1, 1.0, None, True),
        (0, 2.0, None, False),  # the start chosen
        # held-out: every plant's loss down, the interval below zero
        (1, 1.0, ([3.0, 3.0, 3.0, 3.0], [2.0, 2.1, 1.9, 2.0]), True),
        (1, 1.0, ([3.0, 3.0, 3.0, 3.0], [3.0, 3.0, 3.0, 3.0]), False),  # held-out decides
        # the mean down by 0.25 %, within the plants' noise: no improvement shown
        (1, 1.0, ([3.0, 3.5, 3.0, 3.5], [2.9, 3.6, 2.95, 3.52]), False),
    ],
)
def test_improvement_decides_on_held_out_plants_where_there_are_some(
    best_step, after, losses, want
):
    import numpy as np

    res = _result(best_step=best_step, after=after)
    table = None
    if losses is not None:
        before_l, after_l = losses
        table = {
            "start": {"loss_mean": float(np.mean(before_l)), "plants": 4},
            "tuned": {
                "loss_mean": float(np.mean(after_l)),
                "plants": 4,
                "change_from_start": paired_change(before_l, after_l),
            },
        }
    improved, basis = tn.improvement(res, table)
    assert improved is want
    if table is None:
        assert basis == "validation objective (no held-out plants: --heldout 0)"
    else:
        assert basis.startswith("held-out mean loss on 4 plants") and "95 % CI" in basis
    doc = tn.gains_document(res, improved=improved, improved_on=basis, start={"ki": 3.0, "kp": 9.0})
    # the start's other gains kept, the tuned ones (or their start values) over them
    assert doc["gains"] == {"ki": 3.0, "kp": [2.0, 2.0] if want else [1.0, 1.0]}
    assert list(doc)[:9] == [
        "gains",
        "loss_before",
        "loss_after",
        "loss_on",
        "start_gains",
        "best_step",
        "settings",
        "history",
        "meta",
    ]
    assert (doc["improved"], doc["improved_on"]) == (want, basis) and "heldout" not in doc


def test_the_paired_change_is_the_student_t_interval_of_the_differences():
    """Against NumPy and the t quantile: mean(d) +- t_{0.975, n-1} s(d) / sqrt(n) for the
    per-plant differences d; a spread-free difference is exact; one plant has no interval."""
    import numpy as np
    from scipy.stats import t as student

    rng = np.random.default_rng(5)
    before = rng.lognormal(3.0, 0.5, 12)
    after = before * rng.normal(0.95, 0.05, 12)
    d = after - before
    half = student.ppf(0.975, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size)
    ch = paired_change(before, after)
    assert ch["plants"] == 12 and ch["mean"] == pytest.approx(d.mean(), rel=1e-12)
    np.testing.assert_allclose(ch["ci"], [d.mean() - half, d.mean() + half], rtol=1e-10)
    assert paired_change([1.0, 2.0], [0.5, 1.5])["ci"] == [-0.5, -0.5]
    one = paired_change([1.0], [0.5])
    assert one["mean"] == -0.5 and all(np.isnan(one["ci"]))
    assert all(np.isnan(paired_change([1.0, 2.0], [np.inf, 1.0])["ci"]))


def test_held_out_rows_paper_first_compare_last(monkeypatch):
    """Rows "paper" (only where its gains differ from the start's), "start", "tuned" and
    "compare LABEL", each from evaluate on the same plants."""
    seen = []

    def fake_evaluate(c, problem, *, n, seed, factor_range):
        seen.append((get_gains(c)["kp"], n, seed, factor_range))
        return {"kp": get_gains(c)["kp"], "loss_total": [float(get_gains(c)["kp"][0])] * n}

    monkeypatch.setattr(_study, "evaluate", fake_evaluate)
    monkeypatch.setattr(_study, "summarise", lambda ev: ev)
    ctrl = make_controller("pid", gains={"kp": 50.0})
    problem = tn.make_problem(ehaarm.get_scenario("sim-pid"), t1=0.5)
    paper = get_gains(make_controller("pid"))
    table = tn.held_out_comparison(
        ctrl, {"kp": 60.0}, problem, n=3, seed=7, paper=paper, compare={"x.json": {"kp": 70.0}}
    )
    assert list(table) == ["paper", "start", "tuned", "compare x.json"]
    # the tuned row's change from the start, plant by plant (here 60 - 50 on each of 3)
    assert table["tuned"]["change_from_start"] == {
        "plants": 3,
        "mean": 10.0,
        "confidence": 0.95,
        "ci": [10.0, 10.0],
    }
    assert [float(v[0]) for v, *_ in seen] == [paper["kp"][0], 50.0, 60.0, 70.0]
    assert {s[1:] for s in seen} == {(3, 7, tn.DEFAULT_RANGE)}
    same = tn.held_out_comparison(make_controller("pid"), {"kp": 60.0}, problem, n=3, paper=paper)
    assert list(same) == ["start", "tuned"]  # the paper's gains are the start's
