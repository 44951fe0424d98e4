"""Offline RBFNN pretraining: data, normalisation, the jitted optax loop against the closed-form
least-squares optimum, the W(0) file and its refusal of bad files."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from ehaarm import annc
from ehaarm._cli._main import main
from ehaarm._control._rbf import RBFNet
from ehaarm._errors import EhaarmError
from ehaarm._io import FORMAT_VERSIONS, load_weights, save_weights, shipped_weights_path
from ehaarm._model import JOINT_RANGE_DEG
from ehaarm._studies._pretraining._pretrain import (
    TRACE_COUNTS,
    DataConfig,
    collect,
    default_optimiser,
    demand_set,
    input_ranges,
    lstsq_weights,
    make_nets,
    pretrain,
    split,
    train,
)

SMALL = DataConfig(rollouts=4, t1=1.0, save_dt=0.02, seed=0)


@pytest.fixture(scope="module")
def small():
    ds = collect(SMALL)
    (Xt, Ft), (Xv, Fv) = split(ds)
    return ds, Xt, Ft, Xv, Fv


def _numpy_features(X, centres, sigma2, lo, hi):
    """S(X) of (27), re-derived in NumPy."""
    Xn = 2.0 * (X - lo) / (hi - lo) - 1.0
    d2 = ((Xn[:, None, :] - centres[None, :, :]) ** 2).sum(-1)
    return np.exp(-d2 / sigma2[None, :])


# ----------------------------------------------------------------------------- data
def test_demand_set_in_range_and_seeded():
    cfg = DataConfig(rollouts=40, seed=3)
    d = demand_set(cfg)
    lo = np.deg2rad([r[0] for r in JOINT_RANGE_DEG])
    hi = np.deg2rad([r[1] for r in JOINT_RANGE_DEG])
    assert np.all(d["offset"] - d["amplitude"] >= lo - 1e-12)
    assert np.all(d["offset"] + d["amplitude"] <= hi + 1e-12)
    assert np.all((d["q0"] >= lo - 1e-12) & (d["q0"] <= hi + 1e-12))
    f = d["omega"][4:] / math.pi
    assert np.all((f >= 0.3) & (f <= 2.2)) and f.max() - f.min() > 1.0  # several frequencies
    assert np.any(np.abs(d["qdot0"]).sum(1) > 0) and np.any(np.all(d["q0"] == lo, axis=1))
    assert 0 < d["holdout"].sum() < cfg.rollouts and not d["holdout"][:4].any()
    d2 = demand_set(DataConfig(rollouts=40, seed=3))
    d3 = demand_set(DataConfig(rollouts=40, seed=4))
    assert np.array_equal(d["omega"], d2["omega"]) and not np.array_equal(d["omega"], d3["omega"])


def test_collected_data(small):
    ds, Xt, Ft, Xv, Fv = small
    assert ds.X.shape == (4, 51, 8) and ds.F.shape == (4, 51, 2)
    assert np.all(np.asarray(ds.status) == 0)
    assert len(Xv) == 51 and len(Xt) == 3 * 51  # one whole rollout held out
    # alpha1dot is the exact time derivative of alpha1 along the trajectory: compare with a
    # central difference on a fine grid (independent of the jvp)
    fine = collect(DataConfig(rollouts=2, t1=1.0, save_dt=0.001))
    X = np.asarray(fine.X[0])
    fd = (X[2:, 4:6] - X[:-2, 4:6]) / 0.002
    # an impact on an end stop changes qdot within about a millisecond, faster than the
    # difference resolves: compare where both joints are clear of their stops
    lo = np.deg2rad([r[0] for r in JOINT_RANGE_DEG])
    hi = np.deg2rad([r[1] for r in JOINT_RANGE_DEG])
    q = X[1:-1, 0:2]
    clear = np.all((q > lo + np.deg2rad(1.0)) & (q < hi - np.deg2rad(1.0)), axis=1)
    clear[:50] = False
    assert clear.sum() > 500
    np.testing.assert_allclose(X[1:-1, 6:8][clear], fd[clear], rtol=0.02, atol=0.05)


def test_input_ranges_cover_data(small):
    _, Xt, _, _, _ = small
    lo, hi = input_ranges(Xt, margin=0.1)
    net = make_nets((5, 4), lo, hi)[0]
    Xn = np.asarray(jax.vmap(net.normalise)(jnp.asarray(Xt)))
    assert Xn.min() >= -1.0 and Xn.max() <= 1.0
    np.testing.assert_allclose(Xn.min(0), -1 + 0.2 / 1.2, atol=1e-9)  # margin 0.1 of the range


# ----------------------------------------------------------------------------- training
def test_adam_reaches_least_squares_optimum(small):
    _, Xt, Ft, _, _ = small
    lo, hi = input_ranges(Xt)
    nets = make_nets((10, 8), lo, hi, seed=0)
    for j in range(2):
        net = nets[j]
        y = Ft[:, j] / Ft[:, j].std()
        # the optimum, independently: NumPy features and scipy's lstsq
        A = _numpy_features(Xt, np.asarray(net.centres), np.asarray(net.sigma2), lo, hi)
        w_opt = scipy.linalg.lstsq(A, y)[0]
        loss_opt = np.mean((A @ w_opt - y) ** 2)
        _, loss_ls = lstsq_weights(net, Xt, y)
        assert loss_ls == pytest.approx(loss_opt, rel=1e-8)
        res = train(net, Xt, y, steps=4000, optimiser=default_optimiser(4000, 0.2), eval_every=1000)
        assert loss_opt * (1 - 1e-9) <= res.train_loss <= 1.01 * loss_opt, (
            j,
            res.train_loss,
            loss_opt,
        )
        assert np.mean((A @ res.weights - y) ** 2) == pytest.approx(res.train_loss, rel=1e-8)


def test_training_step_compiles_once(small):
    _, Xt, Ft, _, _ = small
    lo, hi = input_ranges(Xt)
    net = make_nets((7, 7), lo, hi, seed=5)[0]  # a node count no other test uses: a fresh trace
    for centres in (False, True):
        before = dict(TRACE_COUNTS)
        res = train(
            net,
            Xt,
            Ft[:, 0],
            X_val=Xt[:20],
            y_val=Ft[:20, 0],
            steps=25,
            train_centres=centres,
            eval_every=5,
        )
        assert TRACE_COUNTS["step"] - before["step"] == 1
        assert TRACE_COUNTS["eval"] - before["eval"] <= 2  # train set and held-out set shapes
        assert res.history[0] > res.train_loss
    # train-centres changes the centres and widths; weights-only keeps them
    res = train(net, Xt, Ft[:, 0], steps=5, train_centres=True)
    assert not np.allclose(res.net.centres, net.centres)
    res = train(net, Xt, Ft[:, 0], steps=5)
    assert np.array_equal(res.net.centres, net.centres)


# ----------------------------------------------------------------------------- CLI and files
def test_pretrain_cli_small_roundtrip(small, tmp_path):
    _, Xt, _, _, _ = small
    out, png = tmp_path / "w.npz", tmp_path / "w.png"
    rc = main(
        [
            "pretrain",
            "--nodes",
            "6,5",
            "--steps",
            "30",
            "--rollouts",
            "4",
            "--horizon",
            "1",
            "--quiet",
            "--out",
            str(out),
            "--plot",
            str(png),
        ]
    )
    assert rc == 0 and png.stat().st_size > 1000
    (n1, n2), (w1, w2), meta = load_weights(out, nodes=(6, 5))
    assert meta["schema_version"] == FORMAT_VERSIONS["weights"] and meta["package_version"]
    assert meta["command"].startswith("ehaarm pretrain") and "--nodes 6,5" in meta["command"]
    assert meta["provenance"]["rollouts"] == 4 and meta["provenance"]["holdout"]["count"] == 1
    assert len(meta["mse"]["val_raw_Nm2"]) == 2
    ctrl = annc(n1, n2, w1, w2)
    X = jnp.asarray(Xt[17])
    f = ctrl.model.estimate(X[0:2], X[2:4], X[4:6], X[6:8], ctrl.model.init_state(X[0:2], X[2:4]))
    assert np.all(np.isfinite(np.asarray(f)))
    ref = [
        (
            _numpy_features(
                Xt[17:18],
                np.asarray(n.centres),
                np.asarray(n.sigma2),
                np.asarray(n.in_lo),
                np.asarray(n.in_hi),
            )
            @ np.asarray(w)
        )[0]
        for n, w in ((n1, w1), (n2, w2))
    ]
    np.testing.assert_allclose(np.asarray(f), ref, rtol=1e-10)


def test_the_command_writes_what_the_library_computes(tmp_path):
    """``ehaarm pretrain`` is a thin layer over :func:`pretrain`: the weights file holds the
    library's networks and weights bitwise, and its MSE and provenance records."""
    out = tmp_path / "w.npz"
    argv = ["pretrain", "--nodes", "6,5", "--steps", "30", "--rollouts", "4", "--horizon", "1"]
    assert main([*argv, "--quiet", "--out", str(out)]) == 0
    res = pretrain((6, 5), steps=30, data=DataConfig(rollouts=4, t1=1.0))
    nets, weights, meta = load_weights(out, nodes=(6, 5))
    for ours, lib, w_ours, w_lib in zip(nets, res.nets, weights, res.weights):
        np.testing.assert_array_equal(w_ours, w_lib)
        for field in ("centres", "sigma2", "in_lo", "in_hi"):
            np.testing.assert_array_equal(getattr(ours, field), getattr(lib, field))
    for key in ("mse", "provenance", "lstsq_weights_only"):
        assert json.dumps(meta[key], sort_keys=True) == json.dumps(
            json.loads(json.dumps(res.meta[key], default=float)), sort_keys=True
        ), key


