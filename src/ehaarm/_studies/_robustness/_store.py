"""A sweep's files and its resumable run. In ``--out``: ``sweep.json`` (the settings;
``--resume`` refuses a folder whose settings differ), ``chunks/<controller>_<k>.npz``
(chunk k: sample indices, factors, status and metrics, written atomically and bound to the
settings by their digest, with the controller, the chunk index and the id of the run that
wrote it), ``run-<p>.lock`` while process p of a run writes into the folder, and at the end
``results_<controller>.npz`` (all samples, in index order), ``summary.txt`` /
``summary.json`` and the plots ``dist.png`` and ``drivers.png``."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import shutil
import socket
import sys
import time
import uuid
from pathlib import Path

import jax
import numpy as np

from ..._errors import EhaarmError, SpecError, fault_point
from ..._errors import template_text as _text
from ..._io import (
    FORMAT_VERSIONS,
    OutputFolder,
    atomic_write_text,
    json_text,
    load_npz,
    read_json,
    save_npz,
)
from ..._simulate import METRIC_FIELDS
from ._config import SweepConfig
from ._sampling import sample_factors
from ._stats import DEFAULT_CONFIDENCE, check_confidence
from ._summary import summarize, write_outputs
from ._workers import make_runner


# ----------------------------------------------------------------------------- files
def _chunk_path(out: Path, ctrl: str, k: int) -> Path:
    return out / "chunks" / f"{ctrl}_{k:06d}.npz"


def comparable_settings(settings: dict) -> dict:
    """A sweep's recorded settings as they compare with a :class:`SweepConfig`'s: its W(0)
    file by the absolute path (a folder written before the path was kept absolute holds it
    as it was typed, relative to the folder the sweep ran in)."""
    w0 = settings.get("w0")
    return {**settings, "w0": os.path.abspath(w0)} if isinstance(w0, str) else settings


def settings_digest(settings: dict) -> str:
    """SHA-256 of the settings' canonical JSON: what every chunk file is bound to."""

    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()


def _read_chunk(path: Path, cfg: SweepConfig, k: int, name: str, digest: str) -> dict | None:
    """A finished chunk's arrays, or None if the file is missing or unreadable (it is then
    recomputed). A readable chunk that another sweep, controller or chunk index wrote is
    refused: reusing it would return another sweep's numbers under these settings."""

    if not path.is_file():
        return None
    try:
        arrays, meta = load_npz(path, "sweep chunk")
    except EhaarmError:
        return None
    found = (meta.get("settings_digest"), meta.get("controller"), meta.get("chunk"))
    if found != (digest, name, k):
        if found[0] == digest:  # this sweep's chunk under another chunk's name
            what = f"this sweep's {found[1]} chunk {found[2]}: it was renamed or moved"
        else:
            what = (
                f"{found[1]} chunk {found[2]} of another sweep (settings {str(found[0])[:12]}..., "
                f"this sweep's {digest[:12]}...)"
            )
        raise EhaarmError(
            f"chunk file {str(path)!r} should hold {name} chunk {k} and holds {what}; restore "
            "the folder's chunks, or remove that file to have it recomputed"
        )
    if not np.array_equal(arrays.get("index"), cfg.chunk_indices(k)):
        raise EhaarmError(
            f"chunk file {str(path)!r} says it is {name} chunk {k} of this sweep but holds "
            "other samples' indices: it was edited or damaged; remove it (--resume then "
            "recomputes it)"
        )
    return arrays if _chunk_whole(arrays, len(arrays["index"]), len(cfg.vary.names)) else None


# The arrays of a chunk file besides the metrics: the samples' indices and factors, and each
# rollout's status and stop time.
CHUNK_KEYS = ("index", "factors", "status", "t_stop", *METRIC_FIELDS)


def _chunk_whole(arrays: dict, n: int, n_vary: int) -> bool:
    """Whether a chunk of ``n`` samples has exactly :data:`CHUNK_KEYS`, each a real array of
    n rows (the factors n x the varied parameters): a chunk damaged in any other way is
    recomputed."""

    if set(arrays) != set(CHUNK_KEYS):
        return False
    for key, a in arrays.items():
        if a.dtype.kind not in "biuf" or a.ndim < 1 or a.shape[0] != n:
            return False
        if key != "factors" and a.shape[1:] not in ((), (2,)):  # per sample, or per joint
            return False
    return arrays["factors"].shape == (n, n_vary)


