"""Sobol indices through SALib: the wrapper recovers the Ishigami function's analytic
indices; a Sobol-design sweep evaluates exactly SALib's Saltelli points and writes its
indices; the design's bad inputs are one line."""

import json
import math

import numpy as np
import pytest

import ehaarm.sweep as sw
from ehaarm import EhaarmError
from ehaarm._cli._main import main
from ehaarm._studies._robustness import _sensitivity as sens


def _ishigami(x, a=7.0, b=0.1):
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def _ishigami_indices(a=7.0, b=0.1):
    """The analytic first- and total-order indices (Ishigami and Homma 1990)."""
    v1 = 0.5 * (1 + b * math.pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * math.pi**8 * (1 / 18 - 1 / 50)
    v = v1 + v2 + v13
    return np.array([v1, v2, 0.0]) / v, np.array([v1 + v13, v2, v13]) / v


def test_wrapper_recovers_the_ishigami_indices():
    names, lo, hi = ("x1", "x2", "x3"), (-math.pi,) * 3, (math.pi,) * 3
    x = sens.design(names, lo, hi, 4096, 7)
    assert x.shape == (4096 * 5, 3)
    si = sens.indices(names, lo, hi, _ishigami(x), confidence=0.95, seed=1)
    s1, st = _ishigami_indices()
    np.testing.assert_allclose(si["S1"], s1, atol=0.03)
    np.testing.assert_allclose(si["ST"], st, atol=0.03)
    assert all(0 < c < 0.1 for c in si["ST_conf"])


def test_constant_and_malformed_outputs():
    names, lo, hi = ("a", "b"), (0.0, 0.0), (1.0, 1.0)
    x = sens.design(names, lo, hi, 8, 0)
    assert sens.indices(names, lo, hi, np.ones(len(x)))["note"] == "constant output"
    with pytest.raises(EhaarmError, match="one finite value per design point"):
        sens.indices(names, lo, hi, np.ones(len(x) - 1))
    y = np.arange(len(x), dtype=float)
    y[3] = np.nan
    with pytest.raises(EhaarmError, match="finite"):
        sens.indices(names, lo, hi, y)


@pytest.mark.parametrize("n", [3, 0, 1, 6, 1000])
def test_base_samples_must_be_a_power_of_two(n):
    with pytest.raises(EhaarmError, match="power of 2"):
        sw.VarySpec(paper_sample0=False, design="sobol", base_samples=n)


@pytest.mark.slow  # a sweep: with the slow tests (CI runs them)
def test_sobol_sweep_runs_salibs_points(tmp_path, capsys):
    from SALib.sample import sobol as salib_sobol

    out = tmp_path / "sob"
    code = main(
        [
            "sweep",
            "--design",
            "sobol",
            "--samples",
            "4",
            "--controller",
            "pid",
            "--vary",
            "m1=0.5:1.5",
            "--vary",
            "mu=0.5:1.5",
            "--t1",
            "0.3",
            "--block",
            "4",
            "--cpu-workers",
            "0",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert code == 0, capsys.readouterr().err
    assert "4 base samples x (2 parameters + 2) = 16 rollouts" in capsys.readouterr().err
    vary = sw.VarySpec(
        names=("m1", "mu"),
        lo=(0.5, 0.5),
        hi=(1.5, 1.5),
        paper_sample0=False,
        design="sobol",
        base_samples=4,
    )
    cfg = sw.SweepConfig(controllers=("pid",), samples=16, vary=vary, t1=0.3, block=4)
    res = sw.load_results(out, cfg)["pid"]
    want = salib_sobol.sample(
        sens.problem(("m1", "mu"), (0.5, 0.5), (1.5, 1.5)),
        4,
        calc_second_order=False,
        scramble=True,
        seed=0,
    )
    np.testing.assert_array_equal(res["factors"], want)
    doc = json.loads((out / "sobol.json").read_text())
    assert set(doc["controllers"]["pid"]) == {"violation", "min_margin", "rms_e_worse"}
    d = doc["controllers"]["pid"]["rms_e_worse"]
    assert len(d["S1"]) == 2 and len(d["ST_conf"]) == 2
    assert (out / "sobol.png").is_file() and "Sobol indices" in (out / "summary.txt").read_text()


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--samples", "6"], "power of 2"),
        (["--samples", "4", "--dist", "lognormal"], "samples uniform ranges"),
        (["--samples", "4", "--radius", "0.1"], "not --radius"),
        (["--design", "lhs"], "--design must be random or sobol"),
    ],
)
def test_bad_sobol_requests(tmp_path, capsys, extra, needle):
    out = tmp_path / "s"
    argv = ["sweep", "--controller", "pid", "--out", str(out)]
    argv += extra if extra[0] == "--design" else ["--design", "sobol", *extra]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
