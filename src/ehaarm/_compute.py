"""Compute resources, in one place: the cores this process may use, a pool of threads for
independent runs, pinned worker processes (one per core, one JAX CPU device each), the CPU
device and worker counts of the command line, XLA's CPU options, compiled programs kept
across processes (:func:`compile_kept`), and several hosts (``jax.distributed``)."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import hashlib
import importlib.metadata
import io
import multiprocessing
import os
import pickle
import signal
import tempfile
import threading
import time
import zlib
from pathlib import Path

import equinox as eqx
import jax
import numpy as np
from jax.experimental import serialize_executable

from ._errors import EhaarmError, EhaarmFault, fault_point, parse_int


# ----------------------------------------------------------------------------- cores and threads
def available_cores() -> list[int]:
    """The cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def run_threads() -> int:
    """How many runs :func:`run_many` keeps in flight: one per core, at most 4."""
    return max(1, min(4, len(available_cores())))


def run_many(jobs: list, *, threads: int | None = None, on_done=None, programs=None) -> list:
    """Call each of ``jobs`` (functions of no arguments, e.g. an :func:`ehaarm.run_scenario`) on a pool of
    ``threads`` (default :func:`run_threads`) and return their results in the order of
    ``jobs``. XLA compiles and runs outside Python's lock (tracing holds it), so runs of
    different programs overlap; runs of one program share one compilation (the
    scenario run's compile cache), and each result is what the job gives alone.
    ``programs``: per job, the key of its compiled program (:func:`ehaarm._simulate.program_key`);
    the first job of each key then starts before the others, so that no thread waits for
    another one's compilation while a program is still to be built (an order only: the
    results are the same in any order). ``on_done(index, result)`` is called in this thread
    as each job finishes. The first error raised by a job is raised here, after the jobs
    already started have finished (none is started after it)."""
    threads = run_threads() if threads is None else threads
    results: list = [None] * len(jobs)
    order = list(range(len(jobs)))
    if programs is not None:
        first: dict = {}
        for i, key in enumerate(programs):
            first.setdefault(key, i)
        starts = set(first.values())
        order.sort(key=lambda i: (i not in starts, i))
    with concurrent.futures.ThreadPoolExecutor(max_workers=threads) as pool:
        pending = {pool.submit(jobs[i]): i for i in order}
        try:
            for future in concurrent.futures.as_completed(pending):
                i = pending[future]
                results[i] = future.result()
                if on_done is not None:
                    on_done(i, results[i])
        except BaseException:
            pool.shutdown(cancel_futures=True)
            raise
    return results


# ----------------------------------------------------------------------------- worker processes
def _exit_with(parent: int) -> None:
    """End this worker process within a fifth of a second of its parent's death (a parent
    killed with SIGKILL closes no pipe until its worker next reads it; a worker in the middle
    of a long block would otherwise run on): a thread watches the parent's pid."""

    def watch():
        while os.getppid() == parent:
            time.sleep(0.2)
        os._exit(1)

    threading.Thread(target=watch, name="ehaarm-parent-watch", daemon=True).start()


def _worker_main(conn, core, factory_bytes, jax_options, parent=None):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops its workers
    if parent is not None:
        _exit_with(parent)
    try:
        if core is not None and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {core})  # before JAX sizes its thread pool
        flags = os.environ.get("XLA_FLAGS", "").split()
        os.environ["XLA_FLAGS"] = " ".join(
            f for f in flags if "xla_force_host_platform_device_count" not in f
        )

        jax.config.update("jax_platforms", "cpu")
        jax.config.update("jax_num_cpu_devices", 1)
        for key, value in jax_options.items():
            jax.config.update(key, value)
        # the work's definition (a user's controller among it, with its arrays) is
        # unpickled only now: unpickling a JAX array would start JAX before it is configured
        runner = pickle.loads(factory_bytes)(jax.devices("cpu")[:1])
        conn.send(("ready", runner.compile()))
        while True:
            fault_point("worker-wait")
            payload = conn.recv()
            if payload is None:
                return
            fault_point("worker-compute")
            conn.send(("ok", runner(payload)))
    except EOFError:  # the parent is gone
        return
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which raises
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        except (BrokenPipeError, OSError):
            pass


