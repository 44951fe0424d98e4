"""Named controller gains: one place that maps a gain's name to the controller field it sets,
shared by the CLI (``--gains FILE``), the reproduction's bench gain set and the tuner."""

from __future__ import annotations

import functools
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import EhaarmError, is_real_number, read_json
from ._annc import annc
from ._backstepping import tbc
from ._pid import PID


def gain_table(controller) -> dict:
    """The gains this controller names (its :meth:`~ehaarm.AbstractController.gain_table`);
    a controller without any is an error."""
    table = controller.gain_table()
    if not table:
        raise EhaarmError(
            f"{type(controller).__name__} names no gains; give it a gain_table() method "
            "(see ehaarm.AbstractController)"
        )
    return table


@functools.cache
def builtin_gain_names() -> frozenset:
    """Every gain name of the built-in controllers (a shared gains file may hold any)."""
    return frozenset(n for c in (PID(), tbc(), annc()) for n in c.gain_table())


def get_gains(controller) -> dict:
    """The gains this controller names, as plain numbers: {name: value}, a float for a
    scalar gain and a list (one value per joint) for a per-joint one, as a gains file holds
    them and :func:`set_gains` takes them back. Each gain is in the units of the law that
    uses it (e.g. the PID's kp [mA/rad]; the backstepping gains C1, C2, C3 of (18), (21),
    (24)); a controller that names no gains raises :class:`EhaarmError`."""
    return {k: np.asarray(f(controller)).tolist() for k, f in gain_table(controller).items()}


def set_gains(controller, gains: dict, *, shared: bool = False, label: str | None = None):
    """Return ``controller`` with the named gains replaced (scalars broadcast to the field's
    shape). Unknown names raise :class:`EhaarmError`; with ``shared=True`` (a gains file
    meant for several controllers) names that belong to another controller are skipped, but
    a set of which none belongs to this controller is refused: it would change nothing.
    ``label``: the controller as the messages name it (default: its class's name)."""
    table = gain_table(controller)
    who = type(controller).__name__ if label is None else label
    if shared and gains and not applicable_gains(controller, gains):
        raise EhaarmError(
            f"none of the gains given ({', '.join(gains)}) is a gain of "
            f"{who}, whose gains are {', '.join(table)}; give a gains "
            "file for this controller"
        )
    for name, value in gains.items():
        if shared and name not in table and name in builtin_gain_names():
            continue
        if name not in table:
            raise EhaarmError(f"unknown gain {name!r} for {who}; choose from {', '.join(table)}")
        old = table[name](controller)
        _check_gain(name, value, old.shape)
        new = jnp.broadcast_to(jnp.asarray(value, dtype=old.dtype), old.shape)
        controller = eqx.tree_at(table[name], controller, new)
    return controller


def _check_gain(name: str, value, shape) -> None:
    """Refuse a gain that is not a positive finite number or one per joint (as a gains file
    is refused); a traced value (inside ``jit`` or ``grad``) is the caller's to bound."""
    if isinstance(value, jax.core.Tracer):
        return
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.ndim > 1 or (a.ndim == 1 and a.shape != tuple(shape)):
        raise EhaarmError(
            f"gain {name!r} must be a positive number or one per joint {tuple(shape)}, got "
            f"{value!r}"
        )
    if not (np.all(np.isfinite(a)) and np.all(a > 0)):
        raise EhaarmError(f"gain {name!r} must be positive and finite, got {value!r}")


def applicable_gains(controller, gains: dict) -> list[str]:
    """The names in ``gains`` that ``controller`` has (none for a controller that names no
    gains)."""
    table = controller.gain_table()
    return [n for n in gains if n in table]


# the controllers with a shipped bench gain set (the PID's paper gains are stable at 5 ms)
BENCH_CONTROLLERS = ("tbc", "annc")


BENCH_PLANTS = ("paper", "real")
"""The plants a shipped bench set was tuned on: the paper's bench plant ("paper") or the
realistic bench's ("real": the valve-controlled cylinder, valve dynamics, delay, sensors)."""


def bench_gains_path(controller: str, plant: str = "paper") -> Path:
    """The shipped gain set of the TBC or the ANNC for the 5 ms sampled bench scenarios
    (the paper's C3 = 2000 is unstable there): tuned by ``ehaarm tune``, the TBC's on
    bench-b, the ANNC's on bench-a, from the paper's gains; with ``plant="real"``, tuned on
    the realistic bench (bench-b-real, bench-a-real) from those sets. Each file's metadata
    has its command."""
    if controller not in BENCH_CONTROLLERS:
        raise EhaarmError(
            f"no shipped bench gain set for {controller!r}; there is one for "
            f"{' and '.join(BENCH_CONTROLLERS)}"
        )
    if plant not in BENCH_PLANTS:
        raise EhaarmError(f"no bench gain sets for plant {plant!r}; choose from {BENCH_PLANTS}")
    prefix = "bench_gains" if plant == "paper" else "real_bench_gains"
    return Path(__file__).parents[1] / "data" / f"{prefix}_{controller}.json"


def bench_gains(controller: str, plant: str = "paper") -> dict | None:
    """The shipped bench set of a built-in controller (a gains dict) for the paper's bench
    plant or, ``plant="real"``, the realistic bench's; None for a controller without (the
    PID)."""
    if controller not in BENCH_CONTROLLERS:
        return None
    path = bench_gains_path(controller, plant)
    if not path.is_file():
        raise EhaarmError(f"bench gain set {path} is missing; reinstall ehaarm")
    return load_gains_file(path)


def load_gains_file(path) -> dict:
    """Read a gains JSON file: {"gains": {name: value, ...}, ...}. Returns the gains dict."""

    path = Path(path)
    doc = read_json(path, "gains file")
    gains = doc.get("gains") if isinstance(doc, dict) else None
    if not isinstance(gains, dict):
        raise EhaarmError(f"gains file {str(path)!r} needs an object 'gains': {{name: value}}")
    check_gain_values(gains, f"gains file {str(path)!r}: ")
    return gains


def check_gain_values(gains, where: str = "") -> None:
    """Refuse a gains mapping whose value is not a positive finite number or a pair of them
    (one per joint); ``where`` prefixes the message."""
    if not isinstance(gains, dict):
        raise EhaarmError(f"{where}must map gain names to values, got {gains!r}")

    for k, v in gains.items():
        if isinstance(v, (list, tuple)) or not hasattr(v, "__array__"):
            typed = all(map(is_real_number, v if isinstance(v, (list, tuple)) else [v]))
        else:  # an array: of real numbers
            typed = np.asarray(v).dtype.kind in "fiu"
        a = np.asarray(v, dtype=float) if typed else None
        if a is None or a.shape not in ((), (2,)) or not (np.all(np.isfinite(a)) and np.all(a > 0)):
            raise EhaarmError(
                f"{where}gain {k!r} must be a positive number or a pair of them, got {v!r}"
            )
