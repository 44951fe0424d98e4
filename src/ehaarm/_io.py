"""Files: trajectories and RBF weights W(0) (docs/formats.md), written atomically.

Both are ``.npz`` archives loaded with ``allow_pickle=False``; ``meta`` is a JSON string.
Loading validates the schema version, keys, shapes, node counts and finiteness and raises
:class:`EhaarmError` with one line that says what is wrong.
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ._control._rbf import INPUT_DIM, RBFNet
from ._errors import EhaarmError, check_input_file

# One version number per file format (see docs/formats.md); a reader refuses other versions.
FORMAT_VERSIONS = {"trajectory": 4, "weights": 1, "sweep chunk": 3, "sweep results": 2}

TRAJECTORY_KEYS = (
    "t",
    "q",
    "qdot",
    "p_L",
    "q_d",
    "u",
    "u_cmd",
    "e",
    "bound_lo",
    "bound_hi",
    "tau_contact",
)
ANNC_KEYS = ("F_hat", "F_true", "W1", "W2")


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename,
    so a reader never sees a half-written file and a crash leaves the old file intact."""
    write_all({path: data})


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def write_all(files: dict) -> None:
    """Write every file of ``files`` ({path: bytes}) or none: each goes to a temporary file in
    its own folder first (made if missing), and only when all of them are written are they
    renamed into place, so that a failure part way leaves every earlier file as it was and
    no half-written one. An error (``OSError``) names the user's path, not the temporary
    file. The bytes come from :func:`trajectory_bytes`, :func:`weights_bytes`,
    :func:`~ehaarm.figure_bytes` or any text encoded."""
    temps = []
    try:
        for path, data in files.items():
            path = Path(path)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
                temps.append((tmp, path))
                umask = os.umask(0)
                os.umask(umask)
                os.fchmod(fd, 0o666 & ~umask)
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
            except OSError as err:
                raise OSError(err.errno, err.strerror, str(path)) from None
        for tmp, path in temps:
            os.replace(tmp, path)
        temps = []
    finally:
        for tmp, _ in temps:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass


def npz_bytes(arrays: dict, meta: dict, what: str) -> bytes:
    """``arrays`` and ``meta`` (as JSON, with the ``schema_version`` of format ``what``, a
    key of :data:`FORMAT_VERSIONS`) as the bytes of an ``.npz`` file."""
    buf = io.BytesIO()
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    meta = {**meta, "schema_version": FORMAT_VERSIONS[what]}
    payload["meta"] = np.asarray(json.dumps(meta, sort_keys=True, default=json_default))
    np.savez(buf, **payload)
    return buf.getvalue()


def save_npz(path, arrays: dict, meta: dict, what: str) -> None:
    """Atomically write ``arrays`` and ``meta`` to an ``.npz`` file (see :func:`npz_bytes`)."""
    atomic_write_bytes(path, npz_bytes(arrays, meta, what))