def test_shipped_weights_load():
    (n1, n2), (w1, w2), meta = load_weights(shipped_weights_path(), nodes=(68, 57))
    assert n1.nodes == 68 and n2.nodes == 57
    assert meta["command"].startswith("ehaarm pretrain")
    assert np.all(np.isfinite(w1)) and np.all(np.isfinite(w2))
    for n in (n1, n2):
        if meta["training"]["train_centres"]:
            # trained from the Halton / sigma^2 = 1 start: widths stay positive and finite
            assert np.all(np.asarray(n.sigma2) > 0) and np.all(np.isfinite(np.asarray(n.centres)))
        else:
            assert np.all(np.asarray(n.sigma2) == 1.0) and np.all(
                np.abs(np.asarray(n.centres)) <= 1.0
            )
    assert len(meta["mse"]["val_norm"]) == 2


@pytest.mark.parametrize(
    "argv_tail,needle",
    [
        (["--nodes", "68"], "--nodes"),
        (["--nodes", "0,5"], "--nodes"),
        (["--nodes", "a,b"], "--nodes"),
        (["--steps", "0"], "--steps"),
        (["--steps", "-4"], "--steps"),
        (["--rollouts", "1"], "--rollouts"),
        (["--horizon", "0.001"], "--horizon >= 0.01"),
        (["--horizon", "nan"], "--horizon"),
    ],
)
def test_pretrain_cli_rejects_bad_input(argv_tail, needle, tmp_path, capsys):
    rc = main(["pretrain", "--out", str(tmp_path / "w.npz"), *argv_tail])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ehaarm pretrain: error:") and "\n" not in err
    assert needle in err, err


