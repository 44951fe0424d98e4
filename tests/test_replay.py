"""Replaying a sweep's sample: on the sweep's own engine its metrics equal the sweep's
bitwise (the same block program, extended with the save grid); on the adaptive solver they
agree with the fixed step's within its accuracy on ordinary samples; and every bad replay
request is one line with exit 2, nothing written."""

import numpy as np
import pytest

import ehaarm.sweep as sw
from ehaarm._cli._main import main
from ehaarm._io import load_trajectory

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
