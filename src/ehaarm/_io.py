"""Files: trajectories and RBF weights W(0) (docs/formats.md), written atomically.

Both are ``.npz`` archives loaded with ``allow_pickle=False``; ``meta`` is a JSON string.
Loading validates the schema version, keys, shapes, node counts and finiteness and raises
:class:`EhaarmError` with one line that says what is wrong.
"""

from __future__ import annotations

import fnmatch
import io
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ._control._rbf import INPUT_DIM, RBFNet
from ._errors import EhaarmError, check_input_file, parse_json, read_json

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


def json_text(doc, indent: int | None = 2) -> str:
    """``doc`` as strict JSON text (a line end after it): NumPy and JAX values as numbers
    and lists (:func:`json_default`), every non-finite float as null (:func:`strict_json`),
    since JSON has no NaN or Infinity and strict readers refuse them."""
    plain = json.loads(json.dumps(doc, default=json_default))
    return json.dumps(strict_json(plain), indent=indent, allow_nan=False) + "\n"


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
        _check_npz_sizes(path, what)
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise EhaarmError(
            f"{what} file {str(path)!r} is not a valid .npz archive ({err})"
        ) from None
    if "meta" not in arrays:
        raise EhaarmError(f"{what} file {str(path)!r} has no 'meta' entry")
    meta = parse_json(str(arrays.pop("meta")), f"{what} file {str(path)!r}: 'meta'", nan=True)
    if not isinstance(meta, dict):
        raise EhaarmError(f"{what} file {str(path)!r}: 'meta' must be a JSON object")
    kind = _kind_of(arrays)
    if kind is not None and not what.startswith(kind):
        raise EhaarmError(
            f"{what} file {str(path)!r} is a {kind} file (by its arrays), not a {what} file; "
            f"give a {what} file"
        )
    version = meta.get("schema_version")
    if version != FORMAT_VERSIONS[what]:
        raise EhaarmError(
            f"{what} file {str(path)!r} has schema_version {version!r}; this ehaarm reads "
            f"version {FORMAT_VERSIONS[what]} (regenerate the file)"
        )
    return arrays, meta


# arrays that only one kind of ehaarm .npz file holds (docs/formats.md), by kind
_KIND_ARRAYS = {
    "trajectory": ("t", "q", "qdot", "p_L"),
    "weights": ("centres_1", "weights_1"),
    "sweep": ("index", "factors", "status", "t_stop"),  # a chunk's or a sweep's results
}


def _kind_of(arrays: dict) -> str | None:
    """The kind of ehaarm file whose arrays ``arrays`` are ("trajectory", "weights" or
    "sweep"), or None if they are none of these."""
    kinds = [k for k, names in _KIND_ARRAYS.items() if all(n in arrays for n in names)]
    return kinds[0] if len(kinds) == 1 else None


def _check_npz_sizes(path: Path, what: str) -> None:
    """Refuse an archive member whose .npy header declares more data than the member holds
    (reading it would try to allocate what the header says), before any array is read."""
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            with z.open(info) as f:
                try:
                    version = np.lib.format.read_magic(f)
                    shape, _, dtype = (
                        np.lib.format.read_array_header_1_0(f)
                        if version == (1, 0)
                        else np.lib.format.read_array_header_2_0(f)
                    )
                except (ValueError, TypeError, SyntaxError):
                    raise EhaarmError(
                        f"{what} file {str(path)!r}: member {info.filename!r} is not a NumPy array"
                    ) from None
            declared = math.prod(shape) * dtype.itemsize
            if declared > info.file_size:
                raise EhaarmError(
                    f"{what} file {str(path)!r}: member {info.filename!r} declares shape "
                    f"{shape} ({declared} bytes) but holds {info.file_size} bytes; the file is "
                    "damaged"
                )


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
# The largest output weight a W(0) file may hold [N m]: the arm's torques are below 1e3.
MAX_WEIGHT = 1e9


