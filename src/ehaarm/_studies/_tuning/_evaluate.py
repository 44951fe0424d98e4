"""The per-plant costs of a tuning problem, their objectives and their gradients, evaluated
in blocks of plants on the local devices or in worker processes (:class:`Evaluator`).

Gradients: on the fixed engine, forward mode (``jacfwd``: one tangent per scalar gain,
through the batch-last forward program) for up to ``FORWARD_MAX_PARAMS`` scalar gains, else
reverse mode through the fixed-step loop in its checkpointed form (one scan over the save
intervals, each interval's stages rematerialised in the backward pass), per sample under
plain ``vmap`` (:func:`gradient_mode`); on the adaptive engine, reverse mode through diffrax
with ``RecursiveCheckpointAdjoint``. All give the exact gradient of the discretised solve
(discretise-then-optimise), which is what a finite difference of the same code measures. The continuous adjoint (BacksolveAdjoint) would only approximate it, and a
backward solve of this stiff loop (C3 = 2000 1/s, friction tanh) is itself fragile.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..._compute import WorkerPool, kept_jit
from ..._errors import SpecError
from ..._errors import template_text as _text
from ._loss import DIVERGED_MARGIN, objectives, plant_weights, pressure_instability, reduce_costs
from ._param import apply_theta


@kept_jit
def _pair_costs(thetas, param, controller, problem, factors) -> dict:
    """Per-plant cost terms of K stacked parameter sets: a dict of (K, B) arrays (one
    program: the K x B rollouts side by side)."""

    def one(theta):
        ctrl = apply_theta(controller, param, theta)
        return jax.vmap(lambda f: problem.cost(ctrl, f))(factors)

    return jax.vmap(one)(thetas)


@kept_jit
def _pair_grads(theta, param, controller, problem, factors, mode: str):
    """Per-plant cost terms (B,) and their gradients in theta (leaves (B, *leaf shape)).

    ``mode`` "reverse": reverse mode per plant, through the checkpointed per-sample loop;
    "forward": one tangent per scalar of theta (``jacfwd``) through the forward program,
    batch-last layout included (its ``custom_vmap`` rule carries tangents)."""
    if mode == "reverse":

        def one(th, f):
            parts = problem.cost(apply_theta(controller, param, th), f, grad=True)
            return parts["total"], parts

        (_, parts), grads = jax.vmap(jax.value_and_grad(one, has_aux=True), in_axes=(None, 0))(
            theta, factors
        )
        return parts, grads

    def costs(th):
        ctrl = apply_theta(controller, param, th)
        parts = jax.vmap(lambda f: problem.cost(ctrl, f))(factors)
        return parts["total"], parts

    grads, parts = jax.jacfwd(costs, has_aux=True)(theta)
    return parts, grads


PLANT_BLOCK = 24  # plants per program call (measured: 88 % of the 48-wide rate)


def _run_job(job, param, controller, problem, factors):
    if job[0] == "costs":
        return _pair_costs(job[1], param, controller, problem, factors)
    return _pair_grads(job[1], param, controller, problem, factors, job[2])


class _WorkerJobs:
    """The tuning jobs in a worker process (one JAX device): numpy in, numpy out."""

    def __init__(self, param, controller, problem, devices):
        self.args = (param, controller, problem)

    def compile(self) -> float:
        return 0.0  # each job shape compiles on its first call

    def __call__(self, payload):
        job, block = payload
        return jax.device_get(_run_job(job, *self.args, jnp.asarray(block)))


class Evaluator:
    """The per-plant cost terms, and their gradients, of one tuning problem, in blocks of
    ``min(PLANT_BLOCK, n)`` plants (the last padded by repeating the last plant), dealt
    round-robin to the local devices or, with ``workers`` > 0, to that many worker
    processes, each pinned to a core with one JAX device (as the sweep's: on a CPU host
    they run faster than devices in one process, which share one thread pool). Every
    plant's result comes from the same block program whatever the device count (bitwise);
    worker processes compile it for another thread pool, which can change the last bits.
    Use it as a context manager (it closes its workers)."""

    def __init__(self, param, controller, problem, workers: int = 0):
        self.args = (param, controller, problem)
        self._pool = None
        if workers > 0:
            self._pool = WorkerPool(
                functools.partial(_WorkerJobs, param, controller, problem),
                workers,
                what="tuning",
                rerun="nothing was written; rerun the command",
            )

    @property
    def where(self) -> str:
        if self._pool is not None:
            return f"{self._pool.workers} worker process(es)"
        devices = jax.local_devices()
        return f"{len(devices)} {devices[0].platform} device(s)"

    def costs(self, thetas, factors) -> dict:
        """Cost terms of K stacked parameter sets (leading axis K of every leaf of
        ``thetas``) on each plant: a dict of (K, B) arrays."""
        return self._blocks(("costs", thetas), factors, plant_axis=1)

    def grads(self, theta, factors, mode: str):
        """(cost terms (B,), gradients with a leading B) of :func:`_pair_grads`."""
        return self._blocks(("grads", theta, mode), factors, plant_axis=0)

    def _blocks(self, job, factors, plant_axis):
        n = factors.shape[0]
        b = min(PLANT_BLOCK, n)
        k = -(-n // b)
        f = np.asarray(factors)
        f = np.concatenate([f, np.repeat(f[-1:], k * b - n, axis=0)])
        blocks = [f[i * b : (i + 1) * b] for i in range(k)]
        if self._pool is not None:
            self._pool.compile()  # the workers' "ready"
            job = jax.device_get(job)
            workers = self._pool.workers
            for i, block in enumerate(blocks):
                self._pool.send(i % workers, (job, np.ascontiguousarray(block)))
            outs = [self._pool.receive(i % workers) for i in range(k)]
        else:
            devices = jax.local_devices()
            outs = []
            for i, block in enumerate(blocks):
                dev = devices[i % len(devices)]

                def put(tree, dev=dev):
                    if len(devices) == 1:  # nothing to move: every array is already there
                        return tree
                    return jax.tree_util.tree_map(
                        lambda a: jax.device_put(a, dev) if eqx.is_array(a) else a, tree
                    )

                outs.append(_run_job(put(job), *put(self.args), put(jnp.asarray(block))))
            if k == 1:
                return outs[0]
            outs = jax.device_get(outs)

        def join(*parts):
            a = np.concatenate(parts, axis=plant_axis)
            return jnp.asarray(np.take(a, np.arange(n), axis=plant_axis))

        return jax.tree_util.tree_map(join, *outs)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def batch_losses(thetas, param, controller, problem, factors, cvar=None, evaluator=None):
    """The objective of each of K stacked parameter sets over the batch (failed rollouts
    excluded and counted): dict of (K,) arrays. With :func:`batch_loss` (K = 1), the one
    evaluation program behind every loss the tuner reports or compares. ``evaluator``: an
    :class:`Evaluator` of the same problem (default: one on the local devices)."""
    ev = evaluator or Evaluator(param, controller, problem)
    out = objectives(ev.costs(thetas, factors), cvar)
    stab = jax.vmap(lambda th: _stability_term(th, param, controller, problem))(thetas)
    return {**out, "stability": stab, "total": out["total"] + stab}


def _stability_term(theta, param, controller, problem):
    """w_stab times :func:`pressure_instability` of the gains theta."""
    ctrl = apply_theta(controller, param, theta)
    return problem.weights.w_stab * pressure_instability(ctrl, problem.sample_period)


def batch_loss(theta, param, controller, problem, factors, cvar=None, evaluator=None) -> dict:
    """The objective of one parameter set over the batch: :func:`batch_losses` of it."""
    one = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[None], theta)
    out = batch_losses(one, param, controller, problem, factors, cvar, evaluator)
    return {k: v[0] for k, v in out.items()}


GRADIENT_MODES = ("auto", "reverse", "forward")
"""Adam's differentiation modes on the fixed engine (see :func:`gradient_mode`)."""
FORWARD_MAX_PARAMS = 8  # "auto": forward mode up to this many scalar parameters


