"""The degradation curve: common random numbers (sample i's factor at radius r is exactly
1 + r u_i, with u_i from its key alone), the probabilities and Bonferroni lower bounds
against scipy's binomial tails, the margin, the CLI's outputs and its refusals."""

import json

import jax
import numpy as np
import pytest
from scipy.stats import binom, norm

import ehaarm.sweep as sw
from ehaarm import EhaarmError
from ehaarm._cli._main import main
from ehaarm._studies._robustness._degradation import samples_to_certify


def _w(seed, idx, d):
    """Each sample key's uniform draws w in (-1, 1), re-derived from the key alone: the
    uint32 bits of random.bits(fold_in(PRNGKey(seed), i)), one per varied parameter."""
    key = jax.random.PRNGKey(seed)
    bits = np.array(
        [np.asarray(jax.random.bits(jax.random.fold_in(key, i), (d,), np.uint32)) for i in idx]
    )
    return 2.0 * ((bits.astype(np.float64) + 0.5) / 2.0**32) - 1.0


@pytest.mark.parametrize("dist", ["uniform", "lognormal"])
def test_common_random_numbers_scale_one_draw(dist):
    base = sw.SweepConfig(
        controllers=("pid",), samples=64, vary=sw.VarySpec(dist=dist, paper_sample0=False)
    )
    idx = np.arange(64)
    f = {r: sw.sample_factors(sw.at_radius(base, r).vary, 0, idx) for r in (0.1, 0.25, 0.6)}
    if dist == "uniform":
        w = _w(0, idx, 8)
        for r, fr in f.items():
            np.testing.assert_array_equal(fr, 1.0 + r * w)  # exactly, bit for bit
        np.testing.assert_array_equal(
            sw.sample_factors(sw.VarySpec(paper_sample0=False), 0, idx), 1.0 + 0.5 * w
        )
    else:
        z = norm.ppf((_w(0, idx, 8) + 1.0) / 2.0)  # each key's normal draw
        for r, fr in f.items():
            np.testing.assert_allclose(np.log(fr), np.log(1 + r) * z / norm.ppf(0.975), rtol=1e-12)
        assert abs(np.mean(z)) < 0.5 and 0.6 < np.std(z) < 1.4


def _res(held, margin=None):
    n = len(held)
    return {
        "index": np.arange(n),
        "status": np.zeros(n, np.int32),
        "envelope_held": np.asarray(held, bool),
        "steady_max_e": np.tile(
            np.asarray(margin if margin is not None else np.zeros(n))[:, None], 2
        ),
        "rms_e": np.zeros((n, 2)),
        "peak_u": np.zeros((n, 2)),
        "sat_frac": np.zeros(n),
        "min_margin": np.ones(n),
    }


def test_curve_bounds_and_margin_against_binomial_tails():
    n = 200
    held = {0.1: np.arange(n) >= 0, 0.2: np.arange(n) >= 2, 0.4: np.arange(n) >= 30}
    steady = np.linspace(0, 4, n)  # steady_e < 2 holds on the first half
    results = {r: {"c": _res(h, steady)} for r, h in held.items()}
    reqs = [sw.Requirement("envelope"), sw.Requirement("steady_e<2")]
    doc = sw.degradation(results, reqs, paper_sample=True, confidence=0.9, risk=0.05)
    level = 1 - 0.1 / 3
    assert doc["bound_level"] == pytest.approx(level)
    pts = doc["controllers"]["c"]["envelope"]["points"]
    for p, k in zip(pts, (199, 198, 170)):  # sample 0 (the paper's case) is not counted
        assert (p["k"], p["n"]) == (k, 199)
        assert binom.sf(k - 1, 199, p["lower_bound"]) == pytest.approx(1 - level, rel=1e-6)
    # 199/199 and 198/199 certify 0.95 at this level, 170/199 does not
    assert [p["lower_bound"] >= 0.95 for p in pts] == [True, True, False]
    assert doc["controllers"]["c"]["envelope"]["margin"] == 0.2
    st = doc["controllers"]["c"]["steady_e<2"]["points"][0]
    assert st["k"] == int(np.sum(steady[1:] < 2))
    assert doc["controllers"]["c"]["steady_e<2"]["margin"] is None


def test_samples_to_certify():
    need = samples_to_certify(0.05, 0.975)
    assert (1 - 0.975) ** (1 / need) >= 0.95 > (1 - 0.975) ** (1 / (need - 1))


@pytest.mark.parametrize(
    "text", ["steady_e<", "foo<2", "steady_e=2", "steady_e<nan", "steady_e<abc", "<2"]
)
def test_bad_requirements(text):
    with pytest.raises(EhaarmError, match="^require"):
        sw.Requirement(text)