def weights_bytes(nets, weights, meta: dict) -> bytes:
    """The bytes of a W(0) file (docs/formats.md) of the two networks ``nets`` (RBFNet) and
    their output weights ``weights`` [N m]: for each joint i = 1, 2 the arrays ``centres_i``
    (k_i, 8), ``sigma2_i`` (k_i,), ``in_lo_i``/``in_hi_i`` (8,) (the input normalisation) and
    ``weights_i`` (k_i,); ``meta`` carries the training data's provenance and the achieved
    MSE. :func:`save_weights` writes them. Arrays that :func:`load_weights` would refuse
    (non-finite values, weights beyond :data:`MAX_WEIGHT`, ...) are refused here, so that no
    file is written that no command can read."""
    arrays = {}
    for i, (net, w) in enumerate(zip(nets, weights), start=1):
        arrays[f"centres_{i}"] = np.asarray(net.centres)
        arrays[f"sigma2_{i}"] = np.asarray(net.sigma2)
        arrays[f"in_lo_{i}"] = np.asarray(net.in_lo)
        arrays[f"in_hi_{i}"] = np.asarray(net.in_hi)
        arrays[f"weights_{i}"] = np.asarray(w)
    try:
        weight_networks(arrays, "the W(0) to write")
    except EhaarmError as err:
        raise EhaarmError(
            f"{err}; nothing was written (a training that diverged: try a smaller learning rate)"
        ) from None
    return npz_bytes(arrays, meta, "weights")


def save_weights(path, nets, weights, meta: dict) -> None:
    """Write a W(0) file (see :func:`weights_bytes`) atomically."""
    atomic_write_bytes(path, weights_bytes(nets, weights, meta))


def load_weights(path, nodes: tuple[int, int] | None = None):
    """Load W(0): returns ((net1, net2), (w1, w2), meta). ``nodes``, if given, is the node
    count each network must have."""

    arrays, meta = load_npz(path, "weights")
    nets, ws = weight_networks(arrays, f"weights file {str(path)!r}", nodes)
    return nets, ws, meta


def weight_networks(arrays: dict, what: str, nodes: tuple[int, int] | None = None):
    """((net1, net2), (w1, w2)) of a W(0) file's ``arrays``, each checked (``what`` names the
    file in the errors): the keys, shapes and node counts, finite real values, positive
    widths, weights within :data:`MAX_WEIGHT`, a non-empty input box."""
    nets, ws = [], []
    for i in (1, 2):
        missing = [f"{k}_{i}" for k in WEIGHT_KEYS if f"{k}_{i}" not in arrays]
        if missing:
            raise EhaarmError(f"{what} lacks keys {missing}")
        c, s2, lo, hi, w = (arrays[f"{k}_{i}"] for k in WEIGHT_KEYS)
        if c.ndim != 2 or c.shape[1] != INPUT_DIM:
            raise EhaarmError(
                f"{what}: centres_{i} has shape {c.shape}; centres must be (nodes, {INPUT_DIM})"
            )
        k = c.shape[0]
        if k < 1:
            raise EhaarmError(f"{what}: network {i} has 0 nodes; a W(0) needs at least one")
        if nodes is not None and k != nodes[i - 1]:
            raise EhaarmError(f"{what}: network {i} has {k} nodes, expected {nodes[i - 1]}")
        for name, a, shape in (
            (f"sigma2_{i}", s2, (k,)),
            (f"weights_{i}", w, (k,)),
            (f"in_lo_{i}", lo, (INPUT_DIM,)),
            (f"in_hi_{i}", hi, (INPUT_DIM,)),
        ):
            if a.shape != shape:
                raise EhaarmError(
                    f"{what}: {name} has shape {a.shape}, expected {shape} (node count of "
                    f"network {i} is {k})"
                )
        for name, a in (
            (f"centres_{i}", c),
            (f"sigma2_{i}", s2),
            (f"in_lo_{i}", lo),
            (f"in_hi_{i}", hi),
            (f"weights_{i}", w),
        ):
            if a.dtype.kind not in "fiu":  # text, bool, complex or object arrays
                raise EhaarmError(f"{what}: {name} must hold real numbers, not {a.dtype}")
            if not np.all(np.isfinite(a)):
                raise EhaarmError(f"{what}: {name} has non-finite values")
        if np.any(s2 <= 0):
            raise EhaarmError(f"{what}: sigma2_{i} must be positive")
        if np.any(np.abs(w) > MAX_WEIGHT):
            raise EhaarmError(
                f"{what}: weights_{i} reach {np.abs(w).max():.3g} N m, more than "
                f"{MAX_WEIGHT:g} N m: not a torque estimate of this arm (the shipped W(0)'s are "
                "below 100 N m)"
            )
        if np.any(hi <= lo):
            raise EhaarmError(f"{what}: in_hi_{i} must exceed in_lo_{i}")
        nets.append(RBFNet(centres=c, sigma2=s2, in_lo=lo, in_hi=hi))
        ws.append(w)
    return tuple(nets), tuple(ws)


