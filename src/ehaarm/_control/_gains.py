"""Named controller gains: one place that maps a gain's name to the controller field it sets,
shared by the CLI (``--gains FILE``), the reproduction's bench gain set and the tuner."""

from __future__ import annotations

import json
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._backstepping import Backstepping
from .._errors import EhaarmError
from ._pid import PID

# gain name -> path to the field, per controller kind
BACKSTEPPING_GAINS = {
    "C1": lambda c: c.c1,
    "C2": lambda c: c.c2,
    "C3": lambda c: c.c3,
    "rho0": lambda c: c.ppc.rho0,
    "rho_inf": lambda c: c.ppc.rho_inf,
    "lambda": lambda c: c.ppc.lam,
}
ANNC_GAINS = {
    "Gamma": lambda c: c.model.gamma,
    "eta": lambda c: c.model.eta,
    "accel_tau": lambda c: c.model.accel_tau,
}
PID_GAINS = {"kp": lambda c: c.kp, "ki": lambda c: c.ki, "kd": lambda c: c.kd}
ALL_GAINS = {**BACKSTEPPING_GAINS, **ANNC_GAINS, **PID_GAINS}


def gain_table(controller) -> dict:
    """The gains this controller has, by name."""
    if isinstance(controller, PID):
        return PID_GAINS
    if isinstance(controller, Backstepping):
        table = dict(BACKSTEPPING_GAINS)
        if hasattr(controller.model, "gamma"):
            table.update(ANNC_GAINS)
        return table
    raise TypeError(f"no gain table for {type(controller).__name__}")


def get_gains(controller) -> dict:
    return {k: np.asarray(f(controller)).tolist() for k, f in gain_table(controller).items()}


def set_gains(controller, gains: dict, *, shared: bool = False):
    """Return ``controller`` with the named gains replaced (scalars broadcast to the field's
    shape). Unknown names raise :class:`EhaarmError`; with ``shared=True`` (a gains file
    meant for several controllers) names that belong to another controller are skipped."""
    table = gain_table(controller)
    for name, value in gains.items():
        if shared and name not in table and name in ALL_GAINS:
            continue
        if name not in table:
            raise EhaarmError(
                f"unknown gain {name!r} for {type(controller).__name__}; choose from {', '.join(table)}"
            )
        old = table[name](controller)
        new = jnp.broadcast_to(jnp.asarray(value, dtype=old.dtype), old.shape)
        controller = eqx.tree_at(table[name], controller, new)
    return controller


def bench_gains_path() -> Path:
    """The shipped gain set for the 5 ms sampled bench scenarios (tuned by ``ehaarm tune``)."""
    return Path(__file__).parents[1] / "data" / "bench_gains.json"


def load_gains_file(path) -> dict:
    """Read a gains JSON file: {"gains": {name: value, ...}, ...}. Returns the gains dict."""
    path = Path(path)
    if not path.is_file():
        raise EhaarmError(f"gains file {str(path)!r} does not exist")
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise EhaarmError(f"gains file {str(path)!r} is not valid JSON ({err.msg})") from None
    gains = doc.get("gains") if isinstance(doc, dict) else None
    if not isinstance(gains, dict):
        raise EhaarmError(f"gains file {str(path)!r} needs an object 'gains': {{name: value}}")
    for k, v in gains.items():
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise EhaarmError(
                f"gains file {str(path)!r}: gain {k!r} must be a positive number or a pair, got {v!r}"
            ) from None
        if a.shape not in ((), (2,)) or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise EhaarmError(
                f"gains file {str(path)!r}: gain {k!r} must be a positive number or a pair, got {v!r}"
            )
    return gains
