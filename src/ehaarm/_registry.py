"""The built-in controllers by name: the registry that the command line, scenario runs, the
sweep and the tuner share (``pid``, ``tbc``, ``annc``), each law's revision, and where the
ANNC's W(0) comes from."""

from __future__ import annotations

from pathlib import Path

from ._control._annc import annc
from ._control._backstepping import Backstepping, tbc
from ._control._gains import set_gains
from ._control._pid import PID
from ._control._rbf import DEFAULT_NODES
from ._errors import EhaarmError
from ._io import load_weights, shipped_weights_path

CONTROLLERS = ("pid", "tbc", "annc")
# The revision of each built-in law, raised whenever its equations change (the TBC's 2:
# friction compensated at alpha1), so that a sweep run with another revision refuses to
# resume or to be replayed instead of mixing two laws.
LAW_REVISIONS = {"pid": 1, "tbc": 2, "annc": 1}


def check_controller_name(name: str) -> str:
    """``name`` if it names a built-in controller, else an :class:`EhaarmError`."""
    if name not in CONTROLLERS:
        raise EhaarmError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    return name


def make_controller(
    name: str, *, w0: str | Path | None = None, gains: dict | None = None, leak_to: str = "zero"
):
    """PID, TBC (nominal model) or ANNC (W(0) from ``w0``, else the shipped ``data/w0.npz``;
    ``leak_to`` selects the ANNC's leakage, see :class:`~ehaarm.NeuralModel`)."""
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
        ctrl = set_gains(ctrl, gains, shared=True)
    if isinstance(ctrl, Backstepping):
        ctrl.ppc.check()
    return ctrl


def load_annc(path: str | Path | None = None, *, leak_to: str = "zero"):
    """The ANNC with its initial weights W(0) from the weights file ``path`` (default: the
    shipped ``data/w0.npz``, 68 + 57 nodes); ``leak_to`` as in :class:`~ehaarm.NeuralModel`."""
    return make_controller("annc", w0=path, leak_to=leak_to)


def w0_source(name: str, w0) -> str | None:
    if name != "annc":
        return None
    if w0 is not None:
        return str(w0)
    p = shipped_weights_path()
    return str(p) if p.is_file() else "zeros (no data/w0.npz shipped)"