def strict_json(x):
    """``x`` with every non-finite float (inf: no rollout ran, NaN: no value) as None, so
    that ``json.dumps`` writes strict JSON (which has no Infinity or NaN)."""
    if isinstance(x, dict):
        return {k: strict_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [strict_json(v) for v in x]
    if isinstance(x, (float, np.floating)) and not math.isfinite(float(x)):
        return None
    return x


def json_default(x):
    """``json.dumps``'s ``default`` for NumPy and JAX values (scalars and arrays)."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if hasattr(x, "__array__"):
        return np.asarray(x).tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")


def load_npz(path, what: str) -> tuple[dict, dict]:
    """Read an ``.npz`` written by :func:`save_npz`; refuse anything else with one line."""
    path = Path(path)
    check_input_file(path, f"{what} file")
    if not zipfile.is_zipfile(path):
        raise EhaarmError(f"{what} file {str(path)!r} is not an .npz archive (not a zip file)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise EhaarmError(
            f"{what} file {str(path)!r} is not a valid .npz archive ({err})"
        ) from None
    if "meta" not in arrays:
        raise EhaarmError(f"{what} file {str(path)!r} has no 'meta' entry")
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except json.JSONDecodeError:
        raise EhaarmError(f"{what} file {str(path)!r}: 'meta' is not valid JSON") from None
    if not isinstance(meta, dict):
        raise EhaarmError(f"{what} file {str(path)!r}: 'meta' must be a JSON object")
    version = meta.get("schema_version")
    if version != FORMAT_VERSIONS[what]:
        raise EhaarmError(
            f"{what} file {str(path)!r} has schema_version {version!r}; this ehaarm reads "
            f"version {FORMAT_VERSIONS[what]} (regenerate the file)"
        )
    return arrays, meta


# ----------------------------------------------------------------------------- trajectory
def trajectory_bytes(arrays: dict, meta: dict) -> bytes:
    """The bytes of a trajectory file (docs/formats.md) of ``arrays`` (as
    :func:`~ehaarm.trajectory_arrays` makes them) and the JSON metadata ``meta``: exactly the
    keys of :data:`TRAJECTORY_KEYS` (plus :data:`ANNC_KEYS` for the ANNC, ``q_meas`` for
    sampled control with sensors or a delay, and ``p_a``, ``p_b`` for a plant with chambers),
    else an :class:`EhaarmError`. :func:`save_trajectory` writes them."""
    keys = set(TRAJECTORY_KEYS)
    if "F_hat" in arrays:
        keys |= set(ANNC_KEYS)
    if "q_meas" in arrays:
        keys.add("q_meas")
    if "p_b" in arrays or "p_a" in arrays:
        keys |= {"p_a", "p_b"}
    missing = keys - set(arrays)
    extra = set(arrays) - keys
    if missing or extra:
        raise EhaarmError(
            f"trajectory keys wrong: missing {sorted(missing)}, extra {sorted(extra)}"
        )
    return npz_bytes(arrays, meta, "trajectory")


def save_trajectory(path, arrays: dict, meta: dict) -> None:
    """Write a trajectory file (see :func:`trajectory_bytes`) atomically."""
    atomic_write_bytes(path, trajectory_bytes(arrays, meta))


def load_trajectory(path) -> tuple[dict, dict]:
    """Read a trajectory file (docs/formats.md) written by :func:`save_trajectory`: returns
    ``(arrays, meta)``, the arrays by key and the run's metadata. The file is refused with
    one line (:class:`EhaarmError`) unless it has the current schema version, every key of
    :data:`TRAJECTORY_KEYS`, the ANNC's keys all or none, the (T, 2) shape of every
    per-joint signal and the (T, nodes) shape of ``W1`` and ``W2``."""
    arrays, meta = load_npz(path, "trajectory")
    missing = [k for k in TRAJECTORY_KEYS if k not in arrays]
    if missing:
        raise EhaarmError(f"trajectory file {str(path)!r} lacks keys {missing}")
    n = arrays["t"].shape[0]
    present = [k for k in ANNC_KEYS if k in arrays]
    if present and len(present) != len(ANNC_KEYS):
        missing = [k for k in ANNC_KEYS if k not in arrays]
        raise EhaarmError(
            f"trajectory file {str(path)!r} has ANNC keys {present} but lacks {missing}"
        )
    for k in ("W1", "W2"):
        if k in arrays and (arrays[k].ndim != 2 or arrays[k].shape[0] != n):
            raise EhaarmError(
                f"trajectory file {str(path)!r}: {k} has shape {arrays[k].shape}, expected ({n}, nodes)"
            )
    optional = tuple(k for k in ("F_hat", "F_true", "q_meas", "p_a", "p_b") if k in arrays)
    for k in TRAJECTORY_KEYS[1:] + optional:
        if arrays[k].shape != (n, 2):
            raise EhaarmError(
                f"trajectory file {str(path)!r}: {k} has shape {arrays[k].shape}, expected ({n}, 2)"
            )
    return arrays, meta


# ----------------------------------------------------------------------------- weights
WEIGHT_KEYS = ("centres", "sigma2", "in_lo", "in_hi", "weights")


def weights_bytes(nets, weights, meta: dict) -> bytes:
    """The bytes of a W(0) file (docs/formats.md) of the two networks ``nets`` (RBFNet) and
    their output weights ``weights`` [N m]: for each joint i = 1, 2 the arrays ``centres_i``
    (k_i, 8), ``sigma2_i`` (k_i,), ``in_lo_i``/``in_hi_i`` (8,) (the input normalisation) and
    ``weights_i`` (k_i,); ``meta`` carries the training data's provenance and the achieved
    MSE. :func:`save_weights` writes them."""
    arrays = {}
    for i, (net, w) in enumerate(zip(nets, weights), start=1):
        arrays[f"centres_{i}"] = np.asarray(net.centres)
        arrays[f"sigma2_{i}"] = np.asarray(net.sigma2)
        arrays[f"in_lo_{i}"] = np.asarray(net.in_lo)
        arrays[f"in_hi_{i}"] = np.asarray(net.in_hi)
        arrays[f"weights_{i}"] = np.asarray(w)
    return npz_bytes(arrays, meta, "weights")


def save_weights(path, nets, weights, meta: dict) -> None:
    """Write a W(0) file (see :func:`weights_bytes`) atomically."""
    atomic_write_bytes(path, weights_bytes(nets, weights, meta))


def load_weights(path, nodes: tuple[int, int] | None = None):
    """Load W(0): returns ((net1, net2), (w1, w2), meta). ``nodes``, if given, is the node
    count each network must have."""

    arrays, meta = load_npz(path, "weights")
    nets, ws = [], []
    for i in (1, 2):
        missing = [f"{k}_{i}" for k in WEIGHT_KEYS if f"{k}_{i}" not in arrays]
        if missing:
            raise EhaarmError(f"weights file {str(path)!r} lacks keys {missing}")
        c, s2, lo, hi, w = (arrays[f"{k}_{i}"] for k in WEIGHT_KEYS)
        if c.ndim != 2 or c.shape[1] != INPUT_DIM:
            raise EhaarmError(
                f"weights file {str(path)!r}: centres_{i} has shape {c.shape}; centres must be "
                f"(nodes, {INPUT_DIM})"
            )
        k = c.shape[0]
        if nodes is not None and k != nodes[i - 1]:
            raise EhaarmError(
                f"weights file {str(path)!r}: network {i} has {k} nodes, expected {nodes[i - 1]}"
            )
        for name, a, shape in (
            (f"sigma2_{i}", s2, (k,)),
            (f"weights_{i}", w, (k,)),
            (f"in_lo_{i}", lo, (INPUT_DIM,)),
            (f"in_hi_{i}", hi, (INPUT_DIM,)),
        ):
            if a.shape != shape:
                raise EhaarmError(
                    f"weights file {str(path)!r}: {name} has shape {a.shape}, expected {shape} "
                    f"(node count of network {i} is {k})"
                )
        for name, a in (
            (f"centres_{i}", c),
            (f"sigma2_{i}", s2),
            (f"in_lo_{i}", lo),
            (f"in_hi_{i}", hi),
            (f"weights_{i}", w),
        ):
            if a.dtype.kind not in "fiu":  # text, bool, complex or object arrays
                raise EhaarmError(
                    f"weights file {str(path)!r}: {name} must hold real numbers, not {a.dtype}"
                )
            if not np.all(np.isfinite(a)):
                raise EhaarmError(f"weights file {str(path)!r}: {name} has non-finite values")
        if np.any(s2 <= 0):
            raise EhaarmError(f"weights file {str(path)!r}: sigma2_{i} must be positive")
        if np.any(hi <= lo):
            raise EhaarmError(f"weights file {str(path)!r}: in_hi_{i} must exceed in_lo_{i}")
        nets.append(RBFNet(centres=c, sigma2=s2, in_lo=lo, in_hi=hi))
        ws.append(w)
    return tuple(nets), tuple(ws), meta


def shipped_weights_path() -> Path:
    """``data/w0.npz`` shipped inside the package."""
    return Path(__file__).parent / "data" / "w0.npz"
