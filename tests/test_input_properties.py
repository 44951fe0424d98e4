"""A property-based test of the input layer (Hypothesis): random strings for every numeric
option of ``simulate``, ``sweep``, ``tune`` and ``pretrain`` and random bytes for their input
files. The invariant: exit code 0 or 2, never a traceback, and no output file on exit 2.
The work itself is replaced by a sentinel where it would start (the compiled rollout, the
sweep's first block, the tuner, the pretraining), so a run whose input was accepted costs
nothing: the test covers every check before any work."""

import argparse
import string
import types

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ehaarm._cli import _pretrain as cli_pretrain
from ehaarm._cli._main import build_parser, main
from ehaarm._simulate import _run
from ehaarm._studies._robustness import _store
from ehaarm._studies._tuning import _study


class _Accepted(Exception):
    """Raised where the work would start: every input check has passed."""


@pytest.fixture(autouse=True)
def _no_work(monkeypatch):
    def accepted(*args, **kw):
        raise _Accepted

    monkeypatch.setattr(_run, "_run_jit", types.SimpleNamespace(compiled=accepted))
    monkeypatch.setattr(_store, "make_runner", accepted)
    monkeypatch.setattr(_study, "tune", accepted)  # where tune_study looks it up
    monkeypatch.setattr(cli_pretrain, "pretrain", accepted)  # where the command looks it up


# the options of each command that take a number (or numbers) as text
TEXT_NUMERIC = {
    "simulate": ["--umax", "--q0", "--sample-period", "--scale"],
    "sweep": [
        "--samples",
        "--seed",
        "--umax",
        "--t1",
        "--chunk",
        "--block",
        "--cpu-devices",
        "--cpu-workers",
        "--dt",
        "--num-processes",
        "--process-id",
        "--wait",
        "--vary",
    ],
    "tune": ["--umax", "--sample-period", "--set", "--range", "--cpu-devices", "--cpu-workers"],
    "pretrain": ["--nodes"],
}
# the base command line of each (small, so that an accepted run would be cheap anyway)
BASE = {
    "simulate": ["simulate", "--scenario", "sim-tbc", "--controller", "annc"],
    "sweep": [
        "sweep",
        "--controller",
        "pid",
        "--samples",
        "4",
        "--t1",
        "0.5",
        "--cpu-workers",
        "0",
        "--no-progress",
    ],
    "tune": ["tune", "--scenario", "sim-tbc", "--controller", "tbc", "--heldout", "0"],
    "pretrain": ["pretrain", "--steps", "1", "--rollouts", "2"],
}
OUT = {"simulate": "r.npz", "sweep": "sweep", "tune": "g.json", "pretrain": "w.npz"}
PREFIX = {"--scale": "m1=", "--vary": "m1=0.5:", "--set": "C3="}


def _numeric_options():
    """Every (command, option) that takes a number: those parsed by argparse as numbers,
    found in the parser itself, and the text-typed ones listed above."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    found = []
    for cmd in BASE:
        for a in sub.choices[cmd]._actions:
            typed = getattr(a.type, "__name__", None) in ("number", "integer")
            if a.option_strings and (typed or a.option_strings[-1] in TEXT_NUMERIC[cmd]):
                found.append((cmd, a.option_strings[-1]))
    return found


OPTIONS = _numeric_options()

# numbers, near-numbers and junk: Hypothesis finds the edges (nan, inf, 1e309, -0, "", " ",
# digits of other scripts)
numberish = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.text(alphabet=string.digits + ".,-+eEinfa/: =_\uff12\u0663", max_size=12),
    st.text(max_size=8),
)


def test_every_numeric_option_is_covered():
    for cmd, opts in TEXT_NUMERIC.items():
        assert all((cmd, o) in OPTIONS for o in opts)
    assert {c for c, _ in OPTIONS} == set(BASE) and len(OPTIONS) > 40


def _check(tmp_path, capsys, cmd, argv):
    out = tmp_path / OUT[cmd]
    try:
        code = main(argv + ["--out", str(out)])
    except _Accepted:
        code = 0
    except SystemExit as exc:  # argparse's own refusals (e.g. a value that looks like an option)
        code = exc.code
    err = capsys.readouterr().err
    assert code in (0, 2), (argv, err)
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) >= 1 and not out.exists(), (argv, err)
        assert not any(tmp_path.iterdir()), (argv, list(tmp_path.iterdir()))


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(where=st.sampled_from(OPTIONS), value=numberish)
def test_numeric_options_exit_0_or_2(tmp_path_factory, capsys, where, value):
    cmd, option = where
    tmp = tmp_path_factory.mktemp("p")
    _check(tmp, capsys, cmd, BASE[cmd] + [f"{option}={PREFIX.get(option, '')}{value}"])


@pytest.mark.parametrize("cmd", ["simulate", "sweep", "tune"])
@pytest.mark.parametrize("value", ["\uff12", "1_0", "\u0663.5", " 0x10"])
def test_digits_of_other_scripts_are_not_numbers(tmp_path, capsys, cmd, value):
    """Python's float() takes '\uff12' (fullwidth 2) and '1_0'; a user does not mean them."""
    out = tmp_path / OUT[cmd]
    option = "--save-dt" if cmd != "sweep" else "--t1"
    try:
        code = main(BASE[cmd] + [f"{option}={value}", "--out", str(out)])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and "number" in err and not out.exists(), err


INPUT_FILES = [
    ("simulate", "--w0"),
    ("simulate", "--gains"),
    ("sweep", "--w0"),
    ("sweep", "--gains"),
    ("tune", "--gains"),
]


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(where=st.sampled_from(INPUT_FILES), data=st.binary(max_size=300))
def test_input_files_of_random_bytes_exit_2(tmp_path_factory, capsys, where, data):
    cmd, option = where
    tmp = tmp_path_factory.mktemp("f")
    path = tmp / ("in.npz" if option == "--w0" else "in.json")
    path.write_bytes(data)
    base = (
        BASE[cmd]
        if option != "--w0" or cmd != "sweep"
        else [*BASE[cmd][:2], "annc", *BASE[cmd][3:]]
    )
    out = tmp / OUT[cmd]
    code = main(base + [option, str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists() and sorted(p.name for p in tmp.iterdir()) == [path.name]


@pytest.mark.parametrize("cmd", list(BASE))
def test_base_command_lines_reach_the_work(tmp_path, cmd):
    """The sentinels are where the work starts: the base lines pass every check."""
    with pytest.raises(_Accepted):
        main(BASE[cmd] + ["--out", str(tmp_path / OUT[cmd])])


def test_a_double_dash_as_a_value_is_refused_for_every_option(tmp_path, capsys):
    """--option=-- (which argparse turns into an empty list) exits 2 with one line naming
    the option, before any work, for every numeric option of every command."""
    for cmd, option in OPTIONS:
        with pytest.raises(SystemExit) as exc:
            main(BASE[cmd] + [f"{option}=--", "--out", str(tmp_path / OUT[cmd])])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert err.endswith(f"{option}: '--' is not a value; give a number or a name"), err
        assert not any(tmp_path.iterdir())