class WorkerPool:
    """``workers`` processes, each pinned to its core with one JAX CPU device, each running
    ``factory(devices)``: an object with ``compile()`` (its wall time [s]) and a call on a
    payload (numpy in, numpy out). ``send(w, payload)`` / ``receive(w)``, in order per
    worker. ``what`` names the work in errors, ``rerun`` says how to continue."""

    def __init__(self, factory, workers: int, *, what: str, rerun: str, cores=None):

        if workers < 1:
            raise EhaarmError(f"need at least one worker process, got {workers}")
        self.workers, self.what, self.rerun = workers, what, rerun
        cores = available_cores() if cores is None else cores
        jax_options = {
            k: getattr(jax.config, k)
            for k in ("jax_enable_x64", "jax_compilation_cache_dir")
            if getattr(jax.config, k, None) is not None
        }
        factory_bytes = pickle.dumps(factory)  # the work itself travels, not a name
        ctx = multiprocessing.get_context("spawn")
        self._conns, self._procs = [], []
        for w in range(workers):
            parent, child = ctx.Pipe()
            core = cores[w] if len(cores) >= workers else None  # else leave them unpinned
            proc = ctx.Process(
                target=_worker_main,
                args=(child, core, factory_bytes, jax_options, os.getpid()),
                daemon=True,
                name=f"ehaarm-{what.replace(' ', '-')}-{w}",
            )
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        self._compile_s = None
        self._t0 = time.perf_counter()

    def receive(self, w: int):
        try:
            kind, payload = self._conns[w].recv()
        except (EOFError, OSError):
            self._died()
        if kind == "error":
            self.close()
            raise EhaarmFault(f"{self.what} worker failed: {payload}; {self.rerun}")
        return payload

    def send(self, w: int, payload) -> None:
        try:
            self._conns[w].send(payload)
        except OSError:  # BrokenPipeError, ConnectionResetError: the worker is gone
            self._died()

    def _died(self):
        self.close()
        raise EhaarmFault(
            f"a {self.what} worker process died (out of memory or killed?); {self.rerun}"
        ) from None

    def compile(self) -> float:
        """Wait until every worker has compiled its programs; the wall time since the
        workers started [s] (0 if already compiled)."""
        if self._compile_s is not None:
            return 0.0
        for w in range(self.workers):
            self.receive(w)
        self._compile_s = time.perf_counter() - self._t0
        return self._compile_s

    def close(self) -> None:
        for conn in self._conns:
            try:
                conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        self._conns, self._procs = [], []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ----------------------------------------------------------------------------- programs kept on disk
# A compiled program is kept in the persistent compilation cache's folder as a serialized
# executable, so that a later process loads it instead of tracing, lowering and compiling
# again (JAX's own cache skips only the last of the three). Its key is the program's
# description (what the caller says determines it: the structure and static values of its
# arguments) with everything else that shapes a traced program: this package's source, the
# versions of the libraries it traces through, JAX's configuration, XLA's flags and the
# devices. A program whose description cannot be written down from plain values (a user's
# class or function among its arguments) is not kept: only the process's own cache holds it.
PROGRAMS_FOLDER = "ehaarm-programs"
"""The subfolder of the compilation cache that holds the kept programs."""
PROGRAMS_MAX_BYTES = 1 << 30
"""The most the kept programs take on disk: past it, the least recently used are removed
(an edit of the source or a new library version leaves the old ones unused)."""

_TRACED_THROUGH = ("jax", "jaxlib", "equinox", "diffrax", "lineax", "optimistix", "numpy")
_PLAIN = (int, float, complex, str, bytes, bool, type(None), np.generic, np.dtype)


class _Probe(eqx.Module):
    pass