def _good_arrays():
    rng = np.random.default_rng(0)
    nets = tuple(
        RBFNet(
            centres=rng.uniform(-1, 1, (k, 8)),
            sigma2=np.ones(k),
            in_lo=-np.ones(8),
            in_hi=np.ones(8),
        )
        for k in (4, 3)
    )
    ws = (rng.normal(size=4), rng.normal(size=3))
    return nets, ws


def _bad_file(tmp_path, kind):
    nets, ws = _good_arrays()
    path = tmp_path / f"{kind}.npz"
    save_weights(path, nets, ws, {"kind": "test"})
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    if kind == "schema":
        meta["schema_version"] = FORMAT_VERSIONS["weights"] + 1
    elif kind == "centre_dim":
        arrays["centres_1"] = arrays["centres_1"][:, :7]
    elif kind == "missing":
        del arrays["sigma2_2"]
    elif kind == "nonfinite":
        arrays["weights_1"][2] = np.nan
    elif kind == "inf_range":
        arrays["in_hi_2"][0] = np.inf
    np.savez(path, **arrays, meta=np.asarray(json.dumps(meta)))
    return path


@pytest.mark.parametrize(
    "kind,words",
    [
        ("schema", "schema_version"),
        ("centre_dim", "centres_1"),
        ("missing", "sigma2_2"),
        ("nonfinite", "weights_1"),
        ("inf_range", "in_hi_2"),
    ],
)
def test_load_weights_refuses_bad_files(tmp_path, kind, words):
    path = _bad_file(tmp_path, kind)
    with pytest.raises(EhaarmError) as info:
        load_weights(path)
    msg = str(info.value)
    assert words in msg and "\n" not in msg


@pytest.mark.parametrize(
    "edit,words",
    [
        (lambda ws: ws[0].__setitem__(1, 2e9), "weights_1 reach 2e+09 N m"),
        (lambda ws: ws[1].__setitem__(0, np.inf), "weights_2 has non-finite"),
    ],
)
def test_a_w0_that_no_reader_takes_is_not_written(tmp_path, edit, words):
    """A training that diverged: its weights are refused where they would be written, with
    the reader's own check, and no file is made."""
    nets, ws = _good_arrays()
    edit(ws)
    with pytest.raises(EhaarmError, match="nothing was written") as info:
        save_weights(tmp_path / "w.npz", nets, ws, {})
    assert words in str(info.value) and not (tmp_path / "w.npz").exists()


