"""`ehaarm simulate`: bad input exits 2 with one line naming the problem and writes nothing;
a good run writes the documented trajectory file."""

import json

import numpy as np
import pytest

from ehaarm._cli._main import main
from ehaarm._io import FORMAT_VERSIONS, TRAJECTORY_KEYS, load_trajectory

BASE = ["simulate", "--scenario", "sim-tbc", "--controller", "tbc", "--t1", "0.2"]


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--scenario", "nope"], "unknown scenario"),
        (["--controller", "lqr"], "unknown controller"),
        (["--scale", "m9=1.5"], "unknown plant parameter"),
        (["--scale", "m1=abc"], "--scale m1 expects a number"),
        (["--scale", "m1"], "NAME=FACTOR"),
        (["--scale", "m1=-1"], "must be > 0 (m1 must stay positive), got -1"),
        (["--scale", "mf=-1"], "must be >= 0 (mf must stay >= 0), got -1"),
        (["--scale", "m1=nan"], "finite"),
        (["--scale", "m1=inf"], "finite"),
        (["--scale", "L1=0"], "must stay positive"),
        (["--umax", "-5"], "umax"),
        (["--umax", "lots"], "umax"),
        (["--q0", "170,47.85", "--no-end-stops"], "outside the PPC envelope"),
        (["--q0", "0,0"], "outside its range 29.84..115.76 deg"),
        (["--q0", "50,140"], "joint 2 angle 140 deg is outside its range"),
        (["--q0", "1,2,3"], "two numbers"),
        (["--w0", "/nonexistent/w0.npz"], "does not exist"),
        (["--t1", "-1"], "t1"),
        (["--sample-period", "-0.1"], "sample-period"),
        (["--gains", "/nonexistent/g.json"], "does not exist"),
    ],
)
def test_bad_input_exits_2(tmp_path, capsys, extra, needle):
    out = tmp_path / "run.npz"
    args = list(BASE)
    for i in range(0, len(extra)):
        if extra[i].startswith("--") and extra[i] in args:
            j = args.index(extra[i])
            del args[j : j + 2]
    code = main(args + extra + ["--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert needle in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    assert not out.exists()


def test_malformed_w0_file(tmp_path, capsys):
    bad = tmp_path / "w0.npz"
    bad.write_bytes(b"not a zip")
    out = tmp_path / "r.npz"
    code = main(
        [
            "simulate",
            "--scenario",
            "sim-tbc",
            "--controller",
            "annc",
            "--t1",
            "0.2",
            "--w0",
            str(bad),
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "not an .npz archive" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_missing_required_option_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--scenario", "sim-tbc"])
    assert exc.value.code == 2


def test_good_run_writes_spec_file(tmp_path, capsys):
    out = tmp_path / "run.npz"
    png = tmp_path / "run.png"
    code = main(
        [
            "simulate",
            "--scenario",
            "sim-uncertain",
            "--controller",
            "annc",
            "--t1",
            "0.5",
            "--umax",
            "inf",
            "--scale",
            "mf=1.2",
            "--out",
            str(out),
            "--plot",
            str(png),
        ]
    )
    text = capsys.readouterr().out
    assert code == 0
    assert "steady max |e|" in text and "PPC envelope held" in text and "solver steps" in text
    arrays, meta = load_trajectory(out)
    assert set(arrays) == set(TRAJECTORY_KEYS) | {"F_hat", "F_true", "W1", "W2"}
    n = arrays["t"].shape[0]
    assert arrays["W1"].shape == (n, 68) and arrays["W2"].shape == (n, 57)
    np.testing.assert_allclose(np.diff(arrays["t"]), 0.01, rtol=1e-9)
    for key in (
        "schema_version",
        "package_version",
        "scenario",
        "controller",
        "plant",
        "controller_params",
        "solver",
        "seed",
    ):
        assert key in meta
    assert meta["schema_version"] == FORMAT_VERSIONS["trajectory"]
    # the scale applies to the simulated plant only: mf 1.5 (scenario) x 1.2 (extra)
    assert meta["plant"]["mf"] == pytest.approx(1.068 * 1.5 * 1.2)
    assert png.exists() and png.stat().st_size > 10_000
    assert (tmp_path / "run_estimates.png").exists()
    json.dumps(meta)


def test_stopped_run_is_labelled(tmp_path, capsys):
    out = tmp_path / "run.npz"
    code = main(
        [
            "simulate",
            "--scenario",
            "bench-a",
            "--controller",
            "tbc",
            "--gains",
            "paper",
            "--umax",
            "inf",
            "--t1",
            "0.3",  # (the horizon of test_sensors_delay's bench-b TBC run: its program)
            "--out",
            str(out),
        ]
    )
    text = capsys.readouterr().out
    assert code == 0
    arrays, meta = load_trajectory(out)
    assert meta["status"] != "ok" and "discarded" in text
    assert arrays["t"][-1] <= meta["t_stop_s"] + 1e-12


def test_bench_defaults_to_shipped_bench_gains(tmp_path, capsys):
    out = tmp_path / "b.npz"
    # (bench-a's TBC over 0.3 s: the program of test_stopped_run_is_labelled, gains are data)
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "bench-a",
                "--controller",
                "tbc",
                "--t1",
                "0.3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    _, meta = load_trajectory(out)
    from ehaarm._control._gains import bench_gains_path

    shipped = json.loads(bench_gains_path("tbc").read_text())["gains"]["C3"]
    np.testing.assert_allclose(meta["controller_params"]["gains"]["C3"], shipped, rtol=1e-12)
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "bench-a",
                "--controller",
                "tbc",
                "--t1",
                "0.3",
                "--gains",
                "paper",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    _, meta = load_trajectory(out)
    assert meta["controller_params"]["gains"]["C3"] == [2000.0, 2000.0]
    # a file that also holds another controller's gains: those are named as not used
    mixed = tmp_path / "mixed.json"
    mixed.write_text(json.dumps({"gains": {"C3": [40.0, 100.0], "Gamma": 5.0, "kp": 1.0}}))
    capsys.readouterr()
    argv = ["simulate", "--scenario", "bench-a", "--controller", "tbc", "--t1", "0.3"]
    assert main([*argv, "--gains", str(mixed), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"note: Gamma, kp in {mixed} are not gains of the tbc" in err, err
    assert load_trajectory(out)[1]["controller_params"]["gains"]["C3"] == [40.0, 100.0]


def test_output_folder_refused(tmp_path, capsys):
    (tmp_path / "d.npz").mkdir()
    assert main(BASE + ["--out", str(tmp_path / "d.npz")]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_the_command_writes_what_the_library_computes(tmp_path, capsys):
    """``ehaarm simulate`` is a thin layer over :func:`ehaarm.run_scenario`: its trajectory
    file holds the library run's arrays bitwise, its metadata and summary (timings aside), and
    it prints the run's summary (the same program as the test above: no new compilation)."""
    import math

    import ehaarm as ea
    from ehaarm._io import json_default
    from ehaarm._simulate import format_run_summary, summary_dict, trajectory_arrays

    out = tmp_path / "run.npz"
    argv = ["simulate", "--scenario", "sim-uncertain", "--controller", "annc", "--t1", "0.5"]
    assert main([*argv, "--umax", "inf", "--scale", "mf=1.2", "--out", str(out)]) == 0
    arrays, meta = load_trajectory(out)
    res = ea.run_scenario(
        ea.get_scenario("sim-uncertain"), "annc", t1=0.5, umax=math.inf, scales={"mf": 1.2}
    )
    lib = trajectory_arrays(res)
    assert arrays.keys() == lib.keys()
    for k in lib:
        np.testing.assert_array_equal(arrays[k], np.asarray(lib[k]), err_msg=k)

    def text(d, drop=("wall_s", "compile_s")):  # as JSON text: NaN equals NaN
        kept = {k: v for k, v in d.items() if k not in drop}
        return json.dumps(kept, sort_keys=True, default=json_default)

    assert text(meta["summary"]) == text(summary_dict(res))
    assert text(meta, ("summary", "package_version", "schema_version")) == text(res.meta)
    assert format_run_summary(res).splitlines()[0] in capsys.readouterr().out
