"""The run specification (ehaarm.RunSpec): one validation for every command. Each refusal
of the command line is the RunSpec's (or the sweep settings') error: the library's names
the field at fault, the command line's names its option (FIELD_FLAGS). Nothing here builds
a rollout: every refusal comes before any work."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import ehaarm as ea
import ehaarm.sweep as sw
from ehaarm._cli._main import FIELD_FLAGS, main
from ehaarm._io import shipped_weights_path
from ehaarm._simulate import MAX_SAVED
from ehaarm._simulate._adaptive import save_grid
from ehaarm._studies._robustness._sensitivity import check_base_samples

SIM = ["simulate", "--controller", "pid"]
W0 = str(shipped_weights_path())
TUNE = ["tune", "--controller", "pid"]
SWEEP = ["sweep", "--controller", "pid", "--samples", "2"]

# (field at fault, the library's RunSpec fields, the command line that asks for the same,
# the option its message names)
CASES = [
    ("scenario", {"scenario": "nope"}, [*SIM, "--scenario", "nope"], "--scenario"),
    ("controller", {"controller": "foo"}, ["simulate", "--scenario", "sim-tbc", "--controller", "foo"], "--controller"),
    ("t1", {"t1": -1.0}, [*SIM, "--scenario", "sim-tbc", "--t1", "-1"], "--t1"),
    ("t1", {"t1": math.inf}, [*TUNE, "--scenario", "sim-tbc", "--t1", "inf"], "--t1"),
    ("umax", {"umax": -3.0}, [*SIM, "--scenario", "sim-tbc", "--umax", "-3"], "--umax"),
    ("umax", {"umax": math.nan}, [*SWEEP, "--umax", "nan"], "--umax"),
    ("sample_period", {"sample_period": -0.1}, [*SIM, "--scenario", "sim-tbc", "--sample-period", "-0.1"], "--sample-period"),
    ("save_dt", {"scenario": "bench-a", "save_dt": 0.007}, [*SIM, "--scenario", "bench-a", "--save-dt", "0.007"], "--save-dt"),
    ("save_dt", {"t1": 1e4, "save_dt": 1e-3}, [*SIM, "--scenario", "sim-tbc", "--t1", "1e4", "--save-dt", "1e-3"], "--save-dt"),
    ("save_dt", {"save_dt": 0.0}, [*SIM, "--scenario", "sim-tbc", "--save-dt", "0"], "--save-dt"),
    ("q0_deg", {"q0_deg": (math.nan, 50.0)}, [*SIM, "--scenario", "sim-tbc", "--q0", "nan,50"], "--q0"),
    ("scales", {"scales": {"m9": 2.0}}, [*SIM, "--scenario", "sim-tbc", "--scale", "m9=2"], "--scale"),
    ("scales", {"scales": {"supply": 2.0}}, [*SIM, "--scenario", "sim-tbc", "--scale", "supply=2"], "--supply-bar"),
    ("scales", {"scales": {"m1": -1.0}}, [*SIM, "--scenario", "sim-tbc", "--scale", "m1=-1"], "--scale"),
    ("w0", {"w0": "/nonexistent/w0.npz"}, [*SIM, "--scenario", "sim-tbc", "--w0", "/nonexistent/w0.npz"], "--w0"),
    ("w0", {"controller": "tbc", "w0": W0}, ["simulate", "--scenario", "sim-tbc", "--controller", "tbc", "--w0", W0], "--w0"),
    ("leak_to", {"controller": "pid", "leak_to": "prior"}, [*SIM, "--scenario", "sim-tbc", "--leak-to", "prior"], "--leak-to"),
    ("supply_bar", {"supply_bar": 0.0}, [*SIM, "--scenario", "sim-tbc", "--supply-bar", "0"], "--supply-bar"),
    ("supply_bar", {"supply_bar": math.inf}, [*SWEEP, "--supply-bar", "inf"], "--supply-bar"),
    ("supply_rise", {"supply_bar": 50.0, "supply_rise": -1.0}, [*SIM, "--scenario", "sim-tbc", "--supply-bar", "50", "--supply-rise", "-1"], "--supply-rise"),
    ("supply_rise", {"supply_rise": 2.0}, [*TUNE, "--scenario", "bench-b", "--supply-rise", "2"], "--supply-rise"),
    ("rod_mm", {"rod_mm": 16.0}, [*SIM, "--scenario", "sim-tbc", "--rod-mm", "16"], "--rod-mm"),
    ("rod_mm", {"supply_bar": 50.0, "rod_mm": 30.0}, [*SWEEP, "--supply-bar", "50", "--rod-mm", "30"], "--rod-mm"),
    ("valve_hz", {"scenario": "bench-a", "valve_hz": -1.0}, [*SIM, "--scenario", "bench-a", "--valve-hz", "-1"], "--valve-hz"),
    ("valve_hz", {"valve_hz": 1e6}, [*SIM, "--scenario", "sim-tbc", "--valve-hz", "1e6"], "--valve-hz"),
    ("valve_hz", {"valve_hz": 100.0, "engine": "fixed", "dt": 0.001}, [*SWEEP, "--scenario", "sim-tbc", "--valve-hz", "100", "--dt", "0.001"], "--valve-hz"),
    ("noise_bar", {"noise_bar": 0.1}, [*SWEEP, "--scenario", "sim-tbc", "--noise-bar", "0.1"], "--noise-bar"),
    ("valve_zeta", {"scenario": "bench-a", "valve_hz": 100.0, "valve_zeta": 0.0}, [*SWEEP, "--scenario", "bench-a", "--valve-hz", "100", "--valve-zeta", "0"], "--valve-zeta"),
    ("valve_zeta", {"scenario": "bench-a", "valve_zeta": 0.5}, [*SIM, "--scenario", "bench-a", "--valve-zeta", "0.5"], "--valve-zeta"),
    ("noise_deg", {"scenario": "bench-a", "noise_deg": -1.0}, [*SIM, "--scenario", "bench-a", "--noise-deg", "-1"], "--noise-deg"),
    ("noise_bar", {"scenario": "bench-a", "noise_bar": math.nan}, [*TUNE, "--scenario", "bench-a", "--noise-bar", "nan"], "--noise-bar"),
    ("encoder_counts", {"scenario": "bench-a", "encoder_counts": 0.5}, [*SIM, "--scenario", "bench-a", "--encoder-counts", "0.5"], "--encoder-counts"),
    ("noise_deg", {"noise_deg": 0.1}, [*SIM, "--scenario", "sim-tbc", "--noise-deg", "0.1"], "--noise-deg"),
    ("sensor_seed", {"sensor_seed": -1}, [*SIM, "--scenario", "sim-tbc", "--sensor-seed", "-1"], "--sensor-seed"),
    ("sensor_seed", {"sensor_seed": 5}, [*TUNE, "--scenario", "sim-tbc", "--sensor-seed", "5"], "--sensor-seed"),
    ("delay", {"delay": -1.0}, [*SIM, "--scenario", "sim-tbc", "--delay", "-1"], "--delay"),
    ("pressure_reading", {"pressure_reading": "difference"}, [*SIM, "--scenario", "sim-tbc", "--pressure-reading", "difference"], "--pressure-reading"),
    ("pressure_reading", {"scenario": "bench-b-real", "pressure_reading": "both"}, [*TUNE, "--scenario", "bench-b-real", "--pressure-reading", "both"], "--pressure-reading"),
    ("delay", {"scenario": "bench-a", "delay": 0.007}, [*SWEEP, "--scenario", "bench-a", "--delay", "0.007"], "--delay"),
    ("delay", {"scenario": "bench-a", "t1": 0.01, "delay": 0.01}, [*SIM, "--scenario", "bench-a", "--t1", "0.01", "--delay", "0.01"], "--delay"),
    # the fixed-step engine cannot resolve a Padé state this fast
    ("delay", {"engine": "fixed", "delay": 1e-4}, [*TUNE, "--scenario", "sim-tbc", "--delay", "1e-4"], "--delay"),
    # the fixed step must divide the hold
    ("dt", {"scenario": "bench-a", "engine": "fixed", "dt": 1 / 300}, [*SWEEP, "--scenario", "bench-a", "--dt", "1/300"], "--dt"),
    ("dt", {"engine": "adaptive", "dt": -1.0}, [*TUNE, "--scenario", "sim-tbc", "--engine", "adaptive", "--fixed-dt", "-1"], "--fixed-dt"),
]  # fmt: skip


def _out(tmp_path, argv):
    return str(tmp_path / {"simulate": "o.npz", "tune": "g.json", "sweep": "sweep"}[argv[0]])


@pytest.mark.parametrize("field,fields,argv,flag", CASES)
def test_each_refusal_names_the_field_and_its_option(tmp_path, capsys, field, fields, argv, flag):
    with pytest.raises(ea.SpecError) as info:
        ea.RunSpec(**fields)
    err = info.value
    assert err.field == field and field in str(err), str(err)
    assert "--" not in str(err), str(err)  # the library names fields, never options
    code = main([*argv, "--out", _out(tmp_path, argv)])
    text = capsys.readouterr().err
    assert code == 2 and len(text.strip().splitlines()) == 1, text
    assert flag in text, text
    assert not any(tmp_path.iterdir())  # before any work


def test_the_command_line_names_each_field_by_an_option_it_has():
    """Every option FIELD_FLAGS names exists on a command (the message would send a user to
    a flag that is not there)."""
    from ehaarm._cli._main import build_parser

    known = set()
    for action in build_parser()._subparsers._group_actions:
        for sub in action.choices.values():
            known |= {o for a in sub._actions for o in a.option_strings}
    flags = {f for f in FIELD_FLAGS.values() if f.startswith("--")}
    assert flags <= known, flags - known


def test_an_initial_state_outside_the_ranges_or_the_envelope(tmp_path, capsys):
    """The start is checked against the run's own plant and controller, before any
    compilation: outside the joint ranges, and (without end stops) outside the envelope."""
    sc = ea.get_scenario("sim-tbc")
    for kw in ({"q0_deg": (10.0, 50.0)}, {"q0_deg": (180.0, 91.9), "end_stops": False}):
        with pytest.raises(ea.SpecError) as info:
            ea.run_scenario(sc, "tbc", **kw)
        assert info.value.field == "q0_deg" and "--" not in str(info.value)
    code = main([*SIM, "--scenario", "sim-tbc", "--q0", "10,50", "--out", str(tmp_path / "o.npz")])
    text = capsys.readouterr().err
    assert code == 2 and "--q0" in text and "--no-end-stops" in text, text


@pytest.mark.parametrize(
    "field,kw",
    [
        ("samples", {"samples": 0}),
        ("chunk", {"chunk": 0}),
        ("seed", {"seed": 2**32}),
        ("controllers", {"controllers": ()}),
        ("controllers", {"controllers": ("pid", "pid")}),
        ("vary", {"vary": sw.VarySpec(("rod_mm",), (12.0,), (20.0,), paper_sample0=False)}),
        ("vary", {"scenario": "sim-tbc", "solver": sw.FastSolver(dt=0.001), "vary": sw.VarySpec(("valve_hz",), (50.0,), (150.0,), paper_sample0=False)}),
        ("delay", {"scenario": "bench-a", "delay": 0.005, "vary": sw.VarySpec(("delay",), (0.0,), (0.01,), paper_sample0=False)}),
        ("t1", {"t1": -1.0}),
        ("delay", {"scenario": "bench-a", "delay": 0.007}),
        ("w0", {"controllers": ("pid", "tbc"), "w0": W0}),
        ("vary", {"vary": sw.VarySpec(("valve_zeta",), (0.5,), (1.0,), paper_sample0=False)}),
    ],
)  # fmt: skip
def test_the_sweep_settings_refuse_with_the_field(field, kw):
    with pytest.raises(ea.SpecError) as info:
        sw.SweepConfig(**{"controllers": ("pid",), "samples": 2, **kw})
    assert info.value.field == field and "--" not in str(info.value), str(info.value)


def test_one_spec_builds_the_plant_every_command_runs():
    """The spec's options reach the plant in SI units and replace only their own part of a
    -real scenario's: rod 0 removes its chambers, a noise replaces its own level only."""
    real = ea.RunSpec(scenario="bench-b-real", rod_mm=0.0, noise_deg=0.05, supply_bar=80.0)
    p = real.plant()
    assert p.hydraulics.rod is None and float(p.hydraulics.supply) == 80e5
    assert float(p.sensors.counts) == 10000.0  # the scenario's encoder stays
    np.testing.assert_allclose(float(p.sensors.noise_q), np.deg2rad(0.05), rtol=1e-15)
    assert float(p.valve.hz) == 100.0 and p.delay == 0.005
    zeta = ea.RunSpec(scenario="bench-b-real", valve_zeta=0.4).plant().valve
    assert float(zeta.hz) == 100.0 and float(zeta.zeta) == 0.4
    # the sweep and the tuner build theirs from the same spec
    cfg = sw.SweepConfig(scenario="bench-b-real", controllers=("pid",), samples=2, rod_mm=0.0)
    assert cfg.spec.plant().hydraulics.rod is None and cfg.nominal_plant().hydraulics.rod is None
    pr = ea.tune.make_problem(ea.RunSpec(scenario="bench-b-real", engine="fixed", t1=0.1))
    assert float(pr.plant.hydraulics.rod) == pytest.approx(0.016) and pr.sample_period == 0.005