def gradient_mode(theta, mode: str = "auto", engine: str = "fixed") -> str:
    """The differentiation mode for ``theta``: on the fixed engine forward (one tangent per
    scalar parameter) for a handful of gains, reverse beyond ``FORWARD_MAX_PARAMS`` of them;
    on the adaptive engine reverse (diffrax's checkpointed adjoint has no forward mode)."""
    if mode not in GRADIENT_MODES:
        raise SpecError(
            "gradient",
            f"{{gradient}} must be one of {', '.join(GRADIENT_MODES)}, got {_text(repr(mode))}",
        )
    if engine != "fixed":
        if mode == "forward":
            raise SpecError(
                "gradient",
                "{gradient} forward needs {engine} fixed (the adaptive engine differentiates "
                "in reverse mode only)",
            )
        return "reverse"
    if mode != "auto":
        return mode
    size = sum(int(np.size(a)) for a in jax.tree_util.tree_leaves(theta))
    return "forward" if size <= FORWARD_MAX_PARAMS else "reverse"


def batch_value_and_grad(
    theta, param, controller, problem, factors, cvar=None, mode="auto", evaluator=None
):
    """The objective (as :func:`batch_loss`, from the differentiated program) and its
    gradient in theta (``mode``: see :func:`gradient_mode`; forward and reverse give the
    same gradient up to rounding).

    Per-plant gradients, so that a rollout that failed or ran away (margin below
    ``DIVERGED_MARGIN``), whose gradient is NaN or meaningless, is dropped (its cost is
    held constant) instead of poisoning the mean. The plants are split over the local
    devices."""
    mode = gradient_mode(theta, mode, problem.engine)
    ev = evaluator or Evaluator(param, controller, problem)
    out, grad = _combine_grads(*ev.grads(theta, factors, mode), cvar)
    stab, sgrad = jax.value_and_grad(_stability_term)(theta, param, controller, problem)
    out = {**out, "stability": stab, "total": out["total"] + stab}
    return out, jax.tree_util.tree_map(jnp.add, grad, sgrad)


@functools.partial(jax.jit, static_argnames="cvar")
def _combine_grads(parts, grads, cvar=None):
    mean, n_ok = reduce_costs(parts, parts["ok"], cvar)
    wts = plant_weights(parts["total"], parts["ok"], cvar)
    gfinite = jnp.all(
        jnp.stack(
            [
                jnp.all(jnp.isfinite(g.reshape(g.shape[0], -1)), axis=1)
                for g in jax.tree_util.tree_leaves(grads)
            ]
        ),
        axis=0,
    )
    use = parts["ok"] & gfinite & (parts["min_margin"] >= DIVERGED_MARGIN)

    def gmean(a):
        w = jnp.where(use, wts, 0.0).reshape((-1,) + (1,) * (a.ndim - 1))
        return jnp.sum(jnp.where(w > 0, a, 0.0) * w, axis=0)

    return mean, jax.tree_util.tree_map(gmean, grads)
