"""Sweep blocks in local worker processes, one per CPU core, each pinned to its core.

Why processes: in one process, XLA's CPU devices share one intra-op thread pool, and the
executor of a loop body runs its independent kernels concurrently on that pool. The
sweep's kernels are small (a block of 128 samples), so on a 2-core host two devices in one
process ran at 0.7x of the sum of two pinned cores, and one unpinned device at a quarter
of a pinned one (TBC, per sample and stage: 448 ns unpinned against 107 ns pinned). A
worker process pinned to one core with a single JAX CPU device runs its kernels inline.

Each worker builds the same single-device block program as
:class:`BatchRunner`, so a sample's result is the same bitwise whichever
worker computes it and however many workers there are.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import pickle
import signal
import time

import numpy as np

from ..._errors import EhaarmError, EhaarmFault, fault_point
from ..._simulate._run import available_cores
from ._runner import BatchRunner, pad_rows


def _worker_main(conn, core, factory_bytes, jax_options):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops its workers
    try:
        if core is not None and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {core})  # before JAX sizes its thread pool
        flags = os.environ.get("XLA_FLAGS", "").split()
        os.environ["XLA_FLAGS"] = " ".join(
            f for f in flags if "xla_force_host_platform_device_count" not in f
        )
        import jax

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
        import jax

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
                args=(child, core, factory_bytes, jax_options),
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


def _block_runner(cfg, name, trajectory, devices):
    return BatchRunner(cfg, name, devices, trajectory)


class ProcessRunner:
    """:class:`BatchRunner`'s interface over ``workers`` pinned processes.

    A batch is padded to whole blocks per worker, cut into one contiguous slice per worker,
    and each worker runs its slice on its single device."""

    def __init__(
        self,
        cfg,
        controller_name: str,
        workers: int,
        cores: list[int] | None = None,
        trajectory: bool = False,
    ):
        self.cfg, self.name, self.workers = cfg, controller_name, workers
        self._pool = WorkerPool(
            functools.partial(_block_runner, cfg, controller_name, trajectory),
            workers,
            what=f"{controller_name} sweep",
            rerun="the chunk files written so far, if any, are kept: rerun the command "
            "(with --resume if the folder holds a sweep.json) to continue",
            cores=cores,
        )

    @property
    def where(self) -> str:
        return f"{self.workers} worker process(es)"

    @property
    def group_size(self) -> int:
        return self.workers * self.cfg.block

    def padded(self, n: int) -> int:
        g = self.group_size
        return -(-n // g) * g

    def compile(self) -> float:
        """Wait until every worker has compiled its block program; the wall time since the
        workers started [s] (0 if already compiled)."""
        return self._pool.compile()

    def __call__(self, factors: np.ndarray, indices=None) -> dict:
        self.compile()
        n = factors.shape[0]
        m = self.padded(n)
        pad = pad_rows(factors, m)
        ipad = None if indices is None else pad_rows(np.asarray(indices, np.uint32), m)
        per = m // self.workers
        for w in range(self.workers):
            cut = slice(w * per, (w + 1) * per)
            rows = np.ascontiguousarray(pad[cut])
            self._pool.send(w, (rows, None if ipad is None else np.ascontiguousarray(ipad[cut])))
        outs = [self._pool.receive(w) for w in range(self.workers)]
        return {k: np.concatenate([o[k] for o in outs])[:n] for k in outs[0]}

    def close(self) -> None:
        self._pool.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def make_runner(cfg, name: str, devices=None, workers: int = 0, trajectory: bool = False):
    """The block runner of one controller, as a context manager: ``workers`` pinned worker
    processes (:class:`ProcessRunner`) or, with 0, :class:`BatchRunner` on ``devices`` in
    this process; with ``trajectory`` its results hold the save grid too."""
    if workers > 0:
        return ProcessRunner(cfg, name, workers, trajectory=trajectory)
    return BatchRunner(cfg, name, devices, trajectory)


def _count(text: str, least: int, what: str, expected: str) -> int:
    """An integer >= least for an option that also takes "auto"."""
    try:
        n = int(text)
    except ValueError:
        n = least - 1
    if n < least:
        raise EhaarmError(f"{what} expects 'auto' or {expected}, got {text!r}")
    return n


def set_cpu_devices(text: str) -> None:
    """One JAX CPU device per core ("auto") or N of them; before JAX starts its backends."""
    import jax

    if text == "auto":
        if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
            return
        n = len(available_cores())
    else:
        n = _count(text, 1, "--cpu-devices", "a positive integer")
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
    import jax

    if text == "auto":
        cores = len(available_cores())
        return cores if cores >= 2 and jax.default_backend() == "cpu" else 0
    return _count(text, 0, "--cpu-workers", "an integer >= 0")