class RunLock:
    """Process ``index``'s claim on a sweep folder: ``run-<index>.lock``, created
    exclusively and holding the run id, host, pid and start time, removed when the run ends.
    A second, independent sweep started into the same folder (the processes of one
    distributed run have distinct indices, so they never collide) is refused while the first
    runs. A lock left by a killed run on this host (its pid is gone) is taken over; a lock
    from another host cannot be checked, and the message says how to clear it."""

    def __init__(self, out: Path, index: int):

        self.path = out / f"run-{index}.lock"
        self.run_id = uuid.uuid4().hex[:16]
        self.doc = {
            "run_id": self.run_id,
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "process_index": index,
        }

    def _stale(self) -> bool:

        held = self._held()
        try:
            host, pid = held["host"], int(held["pid"])
        except (KeyError, TypeError, ValueError):
            return False  # being written, or not ours to judge: treat as held
        if host != socket.gethostname():
            return False
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False

    def __enter__(self):

        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                if self._stale():
                    self.path.unlink(missing_ok=True)
                    continue
                held = self._held()
                who = (
                    f"run {held.get('run_id')}, pid {held.get('pid')} on "
                    f"{held.get('host')}, started {held.get('started')}"
                    if held
                    else "a run that is starting"
                )
                raise EhaarmError(
                    f"another sweep ({who}) is writing into {str(self.path.parent)!r}; wait "
                    f"for it to end, use another --out, or, if it is no longer running, "
                    f"remove {str(self.path)!r}"
                ) from None
            with os.fdopen(fd, "w") as f:
                f.write(json.dumps(self.doc))
            return self
        raise EhaarmError(f"cannot take the lock {str(self.path)!r}; remove it and retry")

    def _held(self) -> dict:
        """The lock file's record, or {} where it cannot be read (being written, damaged)."""
        try:
            held = read_json(self.path, "lock file", max_bytes=2**16)
        except (EhaarmError, OSError):
            return {}
        return held if isinstance(held, dict) else {}

    def __exit__(self, *exc):
        held = self._held()
        if held.get("run_id") == self.run_id:
            self.path.unlink(missing_ok=True)
        return False


class _Progress:
    """A progress bar over chunks on stderr, with rate and ETA (no dependency)."""

    def __init__(self, total_chunks: int, total_samples: int, label: str, stream=None):
        self.total, self.samples, self.label = total_chunks, total_samples, label
        self.stream = sys.stderr if stream is None else stream
        self.done = self.done_samples = 0
        self.t0 = time.perf_counter()
        self.tty = getattr(self.stream, "isatty", lambda: False)()

    def update(self, chunks: int, samples: int, skipped: bool = False):
        self.done += chunks
        if not skipped:
            self.done_samples += samples
        else:
            self.samples -= samples
        el = time.perf_counter() - self.t0
        rate = self.done_samples / el if el > 0 else 0.0
        left = max(self.samples - self.done_samples, 0)
        eta = left / rate if rate > 0 else float("nan")
        width = 24
        fill = int(width * self.done / max(self.total, 1))
        line = (
            f"{self.label} [{'#' * fill}{'-' * (width - fill)}] {self.done}/{self.total} chunks, "
            f"{rate:.1f} rollouts/s, ETA {_fmt_s(eta)}"
        )
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        if self.tty and self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "--"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def owned_chunks(n_chunks: int, process_index: int, process_count: int) -> list[int]:
    """Chunks of one process: k % process_count == process_index."""
    return [k for k in range(n_chunks) if k % process_count == process_index]


# The entries a sweep writes into its folder (the sweep guide lists them).
SWEEP_FILES = (
    "sweep.json",
    "chunks",
    "run-*.lock",
    "results_*.npz",
    "results.parquet",
    "summary.json",
    "summary.txt",
    "failures.json",
    "failures.png",
    "sobol.json",
    "sobol.png",
    "dist.png",
    "drivers.png",
)
"""The names (``fnmatch`` patterns) a sweep writes into its folder, which its manifest
(:class:`~ehaarm.OutputFolder`) lists."""