# equinox's "no wrapper fields" marker in a Module's flattened auxiliary data: a singleton
# that pickling would copy, so it is written by reference (an equality check guards this)
_EQX_MARKERS = tuple(jax.tree_util.tree_structure(_Probe()).node_data()[1])


_ROOT = Path(__file__).resolve().parent


def _source_files() -> list:
    return sorted(_ROOT.rglob("*.py"))


def _source_stamp() -> tuple:
    """Each source file's (path, modification time, size): a change means an edit."""
    out = []
    for path in _source_files():
        try:
            st = path.stat()
            out.append((str(path), st.st_mtime_ns, st.st_size))
        except OSError:
            out.append((str(path), None, None))
    return tuple(out)


def _digest_now() -> str:
    h = hashlib.sha256()
    for path in _source_files():
        h.update(str(path.relative_to(_ROOT)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


# The source as this process imported it: read when the package is imported, and a program
# is kept or loaded only while no file has changed since (an edit after the import would
# otherwise file the old code's programs under the new code's key).
_SOURCE_STAMP = _source_stamp()
_SOURCE_DIGEST = _digest_now()


def _source_digest() -> str:
    """SHA-256 of this package's Python source (every module that a program traces through),
    as imported."""
    return _SOURCE_DIGEST


def _source_unchanged() -> bool:
    return _source_stamp() == _SOURCE_STAMP


@functools.cache
def _host() -> tuple:
    """The host beside its devices: the cores this process may use (XLA splits its loops by
    them) and, on Linux, the CPU's feature flags (the code is compiled for them)."""
    flags = ""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((ln for ln in f if ln.startswith("flags")), "")
    except OSError:
        pass
    return (len(available_cores()), hashlib.sha256(flags.encode()).hexdigest()[:16])


@functools.cache
def _versions() -> tuple:
    out = []
    for name in _TRACED_THROUGH:
        try:
            out.append(f"{name}={importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            out.append(f"{name}=?")
    return tuple(out)


def _environment() -> str:
    """Everything beside the program's description that shapes its compiled form."""
    config = sorted(
        (k, repr(v))
        for k, v in jax.config.values.items()
        if not any(w in k for w in ("cache", "log", "explain"))
    )
    devices = [(d.platform, d.device_kind, d.client.platform_version) for d in jax.devices()]
    env = [(k, os.environ.get(k, "")) for k in ("XLA_FLAGS", "JAX_PLATFORMS")]
    # the error mode equinox fixed at its import (the variable may have changed since)
    on_error = getattr(getattr(eqx, "_config", None), "EQX_ON_ERROR", None)
    on_error = os.environ.get("EQX_ON_ERROR", "raise") if on_error is None else on_error
    x64 = bool(jax.config.jax_enable_x64)
    return repr((_source_digest(), _versions(), config, x64, devices, _host(), env, on_error))


def _ours(thing) -> bool:
    """Whether a type or a function is this package's (its source is in the key)."""
    return (getattr(thing, "__module__", None) or "").split(".")[0] == __name__.split(".")[0]


def _plain(v) -> bool:
    """Whether v's text determines it: a number, string, dtype, equinox's marker, a tuple of
    them, or a dataclass of this package made of them."""
    if isinstance(v, (tuple, list, frozenset)):
        return all(_plain(x) for x in v)
    if dataclasses.is_dataclass(v) and not isinstance(v, type) and _ours(type(v)):
        return all(_plain(getattr(v, f.name)) for f in dataclasses.fields(v))
    return isinstance(v, _PLAIN) or any(v is m for m in _EQX_MARKERS)


def _type_name(kind: type) -> str:
    return f"{kind.__module__}.{kind.__qualname__}"


def _plain_text(v) -> str:
    """v written out with the type of each part (every field of a dataclass, whatever its
    repr), so that two values of different programs never read the same."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        fields = ", ".join(
            f"{f.name}={_plain_text(getattr(v, f.name))}" for f in dataclasses.fields(v)
        )
        return f"{_type_name(type(v))}({fields})"
    if isinstance(v, (tuple, list, frozenset)):
        items = sorted(v, key=repr) if isinstance(v, frozenset) else v
        return f"{type(v).__name__}({', '.join(_plain_text(x) for x in items)})"
    if any(v is m for m in _EQX_MARKERS):
        return "equinox-marker"
    return f"{_type_name(type(v))}:{v!r}"


def _tree_text(tdef) -> str:
    """A tree structure written out: each node's type and auxiliary data (_plain_text)."""
    data = tdef.node_data()
    if data is None:
        return "*"
    kind, aux = data
    children = ", ".join(_tree_text(c) for c in tdef.children())
    return f"{_type_name(kind)}[{_plain_text(aux)}]({children})"


def _array_text(x) -> str:
    return f"{x.dtype}{list(x.shape)}" + ("w" if getattr(x, "weak_type", False) else "")


def plain_description(tree, values: bool = False) -> str | None:
    """A pytree's structure and non-array leaves written out as text, with the shapes and
    dtypes of its arrays (``values``: and a digest of their values, for arrays that a
    program holds as constants), or None where that text would not determine it: a node of
    a type outside this package and Python's containers, or a static value that is not a
    plain number, string, tuple or dataclass of them (a function, say, whose text is its
    address)."""

    def nodes_ok(tdef) -> bool:
        data = tdef.node_data()
        if data is not None:
            kind, aux = data
            if not (_ours(kind) or kind in (tuple, list, dict, type(None))) or not _plain(aux):
                return False
        return all(nodes_ok(c) for c in tdef.children())

    leaves, tdef = jax.tree_util.tree_flatten(tree)
    if not nodes_ok(tdef):
        return None
    out = []
    for x in leaves:
        if isinstance(x, (jax.Array, np.ndarray, np.generic, jax.ShapeDtypeStruct)):
            text = _array_text(x)
            if values and not isinstance(x, jax.ShapeDtypeStruct):
                text += ":" + hashlib.sha256(np.ascontiguousarray(x).tobytes()).hexdigest()
            out.append(text)
        elif _plain(x):
            out.append(_plain_text(x))
        else:
            return None
    return f"{_tree_text(tdef)} {out}"


class _TreePickler(pickle.Pickler):
    def persistent_id(self, obj):
        for i, m in enumerate(_EQX_MARKERS):
            if obj is m:
                return ("eqx-marker", i)
        return None


class _TreeUnpickler(pickle.Unpickler):
    def persistent_load(self, pid):
        if pid[0] == "eqx-marker":
            return _EQX_MARKERS[pid[1]]
        raise pickle.UnpicklingError(f"unknown reference {pid!r}")


def _dump_trees(trees) -> bytes:
    with io.BytesIO() as f:
        _TreePickler(f).dump(trees)
        return f.getvalue()


def _load_trees(data: bytes):
    return _TreeUnpickler(io.BytesIO(data)).load()


def programs_folder() -> Path | None:
    """Where the kept programs live: :data:`PROGRAMS_FOLDER` of JAX's compilation cache
    folder, None without one (then nothing is kept)."""
    cache = getattr(jax.config, "jax_compilation_cache_dir", None)
    return Path(cache) / PROGRAMS_FOLDER if cache else None


# JAX's persistent cache answers a compilation with an executable that it has read back, and
# such an executable, serialized again, lacks its code ("Function ... not found" when it
# runs): a program is kept only when this thread's compilation was a real one.
_JAX_CACHE_HITS = threading.local()


def _count_cache_hits(event: str, **_) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _JAX_CACHE_HITS.n = getattr(_JAX_CACHE_HITS, "n", 0) + 1


jax.monitoring.register_event_listener(_count_cache_hits)


def compile_kept(description: str | None, fn, args, compiler_options=None, device=None):
    """``jax.jit(fn)`` compiled for ``args`` (arrays or ``jax.ShapeDtypeStruct``), loaded
    from the kept programs where a process with the same source, libraries and configuration
    compiled the same function (by its module and qualified name) with the same
    ``description`` (what determines the program beside the function's code: see
    :func:`plain_description`; None: not kept), else traced, lowered, compiled and kept
    (``device``: the one device a program is compiled for, where it is not the default).
    Only this package's functions are kept: another's source is not part of the key. Returns (compiled, the seconds spent
    tracing and lowering, whether it was loaded). The program is named after its key, so
    that JAX's own cache holds it apart from the same function under another key. A kept
    file that cannot be read is compiled again and replaced; a program that cannot be
    serialized (one with host callbacks, say) is not kept. The files are executables: like
    JAX's own cache folder, the folder must be the user's own."""
    name = getattr(fn, "__name__", "program")
    # the function itself: its source is part of the key only where it is this package's
    identity = f"{getattr(fn, '__module__', None)}.{getattr(fn, '__qualname__', name)}"
    folder = programs_folder() if description is not None and _ours(fn) else None
    if folder is not None and not _source_unchanged():
        folder = None  # the source was edited since the import: keep and load nothing
    key = path = None
    if folder is not None:
        on = jax.devices()[0] if device is None else device
        where = (on.platform, on.id)
        avals = [_array_text(x) for x in jax.tree_util.tree_leaves(args)]
        key = f"{identity}\n{description}\n{avals}\n{_environment()}\n{compiler_options!r}\n{where}"
        digest = hashlib.sha256(key.encode()).hexdigest()
        path = folder / (digest[:40] + ".bin")
        loaded = _load_kept(path, key, device)
        if loaded is not None:
            return loaded, 0.0, True
        name = f"{name}_{digest[:12]}"

    def program(*a):
        return fn(*a)

    program.__name__ = program.__qualname__ = name
    t0 = time.perf_counter()
    lowered = jax.jit(program).lower(*args)
    traced = time.perf_counter() - t0
    hits = getattr(_JAX_CACHE_HITS, "n", 0)
    compiled = lowered.compile(compiler_options=compiler_options)
    if path is not None and getattr(_JAX_CACHE_HITS, "n", 0) == hits:
        _keep(path, key, compiled)
    return compiled, traced, False


class kept_jit:
    """``fn`` compiled as ``eqx.filter_jit`` would (its array leaves traced, every other leaf
    static), once per argument signature and process, also when several threads ask at
    once (the others wait for the first), and kept across processes where the arguments'
    description is plain (:func:`compile_kept`). ``fn``'s outputs are arrays. Calling it
    runs the program; :meth:`compiled` also says what building it cost."""

    def __init__(self, fn):
        functools.update_wrapper(self, fn)
        self._fn = fn
        self._programs: dict = {}  # signature -> Future of the function that runs it
        self._lock = threading.Lock()

    def __call__(self, *args):
        return self.compiled(*args)[0](*args)

    def clear(self) -> None:
        """Forget this process's programs (the kept ones stay)."""
        with self._lock:
            self._programs.clear()

    @staticmethod
    def _split(args) -> tuple:
        """(leaves, structure, which leaves are arrays, the other leaves) of ``args``."""
        leaves, tdef = jax.tree_util.tree_flatten(args)
        is_dyn = tuple(eqx.is_array(x) for x in leaves)
        return leaves, tdef, is_dyn, tuple(None if d else x for x, d in zip(leaves, is_dyn))

    @staticmethod
    def signature(*args) -> tuple:
        """What sets the program for ``args`` apart (equal signatures, one program): the
        arguments' structure, the shapes and places of their arrays, their other leaves, and
        JAX's contexts that shape a trace, as jax.jit's own cache keys on them."""
        return kept_jit._signature(*kept_jit._split(args))

    @staticmethod
    def _signature(leaves, tdef, is_dyn, static) -> tuple:
        shapes = tuple(_array_text(x) if d else None for x, d in zip(leaves, is_dyn))
        # (a program runs on the devices it was compiled for)
        placed = tuple(
            x.sharding if getattr(x, "committed", False) else None
            for x, d in zip(leaves, is_dyn)
            if d
        )
        contexts = tuple(
            getattr(jax.config, k, None)
            for k in ("jax_enable_x64", "jax_default_device", "jax_default_matmul_precision")
        )
        return (tdef, shapes, static, placed, contexts)

    def compiled(self, *args):
        """(a function of ``args``, seconds spent building or loading it in this call, the
        tracing and lowering part of them, whether it was loaded whole from the kept
        programs); 0, 0, False where this process had built it."""
        leaves, tdef, is_dyn, static = self._split(args)
        key = self._signature(leaves, tdef, is_dyn, static)
        placed = key[3]
        devices = {d for sh in placed if sh is not None for d in sh.device_set}
        device = next(iter(devices)) if len(devices) == 1 else None
        with self._lock:
            future = self._programs.get(key)
            mine = future is None
            if mine:
                future = self._programs[key] = concurrent.futures.Future()
        if not mine:
            return future.result(), 0.0, 0.0, False
        fn = self._fn

        def dynamic_only(dynamic):
            it = iter(dynamic)
            full = [next(it) if d else x for x, d in zip(static, is_dyn)]
            return fn(*jax.tree_util.tree_unflatten(tdef, full))

        # the function's name (the compile log's) and identity (the kept program's key)
        for attr in ("__name__", "__qualname__", "__module__"):
            setattr(dynamic_only, attr, getattr(fn, attr, "program"))
        dynamic = [x for x, d in zip(leaves, is_dyn) if d]
        t0 = time.perf_counter()
        try:
            program, traced, loaded = compile_kept(
                plain_description(args), dynamic_only, (dynamic,), device=device
            )
        except BaseException as exc:  # the next caller tries again; this one sees the error
            with self._lock:
                del self._programs[key]
            future.set_exception(exc)
            raise

        def call(*args):
            flat = jax.tree_util.tree_leaves(args)
            return program([x for x, d in zip(flat, is_dyn) if d])

        future.set_result(call)
        return call, time.perf_counter() - t0, traced, loaded


def _load_kept(path: Path, key: str, device=None):
    if not _source_unchanged():
        return None
    try:
        with open(path, "rb") as f:
            stored_key, executable, trees = pickle.loads(zlib.decompress(f.read()))
        if stored_key != key:  # a collision of the name's hash: not this program
            return None
        in_tree, out_tree = _load_trees(trees)
        device = jax.devices()[0] if device is None else device
        compiled = serialize_executable.deserialize_and_load(
            executable, in_tree, out_tree, backend=device.client, execution_devices=[device]
        )
        try:
            os.utime(path)  # used now: the last to be removed (_prune)
        except OSError:
            pass
        return compiled
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 - a damaged or stale file: compile again, replace it
        return None


def _keep(path: Path, key: str, compiled) -> None:
    if not _source_unchanged():
        return  # edited while this program was built: which source it holds is unknown
    try:
        shardings = jax.tree_util.tree_leaves((compiled.input_shardings, compiled.output_shardings))
        if any(len(s.device_set) != 1 for s in shardings):
            return  # a program over several devices: loaded on one, it would not run
        executable, in_tree, out_tree = serialize_executable.serialize(compiled)
        trees = _dump_trees((in_tree, out_tree))
        if _load_trees(trees) != (in_tree, out_tree):
            return  # a tree that does not survive pickling: not kept
        data = zlib.compress(pickle.dumps((key, executable, trees)), 6)
    except Exception:  # noqa: BLE001 - not serializable (host callbacks, constants): not kept
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".part")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)  # atomic: a reader sees the whole file or none
    except OSError:
        try:
            os.unlink(tmp)
        except (OSError, UnboundLocalError):
            pass
        return
    _prune(path.parent, PROGRAMS_MAX_BYTES)


def _prune(folder: Path, most: int) -> None:
    """Remove the least recently used kept programs until the folder holds at most ``most``
    bytes (another process may remove or replace a file meanwhile: that is no error)."""
    files = []
    for f in folder.glob("*.bin"):
        try:
            st = f.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, f))
    total = sum(size for _, size, _ in files)
    for _, size, f in sorted(files, key=lambda x: x[0]):
        if total <= most:
            break
        try:
            f.unlink()
        except OSError:
            pass
        total -= size


