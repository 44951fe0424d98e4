"""`ehaarm reproduce --quick` end to end: trajectories, figures, claims.json, REPORT.md."""

import json

from ehaarm._cli import main
from ehaarm._io import load_trajectory
from ehaarm._reproduce import ESTIMATES, FIGURES, RUNS, _label


def test_reproduce_quick(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    log = capsys.readouterr().out
    assert log.count(f"/{len(RUNS)}]") == len(RUNS) == 15
    claims = json.loads((out / "claims.json").read_text())
    assert [c["id"] for c in claims] == [1, 2, 3, 4, 5, 6]
    for c in claims:
        assert isinstance(c["reproduced"], bool) and c["text"] and c["measured"]
    for fname, *_ in FIGURES + ESTIMATES:
        assert (out / fname).stat().st_size > 10_000
    for sc, ctrl, gset, *variant in RUNS:
        arrays, meta = load_trajectory(out / f"{_label(sc, ctrl, gset, *variant)}.npz")
        assert meta["scenario"] == sc and meta["controller"] == ctrl
    report = (out / "REPORT.md").read_text()
    assert "| sim-uncertain | TBC |" in report and "## Claims" in report


def test_reproduce_refuses_bad_gains_before_writing(tmp_path, capsys):
    bad = tmp_path / "g.json"
    bad.write_text('{"gains": {"rho0": 1.5}}')
    assert main(["reproduce", "--quick", "--gains", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "rho0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
