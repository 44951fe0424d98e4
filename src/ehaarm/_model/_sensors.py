"""What a digital (sampled) controller reads, for the simulated plant only: the
encoders' quantised, noisy angles, their backward difference for the velocity, and the
noisy load pressure (:class:`Sensors`). The paper's controllers read the true state."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._errors import EhaarmError
from .._units import BAR, DEG
from ._fields import array_field


class Sensors(eqx.Module):
    """What a digital (sampled) controller reads, for the simulated plant only: at each
    sample instant k the law sees

        q_m(k) = Q(q(kT) + sigma_q n_q(k)),  p_m(k) = p_L(kT) + sigma_p n_p(k),
        qdot_m(k) = (q_m(k) - q_m(k-1)) / T  (qdot_m(0) = 0: the runs start at rest),

    with n ~ N(0, I) drawn from ``jax.random.fold_in(key, k)`` (so a run is reproducible,
    and a sweep's sample i, keyed by :meth:`for_sample`, does not depend on how the sweep
    is chunked), and Q the encoder's quantiser: rounding to the nearest of
    ``counts`` steps per revolution (2 pi / counts rad). The controller has no tachometer:
    its velocity is the backward difference of the measured angle. ``Plant.sensors=None``
    (the default) gives the law the true state, as in the paper.

    Attributes:
        noise_q: standard deviation of the angle noise [rad] (>= 0).
        noise_p: standard deviation of the load pressure noise [Pa] (>= 0).
        counts: encoder counts per revolution (> 0; ``inf``: no quantisation).
        key: the run's PRNG key data (``jax.random.key_data`` of a key, shape (2,)).
        on: 1 (default): the law reads these sensors; 0: the true state, as without sensors
            (so that one compiled program serves runs with sensors and without).
    """

    noise_q: Float[ArrayLike, "*#batch"] = array_field(0.0)
    noise_p: Float[ArrayLike, "*#batch"] = array_field(0.0)
    counts: Float[ArrayLike, "*#batch"] = array_field(math.inf)
    key: ArrayLike = eqx.field(
        converter=lambda k: jnp.asarray(k, dtype=jnp.uint32),
        default_factory=lambda: jax.random.key_data(jax.random.PRNGKey(0)),
    )
    on: Float[ArrayLike, "*#batch"] = array_field(1.0)

    def __check_init__(self):
        fields = (self.noise_q, self.noise_p, self.counts)
        if any(isinstance(x, jax.core.Tracer) for x in fields):
            return
        nq, np_, c = (jax.device_get(x) for x in fields)
        for name, v in (("angle noise", nq), ("pressure noise", np_)):
            if not ((v >= 0).all() and math.isfinite(float(v.max()))):
                raise EhaarmError(f"{name} must be a finite standard deviation >= 0, got {v}")
        if not (c > 0).all():
            raise EhaarmError(f"encoder counts per revolution must be > 0, got {c}")
        if not isinstance(self.on, jax.core.Tracer):
            on = jax.device_get(self.on)
            if not ((on == 0) | (on == 1)).all():
                raise EhaarmError(f"the sensors' switch 'on' must be 0 or 1, got {on}")

    def for_sample(self, i) -> "Sensors":
        """These sensors with the key of sample i of a sweep: ``fold_in(key, i)``."""
        key = jax.random.fold_in(jax.random.wrap_key_data(self.key), i)
        return eqx.tree_at(lambda s: s.key, self, jax.random.key_data(key))

    def with_options(self, noise_deg=None, noise_bar=None, counts=None) -> "Sensors":
        """These sensors with each option that is given (not None) replacing its part:
        angle noise [deg], pressure noise [bar], encoder counts per revolution."""
        return Sensors(
            noise_q=self.noise_q if noise_deg is None else noise_deg * DEG,
            noise_p=self.noise_p if noise_bar is None else noise_bar * BAR,
            counts=self.counts if counts is None else counts,
            key=self.key,
            on=self.on,
        )

    def for_plant(self, factors) -> "Sensors":
        """These sensors keyed by a perturbed plant itself (the tuner's plants): the key
        with the bits of each of the plant's factors (as float32) folded in, in order. A
        plant's noise is then the same in whichever batch, block or worker it runs, and
        distinct plants draw distinct noise."""
        bits = jax.lax.bitcast_convert_type(jnp.asarray(factors, jnp.float32), jnp.uint32)
        key = jax.random.wrap_key_data(self.key)
        for b in jnp.atleast_1d(bits):
            key = jax.random.fold_in(key, b)
        return eqx.tree_at(lambda s: s.key, self, jax.random.key_data(key))

    def read(self, k, period, q, p_L, q_prev):
        """(q_m, qdot_m, p_m) at sample k, given the previous sample's measured angle
        ``q_prev`` (ignored at k = 0); one sample's arrays (q, p_L: (2,)). (``on`` is read
        by the sampled law's link, ``ehaarm._simulate``: off, it reads the true state.)"""
        n = jax.random.normal(
            jax.random.fold_in(jax.random.wrap_key_data(self.key), k), (4,), q.dtype
        )
        step = 2.0 * jnp.pi / self.counts  # 0 for inf counts: no quantisation
        raw = q + self.noise_q * n[:2]
        q_m = jnp.where(step > 0, jnp.round(raw / jnp.where(step > 0, step, 1.0)) * step, raw)
        qdot_m = jnp.where(k == 0, jnp.zeros_like(q), (q_m - q_prev) / period)
        return q_m, qdot_m, p_L + self.noise_p * n[2:]
