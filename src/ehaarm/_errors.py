"""The package's error types, the one check of an input file's path, the one reading of a
number typed by a user, of a seed and of a JSON file."""

import json
import os
import re
import signal
from pathlib import Path

import numpy as np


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


def is_real_number(x) -> bool:
    """Whether ``x`` is one real number: a Python or NumPy integer or float, not a bool."""
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def check_seed(seed, field: str) -> int:
    """``seed`` as an int, if it is an integer in [0, 2^32) (a PRNG key's seed); else a
    :class:`SpecError` of ``field``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not (0 <= seed < 2**32):
        raise SpecError(
            field, f"{{{field}}} must be an integer in [0, 2^32), got {template_text(seed)}"
        )
    return int(seed)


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


# The largest JSON file ehaarm reads (a sweep's settings, a gains file, a manifest: a few kB).
MAX_JSON_BYTES = 16 * 2**20
"""The largest JSON file :func:`read_json` accepts [bytes]."""


def read_json(path, what: str, *, max_bytes: int = MAX_JSON_BYTES):
    """The JSON document in the file ``path`` (``what`` names it in errors), read strictly:
    UTF-8 text of at most ``max_bytes``, no NaN or Infinity (not JSON), no nesting deeper
    than Python can read. Anything else is refused with one line (:class:`EhaarmError`);
    the caller checks the document's structure."""
    path = Path(path)
    check_input_file(path, what)
    if path.stat().st_size > max_bytes:
        raise EhaarmError(
            f"{what} {str(path)!r} holds {path.stat().st_size} bytes, more than the "
            f"{max_bytes} such a file can have; it is not one"
        )

    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise EhaarmError(f"{what} {str(path)!r} is not UTF-8 text") from None
    return parse_json(text, f"{what} {str(path)!r}")


def parse_json(text: str, what: str, *, nan: bool = False):
    """The JSON document ``text`` (``what`` names it in errors), parsed strictly: no NaN or
    Infinity (unless ``nan``: the metadata inside the ``.npz`` files, which record them),
    no key twice in one object (JSON leaves it open which would count), no nesting deeper
    than Python can read; else one line (:class:`EhaarmError`)."""

    def constant(name):
        if nan:
            return float(name)
        raise ValueError(f"{name} is not JSON")

    def unique(pairs):
        out = {}
        for k, v in pairs:
            if k in out:
                raise ValueError(f"key {k!r} appears twice in one object; give it once")
            out[k] = v
        return out

    try:
        return json.loads(text, parse_constant=constant, object_pairs_hook=unique)
    except RecursionError:
        raise EhaarmError(f"{what} is nested too deeply to be one") from None
    except ValueError as err:  # json.JSONDecodeError is one
        raise EhaarmError(f"{what} is not valid JSON ({getattr(err, 'msg', err)})") from None
