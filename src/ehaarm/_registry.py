"""The built-in controllers by name: the registry that the command line, scenario runs, the
sweep and the tuner share (``pid``, ``tbc``, ``annc``), each law's revision, and where the
ANNC's W(0) comes from."""

from __future__ import annotations

import os
from pathlib import Path

from ._control._annc import annc
from ._control._backstepping import Backstepping, tbc
from ._control._gains import set_gains
from ._control._pid import PID
from ._control._rbf import DEFAULT_NODES
from ._errors import EhaarmError
from ._io import load_weights, shipped_weights_path

CONTROLLERS = ("pid", "tbc", "annc")
"""The names of the built-in controllers: ``"pid"`` (:class:`~ehaarm.PID`), ``"tbc"`` (the
traditional backstepping controller, eqs. 15-25, :func:`~ehaarm.tbc`) and ``"annc"`` (the
adaptive RBF-network backstepping controller, eqs. 26-30, :func:`~ehaarm.annc`)."""
# The revision of each built-in law, raised whenever its equations change (the TBC's 2:
# friction compensated at alpha1), so that a sweep run with another revision refuses to
# resume or to be replayed instead of mixing two laws.
LAW_REVISIONS = {"pid": 1, "tbc": 2, "annc": 1}


def check_controller_name(name: str) -> str:
    """``name`` if it is one of :data:`CONTROLLERS`, else an :class:`EhaarmError` that names
    them."""
    if name not in CONTROLLERS:
        raise EhaarmError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    return name


def make_controller(
    name: str, *, w0: str | Path | None = None, gains: dict | None = None, leak_to: str = "zero"
):
    """The built-in controller ``name`` (one of :data:`CONTROLLERS`) with the paper's gains:
    PID, TBC (eqs. 15-25, nominal model) or ANNC (eqs. 26-30, W(0) from the weights file
    ``w0``, else the shipped ``data/w0.npz``, else untrained networks with W(0) = 0).
    ``gains``: named gains ({name: value}, as :func:`~ehaarm.set_gains` takes them, a gain
    shared by both joints given once) set on it; ``leak_to`` selects the ANNC's leakage in
    (29), see :class:`~ehaarm.NeuralModel`. A backstepping controller's envelope (eqs.
    9-14) is checked; a bad name, file or gain raises :class:`EhaarmError`."""
    if name == "pid":
        ctrl = PID()
    elif name == "tbc":
        ctrl = tbc()
    elif name == "annc":
        path = Path(w0) if w0 is not None else shipped_weights_path()
        if w0 is None and not path.is_file():
            ctrl = annc(leak_to=leak_to)  # untrained networks, W(0) = 0
        else:
            (n1, n2), (w1, w2), _ = load_weights(path, nodes=DEFAULT_NODES if w0 is None else None)
            ctrl = annc(n1, n2, w1, w2, leak_to=leak_to)
    else:
        check_controller_name(name)
    if gains:
        ctrl = set_gains(ctrl, gains, shared=True, label=f"the {name.upper()}")
    return checked_envelope(ctrl)


def checked_envelope(ctrl):
    """``ctrl``, once a backstepping controller's envelope (eqs. 9-14, Definition 2) has been
    checked: gains may have set its rho0, rho_inf or lambda."""
    if isinstance(ctrl, Backstepping):
        ctrl.ppc.check()
    return ctrl


def load_annc(path: str | Path | None = None, *, leak_to: str = "zero"):
    """The ANNC with its initial weights W(0) from the weights file ``path`` (default: the
    shipped ``data/w0.npz``, 68 + 57 nodes); ``leak_to`` as in :class:`~ehaarm.NeuralModel`."""
    return make_controller("annc", w0=path, leak_to=leak_to)


def w0_source(name: str, w0) -> str | None:
    """Where the controller ``name`` built with the weights file ``w0`` (as
    :func:`make_controller` takes it) gets its W(0), as a run's records state it: the
    absolute path of ``w0``, else of the shipped ``data/w0.npz``, else that the networks
    start at zero; None for a controller without networks (PID, TBC)."""
    if name != "annc":
        return None
    if w0 is not None:
        return os.path.abspath(w0)
    p = shipped_weights_path()
    return str(p) if p.is_file() else "zeros (no data/w0.npz shipped)"