def _tune(**kw):
    problem = ea.tune.make_problem(ea.get_scenario("sim-pid"), t1=0.1)
    return ea.tune.tune(ea.PID(), problem, ("kp",), **{"batch": 1, "steps": 0, **kw})


def _gradient(mode, engine="fixed"):
    return ea.tune.gradient_mode(np.zeros(1), mode, engine)


# the library's settings of the tuner and the sweep's statistics: (field, the library call,
# the command line, its option)
STUDY_CASES = [
    ("batch", lambda: _tune(batch=0), [*TUNE, "--scenario", "sim-pid", "--batch", "0"], "--batch"),
    ("steps", lambda: _tune(steps=-1), [*TUNE, "--scenario", "sim-pid", "--steps", "-1"], "--steps"),
    ("method", lambda: _tune(method="sgd"), [*TUNE, "--scenario", "sim-pid", "--method", "sgd"], "--method"),
    ("val_batch", lambda: _tune(val_batch=0), [*TUNE, "--scenario", "sim-pid", "--val-batch", "0"], "--val-batch"),
    ("learning_rate", lambda: _tune(learning_rate=0.0), [*TUNE, "--scenario", "sim-pid", "--lr", "0"], "--lr"),
    ("gradient", lambda: _gradient("sideways"), [*TUNE, "--scenario", "sim-pid", "--method", "adam", "--gradient", "sideways"], "--gradient"),
    ("gradient", lambda: _gradient("forward", "adaptive"), [*TUNE, "--scenario", "sim-pid", "--method", "adam", "--gradient", "forward", "--engine", "adaptive"], "--gradient"),
    ("objective", lambda: ea.tune.parse_objective("cvar:2"), [*TUNE, "--scenario", "sim-pid", "--objective", "cvar:2"], "--objective"),
    ("engine", lambda: ea.check_engine("euler"), [*TUNE, "--scenario", "sim-pid", "--engine", "euler"], "--engine"),
    ("confidence", lambda: sw.check_confidence(1.0), [*SWEEP, "--confidence", "1"], "--confidence"),
    ("accuracy", lambda: sw.hoeffding_samples(2.0, 0.95), ["sweep", "--controller", "pid", "--accuracy", "2"], "--accuracy"),
    ("require", lambda: sw.Requirement("bogus<1"), [*SWEEP, "--radius", "0.2", "--require", "bogus<1"], "--require"),
    ("vary", lambda: sw.parse_vary(["m1=0.5"]), [*SWEEP, "--vary", "m1=0.5"], "--vary"),
    ("vary", lambda: sw.VarySpec(("m9",), (1.0,), (2.0,)), [*SWEEP, "--vary", "m9=1:2"], "--vary"),
    ("radius", lambda: sw.VarySpec(radius=1.5), [*SWEEP, "--radius", "1.5"], "--radius"),
    ("design", lambda: sw.VarySpec(design="lhs"), ["sweep", "--controller", "pid", "--design", "lhs"], "--design"),
    ("design", lambda: check_base_samples(6), ["sweep", "--controller", "pid", "--design", "sobol", "--samples", "6"], "power of 2"),
]  # fmt: skip


