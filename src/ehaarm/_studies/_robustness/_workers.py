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

import numpy as np

from ..._compute import WorkerPool
from ._runner import BatchRunner, pad_rows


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
        return self.workers * self.cfg.block_of(self.name)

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
