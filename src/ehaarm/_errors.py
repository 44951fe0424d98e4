"""The package's error types, and the one check of an input file's path."""

import os
from pathlib import Path


class EhaarmError(ValueError):
    """Bad input: a parameter, a name, a file, an initial state. The message is one line that
    says what is wrong and how to fix it; the CLI prints it and exits with code 2."""


class EhaarmFault(EhaarmError):
    """A failure that is not the user's input: a worker process that died or failed. The
    command line reports it in one line with exit code 1 (input errors exit with 2)."""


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
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


_FAULT_COUNT: dict = {}