@pytest.mark.parametrize("field,call,argv,flag", STUDY_CASES)
def test_each_study_setting_names_its_field_and_its_option(
    tmp_path, capsys, field, call, argv, flag
):
    with pytest.raises(ea.SpecError) as info:
        call()
    assert info.value.field == field and "--" not in str(info.value), str(info.value)
    code = main([*argv, "--out", _out(tmp_path, argv)])
    text = capsys.readouterr().err
    assert code == 2 and len(text.strip().splitlines()) == 1 and flag in text, text
    assert not any(tmp_path.iterdir())


@settings(max_examples=100, deadline=None)
@given(
    n=st.integers(1, MAX_SAVED),
    save_dt=st.floats(1e-4, 1.0) | st.sampled_from([0.001, 0.002, 0.005, 0.01, 0.1, 1 / 3]),
)
def test_every_saved_grid_the_spec_accepts_passes_diffraxs_checks(n, save_dt):
    """diffrax checks SaveAt.ts with host callbacks (increasing, inside [t0, t1]), which
    EQX_ON_ERROR=nan turns into NaNs: on every grid a RunSpec accepts they hold, the ends
    exact, so that no NaN of a run comes from them."""
    t1 = n * save_dt
    try:
        spec = ea.RunSpec(t1=t1, save_dt=save_dt)
    except ea.SpecError:
        assume(False)
    ts = np.asarray(save_grid(spec.horizon, spec.save_dt))
    assert ts.dtype == np.float64 and ts.shape == (round(t1 / save_dt) + 1,)
    assert ts[0] == 0.0 and ts[-1] == spec.horizon
    assert np.all(np.diff(ts) > 0) and ts.min() >= 0.0 and ts.max() <= spec.horizon