# ----------------------------------------------------------------------------- devices and hosts
def _count(text: str, least: int, what: str, expected: str, most: int) -> int:
    """An integer in [least, most] for an option that also takes "auto"."""
    try:
        n = parse_int(text, what)
    except EhaarmError:
        n = least - 1
    if n < least:
        raise EhaarmError(f"{what} expects 'auto' or {expected}, got {text!r}")
    if n > most:
        raise EhaarmError(
            f"{what} {n} is more than {most}, the most this host's {len(available_cores())} "
            "core(s) can use; give 'auto' or fewer"
        )
    return n


def set_cpu_devices(text: str) -> None:
    """One JAX CPU device per core ("auto") or N of them; before JAX starts its backends."""

    if text == "auto":
        if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
            return
        n = len(available_cores())
    else:
        n = _count(text, 1, "--cpu-devices", "a positive integer", 64 * len(available_cores()))
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # JAX already started in this process (e.g. called from Python)
        have = len(jax.devices("cpu"))
        if text != "auto" and have != n:
            raise EhaarmError(
                f"--cpu-devices {n}: JAX already runs with {have} CPU device(s) in this "
                "process; run ehaarm sweep in a fresh process"
            ) from None


def cpu_workers(text: str) -> int:
    """Worker processes for --cpu-workers: "auto" is one per core on a CPU-only host with
    2 or more cores, else 0 (the blocks run in this process)."""

    if text == "auto":
        cores = len(available_cores())
        return cores if cores >= 2 and jax.default_backend() == "cpu" else 0
    return _count(text, 0, "--cpu-workers", "an integer >= 0", 4 * len(available_cores()))


