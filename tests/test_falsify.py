"""Falsification (ehaarm.falsify, ehaarm falsify): the four methods on a synthetic objective
with a known minimum in a box (the box respected, a seed reproducing its search), the
soft-min margin's gradient through the fast loop against central differences, the worst
plant of a real search replayed on the adaptive engine, and the bad input."""

import json

import numpy as np
import pytest

import ehaarm as ea
import ehaarm.sweep as sw
from ehaarm._cli._main import main
from ehaarm._studies._robustness import _falsify as fz

TARGET = np.array([1.3, 0.7, 1.6])  # the synthetic minimum, inside the box
BOX = sw.VarySpec(names=("m1", "m2", "mu"), lo=(0.5, 0.5, 0.5), hi=(2.0, 1.0, 2.0),
                  paper_sample0=False)  # fmt: skip


def _cfg(**kw):
    return sw.SweepConfig(scenario="sim-uncertain", controllers=("tbc",), samples=2, vary=BOX, **kw)


class Synthetic:
    """margin(x) = floor + |(x - TARGET) / width|^2 (a bowl with its minimum floor at
    TARGET), with its exact gradient; every point asked for is kept."""

    def __init__(self, floor):
        self.floor, self.seen = floor, []
        self.width = np.asarray(BOX.hi) - np.asarray(BOX.lo)

    def margin(self, x):
        return self.floor + np.sum(((x - TARGET) / self.width) ** 2, axis=1)

    def forward(self, x, idx):
        self.seen.append(np.array(x))
        m = self.margin(x)
        status = np.where(m > 0, 0, int(ea.ENVELOPE))
        return m, status, np.where(m > 0, 20.0, 10.0)

    def grad(self, x, idx):
        self.seen.append(np.array(x))
        m = self.margin(x)
        g = 2 * (x - TARGET) / self.width**2
        return m, (m, np.zeros(len(x), int), np.full(len(x), 20.0)), g


def _search(method, obj, budget=512, until="budget", population=16, seed=0):
    cfg = _cfg(seed=seed)
    track = fz._Tracker(budget, cfg.horizon)
    if method == "random":
        fz._random(cfg, track, obj.forward, population, until)
    elif method == "cmaes":
        fz._cmaes(cfg, track, obj.forward, population, until)
    elif method == "corners":
        fz._corners(cfg, track, obj.forward, population, until)
    else:
        fz._gradient(cfg, track, obj.forward, obj.grad, population, until, lambda m: None)
    return track


@pytest.mark.parametrize("method", ["cmaes", "gradient"])
def test_the_search_finds_a_known_minimum_inside_the_box(method):
    obj = Synthetic(floor=0.05)
    track = _search(method, obj)
    best = track.best[1]
    np.testing.assert_allclose(best, TARGET, atol=0.03 * obj.width.max())
    assert track.best[0] == pytest.approx(0.05, abs=2e-3)
    assert track.first is None and track.rollouts <= 512
    seen = np.concatenate(obj.seen)
    assert np.all(seen >= np.asarray(BOX.lo)) and np.all(seen <= np.asarray(BOX.hi))


def test_random_search_is_the_sweeps_samples_and_its_best():
    obj = Synthetic(floor=0.05)
    track = _search("random", obj, budget=64)
    x = sw.sample_factors(BOX, 0, np.arange(64))
    np.testing.assert_array_equal(np.concatenate(obj.seen), x)
    assert track.best[0] == pytest.approx(obj.margin(x).min())


def test_corners_visit_each_corner_once_then_the_sweeps_samples():
    """With 3 parameters: the 8 corners of the box, each once, in an order of the seed's,
    then the sweep's samples 0, 1, ... of the seed; a minimum at a corner is found among the
    first 8, where the bowl's best corner is the one nearest TARGET."""
    obj = Synthetic(floor=0.05)
    track = _search("corners", obj, budget=24, population=5)
    assert track.rollouts == 24
    seen = np.concatenate(obj.seen)
    lo, hi = np.asarray(BOX.lo), np.asarray(BOX.hi)
    corners = seen[:8]
    assert np.all((corners == lo) | (corners == hi))
    assert len({tuple(c) for c in corners}) == 8
    np.testing.assert_array_equal(seen[8:], sw.sample_factors(BOX, 0, np.arange(16)))
    nearest = np.where(np.abs(TARGET - lo) < np.abs(TARGET - hi), lo, hi)
    assert obj.margin(nearest[None])[0] == pytest.approx(obj.margin(corners).min())
    other = Synthetic(floor=0.05)
    _search("corners", other, budget=8, population=8, seed=1)
    assert not np.array_equal(np.concatenate(other.seen), corners)


def test_a_violation_stops_the_search_and_is_counted_in_order():
    """margin <= 0 within 0.05 of the box's width around TARGET: CMA-ES reaches it, and the
    count is the violating row's place in the order evaluated."""
    obj = Synthetic(floor=-0.0025)
    track = _search("cmaes", obj, until="violation")
    assert track.first is not None and track.first <= track.rollouts <= 512
    rows = np.concatenate(obj.seen)
    assert obj.margin(rows[track.first - 1 : track.first])[0] <= 0
    assert np.all(obj.margin(rows[: track.first - 1]) > 0)


@pytest.mark.parametrize("method", ["cmaes", "corners", "gradient", "random"])
def test_a_seed_reproduces_its_search_and_another_seed_does_not(method):
    runs = [_search(method, Synthetic(0.05), budget=64, seed=s).history for s in (3, 3, 4)]
    assert runs[0] == runs[1] and runs[0] != runs[2]


