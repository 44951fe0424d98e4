"""Replaying a sweep's sample: on the sweep's own engine its metrics equal the sweep's
bitwise (the same block program, extended with the save grid); on the adaptive solver they
agree with the fixed step's within its accuracy on ordinary samples; and every bad replay
request is one line with exit 2, nothing written."""

import json
import shutil

import numpy as np
import pytest

import ehaarm.sweep as sw
from ehaarm._cli._main import main
from ehaarm._errors import EhaarmError
from ehaarm._io import load_trajectory, shipped_weights_path

CFG = dict(controllers=("tbc",), samples=6, t1=1.0, block=2, chunk=3)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "sw"
    sw.run_sweep(sw.SweepConfig(**CFG), out, progress=False, log=lambda m: None)
    return out


def test_fixed_replay_equals_the_sweep_bitwise(swept, tmp_path, capsys):
    res = sw.load_results(swept, sw.SweepConfig(**CFG))["tbc"]
    for i in (0, 4):
        rep = sw.replay_sample(swept, i)
        assert rep.equal(), rep.comparison()
        np.testing.assert_array_equal(rep.metrics["rms_e"], res["rms_e"][i])
        # the saved trajectory is the one the metrics were computed on: the RMS over its
        # saved times of the error, and the peak applied current, are the sweep's
        e = rep.arrays["e"].astype(float)
        rms = np.degrees(np.sqrt(np.mean(e**2, axis=0)))
        np.testing.assert_allclose(rms, res["rms_e"][i], rtol=1e-5)
        np.testing.assert_allclose(np.max(np.abs(rep.arrays["u"]), 0), res["peak_u"][i], rtol=1e-6)
    out = tmp_path / "s4.npz"
    assert main(["simulate", "--from-sweep", str(swept), "--sample", "4", "--out", str(out)]) == 0
    assert "equal the sweep's bitwise" in capsys.readouterr().out
    arrays, meta = load_trajectory(out)
    assert meta["replay"]["sample"] == 4 and meta["replay"]["metrics_equal_sweep"] is True
    assert arrays["q"].shape == (101, 2)


@pytest.mark.slow  # an adaptive compile: with the slow tests (CI runs them)
def test_adaptive_replay_agrees_on_ordinary_samples(swept):
    res = sw.load_results(swept, sw.SweepConfig(**CFG))["tbc"]
    ordinary = [i for i in range(1, 6) if res["min_margin"][i] > 0.3]
    assert ordinary, res["min_margin"]
    for i in ordinary[:2]:
        rep = sw.replay_sample(swept, i, engine="adaptive")
        np.testing.assert_allclose(rep.metrics["rms_e"], res["rms_e"][i], rtol=2e-3)
        np.testing.assert_allclose(rep.metrics["min_margin"], res["min_margin"][i], atol=2e-3)
        assert bool(rep.metrics["envelope_held"]) == bool(res["envelope_held"][i])


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--sample", "6"], "--sample must be in [0, 5]"),
        (["--sample", "-1"], "--sample must be in [0, 5]"),
        (["--sample", "1", "--controller", "pid"], "the sweep ran tbc, not 'pid'"),
        (["--sample", "1", "--t1", "3"], "--t1: a replay takes these"),
        (["--sample", "1", "--scenario", "sim-tbc"], "--scenario: a replay takes these"),
        (["--sample", "1", "--supply-rise", "0"], "--supply-rise: a replay takes these"),
        (["--sample", "1", "--delay", "0.005"], "--delay: a replay takes these"),
        (["--sample", "1", "--noise-deg", "0.5"], "--noise-deg: a replay takes these"),
        (
            ["--sample", "1", "--valve-hz", "20", "--encoder-counts", "100"],
            "--valve-hz, --encoder-counts: a replay",
        ),
        (["--sample", "1", "--sensor-seed", "5"], "--sensor-seed: a replay takes these"),
        (["--sample", "1", "--rod-mm", "16"], "--rod-mm: a replay takes these"),
        (["--sample", "1", "--save-dt", "0.002"], "a replay saves on the sweep's grid"),
        (["--sample", "1", "--engine", "euler"], "--engine must be one of fixed, adaptive"),
        ([], "needs both --from-sweep DIR and --sample I"),
    ],
)
def test_bad_replays_are_one_line(swept, tmp_path, capsys, extra, needle):
    out = tmp_path / "r.npz"
    code = main(["simulate", "--from-sweep", str(swept), *extra, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_replay_never_writes_into_the_sweep_folder(swept, capsys):
    before = sorted(p.name for p in swept.rglob("*"))
    code = main(
        [
            "simulate",
            "--from-sweep",
            str(swept),
            "--sample",
            "1",
            "--out",
            str(swept / "results_tbc.npz"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "inside the sweep folder" in err
    assert sorted(p.name for p in swept.rglob("*")) == before


def test_a_folder_that_is_not_a_sweep(tmp_path, capsys):
    out = tmp_path / "r.npz"
    code = main(["simulate", "--from-sweep", str(tmp_path), "--sample", "0", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "not a sweep folder" in err and not out.exists()


def test_a_relative_w0_is_kept_by_its_absolute_path_for_resume_and_replay(tmp_path, monkeypatch):
    """A sweep run with --w0 given relative to one folder resumes and rebuilds its settings
    from another (where the same file has another relative path); a folder that recorded
    the path as typed is read relative to the folder it ran in, and elsewhere the missing
    file is named, not the folder called damaged."""
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    shutil.copy(shipped_weights_path(), a / "w.npz")
    small = dict(controllers=("annc",), samples=2, t1=0.05, block=2, chunk=2)
    monkeypatch.chdir(a)
    cfg = sw.SweepConfig(**small, w0="w.npz")
    assert cfg.w0 == str(a / "w.npz")
    out = tmp_path / "sw"
    first = sw.run_sweep(cfg, out, progress=False, log=lambda m: None)
    monkeypatch.chdir(b)
    again = sw.run_sweep(
        sw.SweepConfig(**small, w0="../a/w.npz"),
        out,
        resume=True,
        progress=False,
        log=lambda m: None,
    )
    assert json.dumps(again, sort_keys=True) == json.dumps(first, sort_keys=True)  # (NaNs too)
    assert sw.config_from_folder(out)[0].to_dict() == cfg.to_dict()
    # a record of the path as typed (folders written before it was kept absolute)
    doc = json.loads((out / "sweep.json").read_text())
    doc["settings"]["w0"] = "w.npz"
    (out / "sweep.json").write_text(json.dumps(doc))
    with pytest.raises(EhaarmError, match=r"'w.npz', which is not there \(a relative path"):
        sw.config_from_folder(out)
    monkeypatch.chdir(a)
    assert sw.config_from_folder(out)[0].to_dict() == cfg.to_dict()
