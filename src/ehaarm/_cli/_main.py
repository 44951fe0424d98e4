"""ehaarm: simulate, control, train and tune an electro-hydraulic two-joint arm.

Each sub-command lives in ``_cli/_<name>.py`` with ``add_parser(subparsers)`` and
``run(args) -> int``.

Bad input exits with code 2 and one line on stderr; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

import jax

from .. import EhaarmError, EhaarmFault, SpecError

COMMANDS = ("simulate", "pretrain", "reproduce", "sweep", "tune", "falsify")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")

    def parse_known_args(self, args=None, namespace=None):
        # argparse (3.11) drops a value "--" given as --option=--, and hands the option an
        # empty list instead of an error: refuse it here, for every option of every command
        for a in sys.argv[1:] if args is None else args:
            if isinstance(a, str) and a.startswith("--") and a.endswith("=--"):
                self.error(f"{a.split('=', 1)[0]}: '--' is not a value; give a number or a name")
        return super().parse_known_args(args, namespace)


def setup_jax() -> None:
    """64-bit floats, and a persistent compilation cache that keeps every program, so that a
    repeated run skips XLA (``EHAARM_JAX_CACHE``: its folder, ``0``: none)."""

    jax.config.update("jax_enable_x64", True)
    cache = os.environ.get(
        "EHAARM_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "ehaarm", "jax")
    )
    if cache and cache != "0":
        try:
            jax.config.update("jax_compilation_cache_dir", cache)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        except Exception:  # an older jax without these options: run uncached
            pass


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ehaarm", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        importlib.import_module(f"ehaarm._cli._{name}").add_parser(sub)
    return parser


def _stdout_closed() -> bool:
    """Whether our standard output is a pipe whose reader has gone (then it is pointed at
    os.devnull, so that the interpreter's final flush stays quiet)."""
    try:
        sys.stdout.flush()
    except (BrokenPipeError, ValueError):
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return True
    return False


FIELD_FLAGS = {
    "scenario": "--scenario",
    "controller": "--controller",
    "controllers": "--controller",
    "gains": "--gains",
    "w0": "--w0",
    "leak_to": "--leak-to",
    "t1": "--t1",
    "umax": "--umax",
    "sample_period": "--sample-period",
    "save_dt": "--save-dt",
    "steady_from": "the steady window's start",
    "q0_deg": "--q0",
    "end_stops": "--no-end-stops",
    "scales": "--scale",
    "supply_bar": "--supply-bar",
    "supply_rise": "--supply-rise",
    "rod_mm": "--rod-mm",
    "valve_hz": "--valve-hz",
    "valve_zeta": "--valve-zeta",
    "delay": "--delay",
    "noise_deg": "--noise-deg",
    "noise_bar": "--noise-bar",
    "encoder_counts": "--encoder-counts",
    "sensor_seed": "--sensor-seed",
    "pressure_reading": "--pressure-reading",
    "engine": "--engine",
    "dt": "--dt",
    "samples": "--samples",
    "chunk": "--chunk",
    "block": "--block",
    "seed": "--seed",
    "vary": "--vary",
    "radius": "--radius",
    "from_sweep": "--from-sweep",
    "from_falsify": "--from-falsify",
    "until": "--until",
    "budget": "--budget",
    "sample": "--sample",
    "design": "--design",
    "confidence": "--confidence",
    "accuracy": "--accuracy",
    "risk": "--risk",
    "require": "--require",
    "batch": "--batch",
    "steps": "--steps",
    "learning_rate": "--lr",
    "method": "--method",
    "val_batch": "--val-batch",
    "heldout": "--heldout",
    "heldout_seed": "--heldout-seed",
    "gradient": "--gradient",
    "objective": "--objective",
    "error_from": "--error-from",
    "population": "--population",
}
"""The command line's name of each field of a run's specification (``ehaarm.RunSpec``) and of a
sweep's settings: a :class:`~ehaarm.SpecError` is printed with these (a command may name some
fields otherwise: its parser's ``field_flags`` default)."""


def field_flags(args) -> dict:
    """The names the command of ``args`` gives the fields (:data:`FIELD_FLAGS` and its own)."""
    return {**FIELD_FLAGS, **(getattr(args, "field_flags", None) or {})}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    for arg in argv:  # (a name the file system gave as bytes that are not UTF-8)
        try:
            arg.encode("utf-8")
        except UnicodeEncodeError:
            print(
                f"ehaarm: error: the argument {ascii(arg)} is not UTF-8 text; ehaarm records "
                "the names of its inputs and outputs in UTF-8 files: rename it",
                file=sys.stderr,
            )
            return 2
    args = parser.parse_args(argv)
    try:
        setup_jax()
        return int(args.func(args) or 0)
    except EhaarmError as err:
        if args.debug:
            raise
        text = err
        if isinstance(err, SpecError):  # a field of a run's specification: named by its option
            text = err.render(field_flags(args))
        print(f"ehaarm {args.command}: error: {text}", file=sys.stderr)
        return 1 if isinstance(err, EhaarmFault) else 2
    except BrokenPipeError:
        # our output piped into `head` and closed is not an error of ours; any other broken
        # pipe (e.g. to a worker process) is
        if _stdout_closed():
            return 0
        if args.debug:
            raise
        print(f"ehaarm {args.command}: error: a pipe broke (internal fault)", file=sys.stderr)
        return 1
    except OSError as err:  # an output path that cannot be written
        if args.debug:
            raise
        where = f" {err.filename!r}" if err.filename else ""
        print(
            f"ehaarm {args.command}: error: cannot write{where}: {err.strerror or err}",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(f"ehaarm {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