def read_sweep_settings(out, *, digest: bool = False):
    """The settings (a dict) that the sweep in folder ``out`` recorded in its ``sweep.json``,
    and with ``digest`` their recorded digest too; a file that is not a sweep's settings
    (not strict JSON, not an object with an object ``settings`` and a string
    ``settings_digest``) is refused with one line that says how to go on."""
    spath = Path(out) / "sweep.json"
    try:
        doc = read_json(spath, "settings file")
    except EhaarmError as err:
        raise EhaarmError(
            f"{err}; so its chunk files cannot be checked: restore it, or remove the folder's "
            "chunks and sweep.json to start afresh"
        ) from None
    settings = doc.get("settings") if isinstance(doc, dict) else None
    recorded = doc.get("settings_digest") if isinstance(doc, dict) else None
    if not isinstance(settings, dict) or (digest and not isinstance(recorded, str)):
        raise EhaarmError(
            f"{str(spath)!r} is not a sweep's settings file (it needs an object 'settings'"
            + (" and a string 'settings_digest'" if digest else "")
            + "); restore it, or remove the folder's chunks and sweep.json to start afresh"
        )
    version = doc.get("schema_version")
    if version != FORMAT_VERSIONS["sweep chunk"]:
        raise EhaarmError(
            f"{str(spath)!r} has schema_version {version!r}; this ehaarm reads sweeps of "
            f"version {FORMAT_VERSIONS['sweep chunk']} (a sweep of another version: run it "
            "with the ehaarm that made it, or sweep again)"
        )
    return (settings, recorded) if digest else settings


def _check_disk(cfg: SweepConfig, out: Path) -> None:
    """Refuse a sweep whose files would not fit on the disk of ``out``: per sample and
    controller a chunk row (the metrics, two of them per joint, the factors, index, status
    and stop time, 8 bytes each), written again in results_*.npz and the Parquet table."""
    per_sample = 3 * 8 * (2 * len(CHUNK_KEYS) + len(cfg.vary.names))
    need = per_sample * cfg.samples * len(cfg.labels)
    where = next(d for d in (out, *out.parents) if d.exists())
    free = shutil.disk_usage(where).free
    if need > free:
        raise SpecError(
            "samples",
            f"{{samples}} {cfg.samples} x {len(cfg.labels)} controller(s) write about "
            f"{need / 1e9:.3g} GB, more than the {free / 1e9:.3g} GB free on the disk of "
            f"{_text(repr(str(where)))}; use fewer {{samples}} or another disk",
        )


def run_sweep(
    cfg: SweepConfig,
    out,
    *,
    resume: bool = False,
    overwrite: bool = False,
    process_index: int = 0,
    process_count: int = 1,
    progress: bool = True,
    wait_s: float = 24 * 3600.0,
    devices=None,
    workers: int = 0,
    log=None,
    confidence: float = DEFAULT_CONFIDENCE,
    inputs=None,
) -> dict | None:
    """Run (or resume) a sweep into folder ``out``; returns the summary (process 0) or None.

    Each chunk of each controller is computed as one sharded batch and written atomically to
    its own file; with ``resume`` finished chunks are skipped. Memory is bounded by the chunk
    size: a chunk's metrics go to disk before the next chunk starts. With ``workers`` > 0
    the blocks run in that many pinned worker processes (:class:`~ehaarm.sweep.ProcessRunner`)
    instead of on ``devices``. ``confidence`` is the level of the summary's intervals (a
    report setting: it does not change a chunk).

    The folder must be new or empty, or hold a sweep (its manifest says so); a folder with
    other files is refused unless ``overwrite`` (:class:`~ehaarm.OutputFolder`), and so is
    an input file inside it under a name the sweep writes (``inputs``: {name: path} of the
    files the caller read; default: the W(0) file ``cfg.w0``)."""
    check_confidence(confidence)
    log = (lambda msg: print(msg, file=sys.stderr)) if log is None else log
    out = Path(out)
    inputs = {"w0": cfg.w0} if inputs is None else inputs
    folder = OutputFolder(out, "sweep", SWEEP_FILES, overwrite=overwrite, inputs=inputs)
    _check_disk(cfg, out)
    cfg.check_controllers()  # bad W(0), gains or start: refuse before anything is written
    note = cfg.gains_note()  # (said once the folder's checks have passed)
    made = [d for d in (out, *out.parents) if not d.exists()]
    try:
        folder.record()
        with RunLock(out, process_index) as lock:
            return _run_locked(
                cfg,
                out,
                lock.run_id,
                resume,
                process_index,
                process_count,
                progress,
                wait_s,
                devices,
                workers,
                log,
                confidence,
                note,
            )
    finally:
        folder.remove_if_alone()
        for d in made:  # a run refused or failed before its first file leaves no folders
            with contextlib.suppress(OSError):
                d.rmdir()


