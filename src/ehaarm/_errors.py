"""The package's error types, the one check of an input file's path, and the one reading of
a number typed by a user."""

import os
import re
import signal
from pathlib import Path


class EhaarmError(ValueError):
    """Bad input: a parameter, a name, a file, an initial state. The message is one line that
    says what is wrong and how to fix it; the CLI prints it and exits with code 2."""


class EhaarmFault(EhaarmError):
    """A failure that is not the user's input: a worker process that died or failed. The
    command line reports it in one line with exit code 1 (input errors exit with 2)."""


class _Names(dict):
    def __missing__(self, key):
        return key


class SpecError(EhaarmError):
    """A field of a run's specification (:class:`ehaarm.RunSpec`, a sweep's settings) is out
    of range or does not fit the others: ``field`` names it. The message is a template whose
    ``{field}`` placeholders name the fields it speaks of: ``str()`` gives them as the
    fields' names, :meth:`render` as a caller names them (the command line: its options)."""

    def __init__(self, field: str, template: str):
        self.field = field
        self.template = template
        super().__init__(self.render())

    def render(self, names=None) -> str:
        """The message with each field named as in ``names`` (a mapping; a field not in it:
        its own name)."""
        return self.template.format_map(_Names(names or {}))


def template_text(x) -> str:
    """``x`` as literal text inside a :class:`SpecError` template (braces doubled)."""
    return str(x).replace("{", "{{").replace("}", "}}")


def check_input_file(path, what: str) -> None:
    """Refuse an input path that is missing, a folder, or unreadable, in one line."""
    path = Path(path)
    if path.is_dir():
        raise EhaarmError(f"{what} {str(path)!r} is a folder; name a file")
    if not path.exists():
        raise EhaarmError(f"{what} {str(path)!r} does not exist")
    if not path.is_file():
        raise EhaarmError(f"{what} {str(path)!r} is not a regular file")
    if not os.access(path, os.R_OK):
        raise EhaarmError(f"{what} {str(path)!r} is not readable")


# ASCII only: Python's float() and int() also take other scripts' digits ('\uff12'), digit
# group underscores ('1_0') and surrounding whitespace, none of which a user means as a number.
_FLOAT = re.compile(r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:e[+-]?\d+)?|inf|infinity|nan)", re.I | re.A)
_INT = re.compile(r"[+-]?\d+", re.A)


def parse_float(text, what: str) -> float:
    """``text`` as a float, in one-line error terms: a decimal or scientific number in ASCII
    digits, or inf / nan (the caller checks the range)."""
    t = str(text).strip()
    if not _FLOAT.fullmatch(t):
        raise EhaarmError(f"{what} expects a number, got {text!r}")
    return float(t)


def parse_int(text, what: str) -> int:
    """``text`` as an integer in ASCII digits, in one-line error terms."""
    t = str(text).strip()
    if not _INT.fullmatch(t):
        raise EhaarmError(f"{what} expects an integer, got {text!r}")
    return int(t)


def fault_point(step: str) -> None:
    """A named step where the fault-injection tests make this process crash: with the
    environment variable ``EHAARM_FAULT=STEP[:N]`` the N-th arrival (default the first) at
    ``step`` kills the process with SIGKILL, as a power cut or the OOM killer would. The
    steps: ``chunk-before-write``, ``chunk-after-write`` (the parent), ``worker-compute``,
    ``worker-wait`` (a sweep worker). Without the variable this does nothing."""
    spec = os.environ.get("EHAARM_FAULT")
    if not spec:
        return
    name, _, nth = spec.partition(":")
    if name != step:
        return
    _FAULT_COUNT[step] = _FAULT_COUNT.get(step, 0) + 1
    if _FAULT_COUNT[step] == int(nth or 1):
        os.kill(os.getpid(), signal.SIGKILL)


_FAULT_COUNT: dict = {}