def test_cli_writes_curve_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "deg"
    base = [
        "sweep",
        "--controller",
        "pid",
        "--samples",
        "5",
        "--t1",
        "0.3",
        "--block",
        "2",
        "--cpu-workers",
        "0",
        "--no-progress",
    ]
    assert main(base + ["--radius", "0.3,0.1", "--require", "rms_e<90", "--out", str(out)]) == 0
    doc = json.loads((out / "degradation.json").read_text())
    assert doc["radii"] == [0.1, 0.3] and (out / "degradation.png").is_file()
    assert set(doc["controllers"]["pid"]) == {"envelope", "rms_e<90"}
    assert (out / "radius_0.1" / "summary.json").is_file()
    capsys.readouterr()
    # another curve into the same folder, without --resume: refused before any work
    before = (out / "degradation.json").read_bytes()
    assert main(base + ["--radius", "0.2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "already holds a degradation curve" in err and len(err.strip().splitlines()) == 1
    assert (out / "degradation.json").read_bytes() == before and not (out / "radius_0.2").exists()
    # resumed with other radii (or requirements): refused; with the same ones, the same curve
    for extra in (["--radius", "0.2"], ["--radius", "0.3,0.1"]):
        assert main(base + extra + ["--resume", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "made with other radii" in err and len(err.strip().splitlines()) == 1, err
    argv = ["--radius", "0.1,0.3", "--require", "rms_e<90", "--resume", "--out", str(out)]
    assert main(base + argv) == 0
    capsys.readouterr()
    assert json.loads((out / "degradation.json").read_text()) == doc
    for extra, needle in [
        (["--radius", "0,0.2"], "radii in (0, 1)"),
        (["--radius", "0.2,1.5"], "radii in (0, 1)"),
        (["--radius", "0.2,0.2"], "repeats a radius"),
        (["--radius", "0.2", "--require", "bogus<1"], "--require expects"),
        (["--require", "rms_e<1"], "add --radius"),
        (["--radius", "0.2", "--risk", "1"], "--risk must be in (0, 1)"),
        (["--radius", "0.2", "--vary", "m1=0.5:1.5"], "give --vary a bare name"),
        (["--samples", "10", "--accuracy", "0.1"], "give one of them"),
        (["--accuracy", "2"], "--accuracy must be in (0, 1)"),
        (["--confidence", "1"], "--confidence must be in (0, 1)"),
    ]:
        bad = tmp_path / "bad"
        code = main([a for a in base if a not in ("--samples", "5")] + extra + ["--out", str(bad)])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, (extra, err)
        assert not bad.exists()


def test_accuracy_plans_the_hoeffding_count(capsys):
    from ehaarm._cli._main import build_parser
    from ehaarm._cli._sweep import config_from_args

    args = build_parser().parse_args(
        ["sweep", "--accuracy", "0.05", "--confidence", "0.99", "--out", "x"]
    )
    cfg = config_from_args(args)
    assert cfg.samples == 1061  # 1060 random samples + the paper's case
    assert "1060 random samples" in capsys.readouterr().err
    args = build_parser().parse_args(
        ["sweep", "--accuracy", "0.05", "--confidence", "0.99", "--no-paper-sample", "--out", "x"]
    )
    assert config_from_args(args).samples == 1060


def test_failure_maps_count_violations_per_bin():
    """Binned counts against np.histogram; sample 0 (the paper's case) left out; the 2-D
    map over the two parameters whose bins differ most (here b, where violations live)."""
    from ehaarm._studies._robustness._summary import failure_maps

    rng = np.random.default_rng(3)
    n = 400
    x = rng.uniform(0.5, 1.5, (n, 3))
    r = _res(np.ones(n, bool))
    r["factors"] = x
    r["envelope_held"] = x[:, 1] < 1.2  # violations where b >= 1.2
    r["status"][5] = 2  # a failed run counts as a violation
    vary = sw.VarySpec(names=("m1", "m2", "mu"), lo=(0.5,) * 3, hi=(1.5,) * 3)
    doc = failure_maps({"c": r}, vary, bins=5, confidence=0.9)["controllers"]["c"]
    v = ~((r["status"] == 0) & r["envelope_held"])
    for j, name in enumerate(("m1", "m2", "mu")):
        b = doc["per_parameter"][name]
        edges = np.asarray(b["edges"])
        n_ref, _ = np.histogram(x[1:, j], bins=edges)
        k_ref, _ = np.histogram(x[1:, j][v[1:]], bins=edges)
        assert b["n"] == n_ref.tolist() and b["k"] == k_ref.tolist()
    assert doc["map_2d"]["x"] == "m2" and doc["samples"] == n - 1
    assert sum(map(sum, doc["map_2d"]["k"])) == int(np.sum(v[1:]))