def shipped_weights_path() -> Path:
    """``data/w0.npz`` shipped inside the package."""
    return Path(__file__).parent / "data" / "w0.npz"


def check_writable(path, what: str, *, file: bool = False) -> None:
    """Refuse, before any work, an output folder ``path`` (with ``file``: an output file)
    that cannot be made: the nearest existing folder on its way must be a folder in which a
    file can be created. That is tried (a hidden file, removed at once): permission bits do
    not tell, e.g. for a root user on a read-only file system."""
    p = Path(path)
    here = p.parent if file else p
    while not here.exists() and here != here.parent:
        here = here.parent
    if not here.is_dir():
        raise EhaarmError(f"{what} {str(path)!r}: {str(here)!r} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=here, prefix=".ehaarm-probe-", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise EhaarmError(
            f"{what} {str(path)!r}: cannot write in {str(here)!r} ({err.strerror or err}); "
            "name a folder you can write in"
        ) from None


# ----------------------------------------------------------------------------- output folders
MANIFEST = "ehaarm-manifest.json"
"""The file in which a command records, in its output folder, the names it writes there."""


class OutputFolder:
    """A command's claim on its output folder, checked before any work.

    ``command`` (``"sweep"``, ``"reproduce"``, ...) writes the entries ``names`` into the
    folder ``path`` (file or subfolder names, or ``fnmatch`` patterns such as
    ``"run-*.lock"``). The folder is taken if it is missing or empty, or if its manifest
    (:data:`MANIFEST`) says that the same command wrote it and none of ``names`` is there
    without being in it. Otherwise, a folder with files that ehaarm did not write, or that
    another command wrote, is refused with one line (:class:`EhaarmError`), unless
    ``overwrite`` (the command line's ``--overwrite``): then the command writes beside
    those files and replaces those of its own names. An input file of the command
    (``inputs``: {name: path or None}) that lies in the folder under one of ``names`` is
    refused even so: writing that name would destroy the input. :meth:`record` writes the
    manifest, before the first output file, so that every file the command writes is listed
    by the time it exists; nothing is written before that."""

    def __init__(self, path, command: str, names, *, overwrite: bool = False, inputs=None):
        self.path, self.command, self.names = Path(path), command, tuple(names)
        try:
            str(self.path).encode("utf-8")
        except UnicodeEncodeError:
            raise EhaarmError(
                f"output folder {ascii(str(self.path))} is not UTF-8 text; the outputs record "
                "their folder's name in UTF-8 files: rename it"
            ) from None
        if self.path.exists() and not self.path.is_dir():
            raise EhaarmError(f"output folder {str(self.path)!r} is a file; name a folder")
        check_writable(self.path, "output folder")
        for what, given in (inputs or {}).items():
            entry = None if given is None else self._entry_of(given)
            if entry is not None and self._ours(entry):
                raise EhaarmError(
                    f"{what} {str(given)!r} is in the output folder {str(self.path)!r} under "
                    f"{entry!r}, a name ehaarm {command} writes there: the command would "
                    "destroy its own input; move the file out of the folder, or name another "
                    "folder"
                )
        self.listed = self._read_manifest()
        self.fresh = self.listed is None  # no manifest before this command
        if overwrite:
            return
        entries = self._entries()
        if self.listed is None:
            if entries:
                raise EhaarmError(
                    f"{str(self.path)!r} holds files that ehaarm {command} did not write "
                    f"({_some(entries)}); name a new or empty folder, or pass --overwrite to "
                    "write beside them (files of the names it writes are replaced)"
                )
            return
        owner, listed = self.listed
        if owner != command:
            raise EhaarmError(
                f"{str(self.path)!r} holds the outputs of ehaarm {owner}; name another folder "
                "(or pass --overwrite to write beside them)"
            )
        foreign = [
            e
            for e in entries
            if self._ours(e) and not any(fnmatch.fnmatchcase(e, n) for n in listed)
        ]
        if foreign:
            raise EhaarmError(
                f"{str(self.path)!r} holds {_some(foreign)}, which ehaarm {command} would "
                "write over but did not write; move it away, or pass --overwrite"
            )

    def _entries(self) -> list[str]:
        """The folder's entries but the manifest and the temporary files of :func:`write_all`
        (``.NAME.*.tmp``), sorted."""
        if not self.path.is_dir():
            return []
        return sorted(
            e
            for e in os.listdir(self.path)
            if e != MANIFEST and not (e.startswith(".") and e.endswith(".tmp"))
        )

    def _entry_of(self, path) -> str | None:
        """The folder's entry that holds ``path`` (the file itself, or the subfolder it is
        in), links resolved; None for a path outside the folder."""
        rel = os.path.relpath(os.path.realpath(path), os.path.realpath(self.path))
        first = Path(rel).parts[0] if rel != "." else ".."
        return None if first == ".." else first

    def _ours(self, entry: str) -> bool:
        return any(fnmatch.fnmatchcase(entry, n) for n in self.names)

    def _read_manifest(self):
        """(command, set of names) of the folder's manifest, or None without one."""
        mpath = self.path / MANIFEST
        if not mpath.exists():
            return None
        doc = read_json(mpath, "manifest")
        ok = (
            isinstance(doc, dict)
            and doc.get("schema_version") == 1
            and isinstance(doc.get("command"), str)
            and isinstance(doc.get("files"), list)
            and all(isinstance(f, str) for f in doc["files"])
        )
        if not ok:
            raise EhaarmError(
                f"manifest {str(mpath)!r} is not one ehaarm wrote (it needs schema_version 1, "
                "a command and a list of files); restore it, or name another folder"
            )
        return doc["command"], set(doc["files"])

    def record(self) -> None:
        """Make the folder and write its manifest: this command's names, with those an
        earlier run of the same command listed."""
        self.path.mkdir(parents=True, exist_ok=True)
        before = self.listed[1] if self.listed and self.listed[0] == self.command else set()
        files = before | set(self.names)
        if self.listed != (self.command, files):  # (an unchanged manifest is not rewritten)
            doc = {"schema_version": 1, "command": self.command, "files": sorted(files)}
            atomic_write_text(self.path / MANIFEST, json_text(doc))
            self.listed = (self.command, files)

    def remove_if_alone(self) -> None:
        """Remove the manifest this command wrote where nothing else is in the folder (the
        command was refused or failed before its first output file)."""
        if self.fresh and self.path.is_dir() and not self._entries():
            (self.path / MANIFEST).unlink(missing_ok=True)


def _some(entries: list[str]) -> str:
    shown = ", ".join(repr(e) for e in entries[:3])
    return shown + (f" and {len(entries) - 3} more" if len(entries) > 3 else "")