def _run_locked(
    cfg,
    out,
    run_id,
    resume,
    process_index,
    process_count,
    progress,
    wait_s,
    devices,
    workers,
    log,
    confidence,
    note=None,
):

    # Chunks computed in worker processes and in this process are not bitwise alike
    # (another compiled program), so the compute mode is part of the settings.
    spath = out / "sweep.json"
    old = read_sweep_settings(out) if spath.exists() else None
    if resume and old is not None and cfg.block is None:
        # the default blocks on --resume: the folder's own (those of an earlier default)
        # (a record that is no block leaves the default, and the settings' check refuses)
        with contextlib.suppress(EhaarmError):
            cfg = dataclasses.replace(cfg, block=old.get("block"))
    settings = json.loads(json.dumps({**cfg.to_dict(), "compute": compute_mode(devices, workers)}))
    digest = settings_digest(settings)
    created = False
    if old is not None:
        same = comparable_settings(old) == settings
        if same:  # (the record as it is: its chunks carry its digest)
            settings, digest = old, settings_digest(old)
        # Processes > 0 of a multi-process sweep find the settings file that process 0 of
        # the same run has just written: same settings are expected there, not a refusal.
        if not resume and not (process_index > 0 and same):
            raise EhaarmError(
                f"{str(out)!r} already holds a sweep; pass --resume to continue it "
                "or choose another --out"
            )
        if not same:
            keys = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
            raise EhaarmError(
                f"{'--resume: ' if resume else ''}the settings differ from those of the sweep "
                f"in {str(out)!r} in: {', '.join(keys)} (see its sweep.json); use the same "
                "settings or another --out"
            )
    else:
        if any((out / "chunks").glob("*.npz")):
            raise EhaarmError(
                f"{str(out)!r} holds chunk files but no sweep.json to check them against; "
                "restore sweep.json, or remove the chunks folder to start afresh"
            )
        if process_index == 0:
            doc = {
                "schema_version": FORMAT_VERSIONS["sweep chunk"],
                "settings": settings,
                "settings_digest": digest,
            }
            atomic_write_text(spath, json_text(doc))
            created = True
    if note:  # (after the folder's checks: a refusal stays one line)
        log(note)
    for line in accuracy_notes(cfg):
        log(line)
    mine = owned_chunks(cfg.n_chunks, process_index, process_count)
    try:
        for name in cfg.labels:
            _run_controller(
                cfg, name, out, mine, resume, progress, devices, workers, log, digest, run_id
            )
    except BaseException:
        # a sweep that failed before its first chunk leaves nothing behind
        if created and not any((out / "chunks").glob("*.npz")):
            spath.unlink(missing_ok=True)
        raise
    if process_index != 0:
        log(f"process {process_index}: my chunks are done; process 0 writes the summary")
        return None
    _wait_for_chunks(cfg, out, wait_s, log, digest)
    results = _load(out, cfg, digest)
    summary = summarize(
        results, cfg.vary.names, paper_sample=cfg.vary.paper_sample0, confidence=confidence
    )
    write_outputs(out, cfg, results, summary)
    return summary


def compute_mode(devices, workers: int) -> str:
    """How the blocks are computed, as recorded in the settings."""

    if workers > 0:
        return "cpu worker processes"
    devs = jax.local_devices() if devices is None else devices
    return f"{devs[0].platform} devices in one process"


def _run_controller(cfg, name, out, mine, resume, progress, devices, workers, log, digest, run_id):
    """The chunks ``mine`` of one controller; the runner is made at the first chunk to
    compute and closed at the end."""

    bar = (
        _Progress(len(mine), sum(len(cfg.chunk_indices(k)) for k in mine), name)
        if progress
        else None
    )
    with contextlib.ExitStack() as stack:
        runner = None
        for k in mine:
            path = _chunk_path(out, name, k)
            idx = cfg.chunk_indices(k)
            if resume and _read_chunk(path, cfg, k, name, digest) is not None:
                if bar:
                    bar.update(1, len(idx), skipped=True)
                continue
            if runner is None:
                runner = stack.enter_context(make_runner(cfg, name, devices, workers))
                tc = runner.compile()
                log(f"{name}: compiled in {tc:.1f} s on {runner.where}")
            factors = sample_factors(cfg.vary, cfg.seed, idx)
            res = runner(factors, idx)
            fault_point("chunk-before-write")
            save_npz(
                path,
                {"index": idx, "factors": factors, **res},
                {"chunk": k, "controller": name, "settings_digest": digest, "run_id": run_id},
                "sweep chunk",
            )
            fault_point("chunk-after-write")
            if bar:
                bar.update(1, len(idx))


