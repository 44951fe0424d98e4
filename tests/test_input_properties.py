"""A property-based test of the input layer (Hypothesis): random strings for every numeric
option of ``ehaarm simulate`` and random bytes for its input files. The invariant: exit code
0 or 2, never a traceback, and no output file on exit 2. The simulation itself is replaced
by a sentinel at the compiled rollout, so a run whose input was accepted costs nothing: the
test covers every check before the solver."""

import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ehaarm._cli._main import main
from ehaarm._simulate import _run


class _Accepted(Exception):
    """Raised where the solver would start: every input check has passed."""


@pytest.fixture(autouse=True)
def _no_solver(monkeypatch):
    def accepted(args):
        raise _Accepted

    monkeypatch.setattr(_run, "_compiled", accepted)


NUMERIC = ["--t1", "--umax", "--q0", "--save-dt", "--sample-period", "--scale"]
# numbers, near-numbers and junk: Hypothesis finds the edges (nan, inf, 1e309, -0, "", " ")
numberish = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**20, 10**20).map(str),
    st.text(alphabet=string.digits + ".,-+eEinfa: =", max_size=12),
    st.text(max_size=8),
)


def _check(tmp_path, capsys, argv):
    out = tmp_path / "r.npz"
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


BASE = ["simulate", "--scenario", "sim-tbc", "--controller", "annc"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(NUMERIC), value=numberish)
def test_numeric_options_exit_0_or_2(tmp_path, capsys, option, value):
    if option == "--scale":
        value = f"m1={value}"
    _check(tmp_path, capsys, BASE + [f"{option}={value}"])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(["--w0", "--gains"]), data=st.binary(max_size=300))
def test_input_files_of_random_bytes_exit_2(tmp_path, capsys, option, data):
    path = tmp_path / ("in.npz" if option == "--w0" else "in.json")
    path.write_bytes(data)
    out = tmp_path / "r.npz"
    code = main(BASE + [option, str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()