@functools.cache
def _host_has_avx512() -> bool:
    """Whether this host's CPU has AVX-512F (Linux: the flags in /proc/cpuinfo; elsewhere
    False)."""
    try:
        with open("/proc/cpuinfo") as f:
            return any(ln.startswith("flags") and " avx512f" in ln for ln in f)
    except OSError:
        return False


def cpu_compiler_options(device) -> dict:
    """XLA options of the block program, on a CPU:

    - no YNNPACK library fusions: they took the RBF features' small products and reductions
      (68 x 8 by 8 x 128) out of XLA's own fused loops, and one core ran the ANNC's stage at
      849 ns per sample with them against 675 ns without;
    - on a CPU with AVX-512, LLVM's preferred vector width at 512 bits instead of XLA's
      default of 256 (kept low for CPUs that slow their clock on 512-bit code): one pinned
      core ran the stage per sample in 478 against 592 ns (ANNC, results bitwise
      unchanged) and 96 against 104 ns (TBC), measured on an AMD EPYC with AVX-512.
    """
    if device.platform != "cpu":
        return {}
    options = {"xla_cpu_experimental_ynn_fusion_type": ""}
    if _host_has_avx512():
        options["xla_cpu_prefer_vector_width"] = 512
    return options


def init_distributed(coordinator: str | None, num_processes: int | None, process_id: int | None):
    """(process_index, process_count). With a coordinator, through jax.distributed
    (``auto``: let JAX detect the cluster); without one, an explicit manual slice."""
    if coordinator:
        if coordinator == "auto":
            jax.distributed.initialize()
        else:
            jax.distributed.initialize(
                coordinator_address=coordinator, num_processes=num_processes, process_id=process_id
            )
        return jax.process_index(), jax.process_count()
    count = 1 if num_processes is None else num_processes
    index = 0 if process_id is None else process_id
    if count < 1 or not 0 <= index < count:
        raise EhaarmError(f"--process-id must be in [0, --num-processes), got {index} of {count}")
    return index, count