def test_the_soft_min_gradient_against_central_differences():
    """d softmin(margin) / d factors through the fast loop (float64, reverse mode) against
    central differences of the same program, sim-uncertain's TBC over 1 s, at two plants."""
    cfg = _cfg(t1=1.0)
    grad = fz.soft_margin_gradient(cfg, "tbc", 2)
    x = np.array([[1.2, 0.8, 1.1], [0.7, 0.6, 1.8]])
    idx = np.arange(2)
    val, (hard, status, _), g = grad(x, idx)
    assert np.all(status == 0) and np.all(hard > val)  # (a soft minimum lies below the min)
    h = 1e-5
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        fd = (grad(x + e, idx)[0] - grad(x - e, idx)[0]) / (2 * h)
        np.testing.assert_allclose(g[:, j], fd, rtol=2e-4, atol=1e-7)


def test_a_real_search_and_its_worst_plant_replayed_on_the_adaptive_engine(tmp_path, capsys):
    """sim-uncertain's ANNC over 5 s (the Monte Carlo sweep's violations come at 2-4 s):
    CMA-ES and random search from the command line, the JSON result, and the worst plant's
    margin on the adaptive engine within 1e-3 of the fast loop's."""
    out = tmp_path / "fal"
    rc = main(["falsify", "--controller", "annc", "--t1", "5", "--budget", "32", "--population",
               "16", "--method", "cmaes,random", "--until", "budget", "--out", str(out)])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((out / "falsify.json").read_text())
    assert set(doc["methods"]) == {"cmaes", "random"} and (out / "falsify.png").is_file()
    for r in doc["methods"].values():
        assert r["rollouts"] == 32 and r["forward_equivalent"] == 32.0
        w = r["worst"]["factors"]
        assert all(lo <= w[n] <= hi for n, lo, hi in zip(r["names"], r["lo"], r["hi"]))
    worst = doc["worst"]
    assert worst["score"] == min(r["worst"]["score"] for r in doc["methods"].values())
    rep, rec = sw.replay_worst(out / "falsify.json")
    assert rec == worst
    assert abs(float(rep.metrics["min_margin"]) - worst["margin"]) < 1e-3
    np.testing.assert_allclose(list(rep.factors.values()), list(worst["factors"].values()))
    again = tmp_path / "w.npz"
    assert main(["simulate", "--from-falsify", str(out / "falsify.json"), "--out", str(again)]) == 0
    assert again.is_file()


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--box", "m1=1.5:0.5"], "LO must be below HI"),
        (["--box", "m9=0.5:1.5"], "m9"),
        (["--box", "m1=0.5:inf"], "finite"),
        (["--box", "m1=nan:1"], "finite"),
        (["--box", "m1"], "NAME=LO:HI"),
        (["--budget", "8", "--population", "16"], "below the population"),
        (["--budget", "0"], "--budget"),
        (["--population", "1"], "--population"),
        (["--population", "100000", "--budget", "100000"], "a batch runs at once"),
        (["--method", "annealing"], "--method"),
        (["--method", "cmaes,cmaes"], "once"),
        (["--until", "forever"], "--until"),
        (["--controller", "lqr"], "--controller"),
        (["--box", "encoder_counts=1000:2000", "--method", "gradient", "--scenario", "bench-b"],
         "nothing to move"),
    ],
)  # fmt: skip
def test_bad_searches_exit_2_with_one_line_before_any_work(extra, needle, tmp_path, capsys):
    args = ["falsify", "--controller", "tbc", "--out", str(tmp_path / "f")]
    rc = main(args + extra)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "f").exists()


@pytest.mark.parametrize(
    "edit,needle",
    [
        (lambda d: d["methods"].__setitem__("random", 5), "is not readable"),
        (lambda d: d["worst"].__setitem__("index", -5), "sample index -5"),
        (lambda d: d["worst"].__setitem__("index", 2**70), "which no search gives"),
        (lambda d: d["worst"].__setitem__("index", True), "sample index True"),
        (
            lambda d: d["worst"]["factors"].__setitem__("m1", 3.0),
            "m1 = 3, outside the searched box",
        ),
        (lambda d: d["worst"]["factors"].__setitem__("m1", -1.0), "outside the searched box"),
    ],
)
def test_an_edited_falsification_result_is_refused_before_any_work(edit, needle, tmp_path, capsys):
    """A falsify.json whose worst plant no search can have written (a record of the wrong
    type, an index outside the search's, factors outside its box) is refused in one line."""
    from ehaarm._studies._robustness._falsify import box_of

    cfg = box_of(sw.SweepConfig(controllers=("tbc",), samples=8, t1=0.5))
    worst = {"factors": dict.fromkeys(cfg.vary.names, 1.0), "index": 3, "score": 0.1}
    doc = {"command": "ehaarm falsify", "sweep": cfg.to_dict(), "worst": worst,
           "methods": {"random": {"worst": dict(worst)}}}  # fmt: skip
    edit(doc)
    (tmp_path / "f.json").write_text(json.dumps(doc))
    method = ["--method", "random"] if not isinstance(doc["methods"]["random"], dict) else []
    argv = ["simulate", "--from-falsify", str(tmp_path / "f.json"), *method]
    assert main([*argv, "--out", str(tmp_path / "w.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "w.npz").exists()


def test_a_replay_of_something_else_is_refused(tmp_path, capsys):
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"command": "ehaarm sweep"}))
    rc = main(["simulate", "--from-falsify", str(bad), "--out", str(tmp_path / "w.npz")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "not a falsification result" in err and len(err.splitlines()) == 1