def test_pretrain_refuses_to_write_a_diverged_w0(tmp_path, capsys):
    out = tmp_path / "w.npz"
    # (the settings of the round trip above, so that its data's programs serve here too)
    argv = ["pretrain", "--quiet", "--rollouts", "4", "--horizon", "1", "--steps", "30"]
    assert main([*argv, "--lr", "1e9", "--nodes", "6,5", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "nothing was written" in err[-1] and "learning rate" in err[-1], err
    assert not out.exists()
    # a rate whose training MSE is not finite: refused by the training, naming the flag
    assert main([*argv, "--lr", "1e308", "--nodes", "6,5", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "diverged" in err[-1] and "lower --lr" in err[-1], err
    assert not out.exists()


def test_another_kind_of_file_given_as_w0_is_named(tmp_path):
    """A trajectory (or a sweep's chunk) given where W(0) belongs: the message says what the
    file is, not that it needs regenerating."""
    from ehaarm._io import save_npz

    z = np.zeros((3, 2))
    save_npz(tmp_path / "t.npz", {"t": z[:, 0], "q": z, "qdot": z, "p_L": z}, {}, "trajectory")
    with pytest.raises(EhaarmError, match="is a trajectory file .*, not a weights file"):
        load_weights(tmp_path / "t.npz")
    chunk = {"index": np.arange(3), "factors": z, "status": np.zeros(3), "t_stop": np.ones(3)}
    save_npz(tmp_path / "c.npz", chunk, {}, "sweep chunk")
    with pytest.raises(EhaarmError, match="is a sweep file .*, not a weights file"):
        load_weights(tmp_path / "c.npz")


def test_load_weights_refuses_wrong_node_count(tmp_path):
    nets, ws = _good_arrays()
    save_weights(tmp_path / "w.npz", nets, ws, {})
    load_weights(tmp_path / "w.npz", nodes=(4, 3))
    with pytest.raises(EhaarmError, match="network 1 has 4 nodes, expected 68"):
        load_weights(tmp_path / "w.npz", nodes=(68, 57))


@pytest.mark.parametrize("kind", ["schema", "centre_dim", "missing", "nonfinite"])
def test_simulate_cli_refuses_bad_w0(tmp_path, kind, capsys):
    path = _bad_file(tmp_path, kind)
    rc = main(
        [
            "simulate",
            "--scenario",
            "sim-tbc",
            "--controller",
            "annc",
            "--w0",
            str(path),
            "--t1",
            "0.1",
            "--out",
            str(tmp_path / "tr.npz"),
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ehaarm simulate: error:") and "\n" not in err
    assert not (tmp_path / "tr.npz").exists()


def test_incremental_design_grows_until_the_goal():
    """The newrb-like design: the training MSE never rises as nodes are added (nested least
    squares), a target made of three of the samples' own Gaussians is found exactly with
    three nodes, and a goal out of reach stops at max_nodes."""
    from ehaarm._studies._pretraining._pretrain import incremental_design

    rng = np.random.default_rng(5)
    X = rng.uniform(-1, 1, (400, 8))
    g = lambda c: np.exp(-np.sum((X - X[c]) ** 2, axis=1))  # noqa: E731
    y = 3.0 * g(10) - 2.0 * g(200) + 1.5 * g(333)
    centres, w, curve = incremental_design(X, y, goal=1e-20, max_nodes=12, candidates=400)
    assert np.all(np.diff(curve) <= 1e-12)
    # the three generating samples are found, and the fit is exact
    assert len(curve) == 3 and curve[-1] < 1e-20
    assert {int(np.flatnonzero((X == c).all(1))[0]) for c in centres} == {10, 200, 333}
    # with noise the goal is out of reach: it stops at max_nodes
    noisy = y + 0.1 * rng.normal(size=y.shape)
    _, _, capped = incremental_design(X, noisy, goal=1e-20, max_nodes=12, candidates=400)
    assert len(capped) == 12 and np.all(np.diff(capped) <= 1e-12)
    # the weights reproduce the fit: S w against the target
    S = np.stack([np.exp(-np.sum((X - c) ** 2, axis=1)) for c in centres], 1)
    np.testing.assert_allclose(np.mean((S @ w - y) ** 2), curve[-1], rtol=1e-9, atol=1e-15)
