"""Running blocks of samples: the jitted, vmapped, sharded block program of one controller
(:class:`BatchRunner`), or the same program in pinned worker processes
(:class:`~ehaarm.sweep.ProcessRunner`). The CPU device and worker counts, XLA's CPU options
and several hosts live in :mod:`ehaarm._compute`.

- Local devices: each chunk is cut into groups of block x (local device count) samples,
  laid out with ``NamedSharding(Mesh(jax.local_devices(), ("batch",)), P("batch"))``; each
  device runs the same single-device block program on its own shard, so the results do
  not depend on the chunk size or the device count (bitwise). On a CPU host ``ehaarm
  sweep`` makes one JAX device per core (``--cpu-devices``).
- Local worker processes (the default on a CPU-only host with 2 or more cores,
  ``--cpu-workers``): one process per core, pinned to it, with one JAX device each.
- On a CPU the block program is compiled without YNNPACK fusions and, with AVX-512, for
  512-bit vectors (``cpu_compiler_options``).
- Several hosts (``jax.distributed``, :func:`init_distributed`): every process runs the
  same command with its own ``--process-id``; process p owns the chunks k with
  k % P == p and writes its own chunk files into the shared ``--out`` folder; process 0
  waits for every chunk file and writes the summary. E.g. two hosts::

      host0$ ehaarm sweep --samples 100000 --out /shared/run --coordinator host0:8476 \\
                 --num-processes 2 --process-id 0
      host1$ ehaarm sweep --samples 100000 --out /shared/run --coordinator host0:8476 \\
                 --num-processes 2 --process-id 1

  (``--coordinator`` is passed to ``jax.distributed.initialize``; on SLURM or TPU pods
  ``--coordinator auto`` lets JAX detect all three.) Without a shared folder, copy all
  chunk files into one folder and run the same command with ``--resume`` there.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..._compute import compile_kept, cpu_compiler_options, plain_description
from ..._errors import EhaarmError
from ..._simulate import METRIC_FIELDS, cast_floats, check_initial_state, fast_rollout
from ._config import SweepConfig
from ._sampling import perturbed_plant


# ----------------------------------------------------------------------------- batches
def pad_rows(factors: np.ndarray, m: int) -> np.ndarray:
    """factors padded to m rows by repeating the last one (the padding's results are
    dropped)."""
    n = factors.shape[0]
    return np.concatenate([factors, np.repeat(factors[-1:], m - n, axis=0)]) if m > n else factors


class BatchRunner:
    """The jitted, vmapped, sharded closed loop of one controller: factors -> metrics.

    A chunk is cut into groups of block x devices samples (the last group padded by
    repeating its last row). Each group is laid out over the local devices with
    ``NamedSharding(Mesh(local devices, ("batch",)), P("batch"))``, one block of exactly
    ``cfg.block_of(controller)`` samples per device, and every device runs the same
    single-device program (a vmapped block, compiled once per device) on its own shard;
    dispatch is asynchronous, so the devices run side by side. Every sample is therefore
    computed by the same program whatever the chunk size or the number of devices, and the
    results are bitwise identical (a test checks both). A partitioned ``shard_map``
    program was tried and gave float32 reductions (RMS error, integral of u^2) that
    differed in the last bit from the one-device program: XLA optimises the partitioned
    module differently."""

    def __init__(
        self, cfg: SweepConfig, controller_name: str, devices=None, trajectory: bool = False
    ):

        self.cfg = cfg
        self.name = controller_name
        self.block = cfg.block_of(controller_name)
        self.devices = list(jax.local_devices() if devices is None else devices)
        self.dtype = jnp.dtype(cfg.solver.dtype)
        sc = cfg.scenario_obj
        ctrl = cfg.controller(controller_name)
        check_initial_state(ctrl.ppc, sc.demand(), sc.q0())
        self._x64 = cfg.solver.dtype == "float64"
        # The controller, demand, initial state and saturation are compile-time constants
        # of the block program, not arguments: XLA then folds the gains, the envelope and
        # the nominal model into the loop (TBC: 1.3x faster per step than with them as
        # arguments, measured on one core; ANNC: no change).
        with jax.enable_x64(self._x64):
            ctrl = cast_floats(ctrl, self.dtype)
            demand = cast_floats(sc.demand(), self.dtype)
            q0 = cast_floats(sc.q0(), self.dtype)
            umax = jnp.asarray(cfg.saturation, self.dtype)
            nominal = cast_floats(cfg.nominal_plant(), self.dtype)

        self.mesh = Mesh(np.array(self.devices), ("batch",))
        self.sharding = NamedSharding(self.mesh, PartitionSpec("batch"))
        self._compiled = {}
        names, t1, solver = cfg.vary.names, cfg.horizon, cfg.solver
        period = sc.sample_period  # a sampled scenario: zero-order hold, as in simulate

        self._noisy = nominal.sensors is not None

        def one(f, i=None):
            plant = perturbed_plant(names, f, nominal)
            if i is not None:  # sample i's own noise (Sensors.for_sample), its varied parts kept
                plant = eqx.tree_at(lambda p: p.sensors, plant, plant.sensors.for_sample(i))
            out = fast_rollout(
                plant,
                ctrl,
                demand,
                q0,
                umax,
                t1,
                solver,
                trajectory=trajectory,
                sample_period=period,
            )
            m, status, t_stop = out[:3]
            res = {**{k: getattr(m, k) for k in METRIC_FIELDS}, "status": status, "t_stop": t_stop}
            if trajectory:  # the save grid too, as traj_<key> (a replay of single samples)
                res.update({f"traj_{k}": v for k, v in out[3].items()})
            return res

        self._block = jax.vmap(one)
        # what the block program holds: its description, for the kept programs (the
        # controller, demand, start, saturation and nominal plant are its constants)
        held = (names, nominal, ctrl, demand, q0, umax, t1, solver, trajectory, period)
        self._description = plain_description((held, self.block, self._noisy), values=True)

    @property
    def where(self) -> str:
        return f"{len(self.devices)} device(s)"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    @property
    def group_size(self) -> int:
        """Samples per dispatch: block x local devices."""
        return len(self.devices) * self.block

    def padded(self, n: int) -> int:
        """Samples computed for a chunk of n (n rounded up to whole groups)."""
        g = self.group_size
        return -(-n // g) * g

    def compile(self) -> float:
        """Compile the block program for every device (in parallel threads); returns the
        wall time [s], 0 if already compiled. One program serves every chunk size."""
        if self._compiled:
            return 0.0

        t0 = time.perf_counter()

        def build(d):
            with jax.enable_x64(self._x64):
                on = jax.sharding.SingleDeviceSharding(d)
                specs = [
                    jax.ShapeDtypeStruct(
                        (self.block, len(self.cfg.vary.names)), self.dtype, sharding=on
                    )
                ]
                if self._noisy:  # the samples' indices, for their noise keys
                    specs.append(jax.ShapeDtypeStruct((self.block,), jnp.uint32, sharding=on))
                compiled, _, _ = compile_kept(
                    self._description,
                    self._block,
                    specs,
                    compiler_options=cpu_compiler_options(d),
                    device=d,
                )
                return compiled

        with ThreadPoolExecutor(max_workers=len(self.devices)) as pool:
            self._compiled = dict(zip(self.devices, pool.map(build, self.devices)))
        return time.perf_counter() - t0

    def __call__(self, factors, indices=None) -> dict:
        """The metrics of the samples with these factors (rows); ``indices``: their sample
        numbers, which a plant with sensors needs for its noise (a (factors, indices) pair
        is accepted as the first argument, as worker processes receive it)."""
        if isinstance(factors, tuple):
            factors, indices = factors
        if self._noisy and indices is None:
            raise EhaarmError("a sweep with sensor noise needs the samples' indices")
        n = factors.shape[0]
        m, g = self.padded(n), self.group_size
        self.compile()
        pad = pad_rows(factors, m)
        ipad = pad_rows(np.asarray(indices, np.uint32), m) if self._noisy else None
        outs = []
        with jax.enable_x64(self._x64):
            for i in range(0, m, g):
                args = [jax.device_put(np.asarray(pad[i : i + g], self.dtype), self.sharding)]
                if self._noisy:
                    args.append(jax.device_put(ipad[i : i + g], self.sharding))
                per = [
                    sorted(a.addressable_shards, key=lambda s: s.index[0].start or 0) for a in args
                ]
                outs += [self._compiled[sh[0].device](*(s.data for s in sh)) for sh in zip(*per)]
            outs = jax.device_get(outs)
        return {k: np.concatenate([np.asarray(o[k]) for o in outs])[:n] for k in outs[0]}