def _wait_for_chunks(cfg: SweepConfig, out: Path, wait_s: float, log, digest: str) -> None:
    t0 = time.perf_counter()
    told = False
    while True:
        missing = [
            (c, k)
            for c in cfg.labels
            for k in range(cfg.n_chunks)
            if _read_chunk(_chunk_path(out, c, k), cfg, k, c, digest) is None
        ]
        if not missing:
            return
        if time.perf_counter() - t0 > wait_s:
            raise EhaarmError(
                f"{len(missing)} chunk files are missing in {str(out)!r} "
                f"(first: {missing[0][0]} chunk {missing[0][1]}); rerun with --resume"
            )
        if not told:
            log(f"waiting for {len(missing)} chunk files from the other processes")
            told = True
        time.sleep(2.0)


def load_results(out, cfg: SweepConfig) -> dict:
    """{controller: {field: array over all samples in index order}} from the chunk files of
    the sweep in ``out``, which must have been run with ``cfg``; refuses gaps, duplicates
    and chunks of other sweeps."""
    out = Path(out)
    if not (out / "sweep.json").is_file():
        raise EhaarmError(f"{str(out)!r} holds no sweep.json: not a sweep folder")
    settings, digest = read_sweep_settings(out, digest=True)
    mine = json.loads(json.dumps(cfg.to_dict()))
    if settings_digest(settings) != digest:
        raise EhaarmError(
            f"the settings in {str(out / 'sweep.json')!r} do not match their recorded digest: "
            "the file was edited or damaged; restore it"
        )
    theirs = comparable_settings({k: v for k, v in settings.items() if k != "compute"})
    if theirs != mine:
        raise EhaarmError(f"the sweep in {str(out)!r} was run with other settings than these")
    return _load(out, cfg, digest)


def _load(out: Path, cfg: SweepConfig, digest: str) -> dict:
    results = {}
    for name in cfg.labels:
        parts = []
        for k in range(cfg.n_chunks):
            a = _read_chunk(_chunk_path(out, name, k), cfg, k, name, digest)
            if a is None:
                raise EhaarmError(
                    f"chunk {k} of {name} is missing or damaged in {str(out)!r}: the sweep is "
                    "unfinished; resume it (ehaarm sweep --resume, its settings and --out) to "
                    "compute that chunk"
                )
            parts.append(a)
        merged = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        if not np.array_equal(merged["index"], np.arange(cfg.samples)):
            raise EhaarmError(f"{name}: sample indices are not exactly 0..{cfg.samples - 1}")
        results[name] = merged
    return results


def accuracy_notes(cfg: SweepConfig) -> list[str]:
    """Notes on samples that the fixed step follows less well than the adaptive path, to be
    checked there (printed before a sweep runs)."""
    notes = []
    delayed = bool(cfg.delay) or "delay" in cfg.vary.names
    if delayed and cfg.scenario_obj.sample_period is None:
        notes.append(
            "note: under continuous control the command delay is a Padé state, which the fixed "
            "step follows only roughly where a law chatters on its rails (its integral of u^2 "
            "3-16 % off the adaptive path's at 3-12 steps per delay; docs/model.md); check "
            "such samples with ehaarm simulate --from-sweep ... --engine adaptive"
        )
    # a built-in TBC compensates at alpha1; only a user's instance can hold the printed form
    printed = []
    for lab, c in zip(cfg.labels, cfg.controllers):
        model = getattr(c[1] if isinstance(c, tuple) else c, "model", None)
        if getattr(model, "friction_at", None) == "qdot":
            printed.append(lab)
    if printed and cfg.end_stops:
        notes.append(
            f"note: {', '.join(printed)} compensates the friction at qdot, as (21) prints it; "
            "where that law presses a joint into its end stop the fixed step resolves it less "
            "well (whole-run RMS error up to 2 deg off float64 RK4; docs/performance.md): "
            "check such samples on the adaptive path (ehaarm.simulate)"
        )
    return notes
