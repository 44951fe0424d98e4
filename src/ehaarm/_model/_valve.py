"""The servo valves: the static valve of the paper's model, v = K_sv a0 u of (8) and
its inverse (41) (:func:`valve_drive`, :func:`current_for_drive`), and, in the simulated
plant only, the spool's dynamics as a second-order lag (:class:`Valve`), which the paper
neglects (III-A)."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._errors import EhaarmError
from ._actuator import ActuatorParams
from ._fields import array_field


def valve_drive(
    act: ActuatorParams, u: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """v = K_sv a0 u [Pa/s] for u in mA: (8) with (41)'s negligible a1 zero dropped."""
    return act.K_sv * act.a0 * u


def current_for_drive(
    act: ActuatorParams, v: Float[ArrayLike, "2 *#batch"]
) -> Float[ArrayLike, "2 *#batch"]:
    """u = v / (K_sv a0) [mA]: (41), exact to numerical precision (pole a0/a1 = 3.1e7 rad/s)."""
    return v / (act.K_sv * act.a0)


class Valve(eqx.Module):
    """The servo valve's spool as a second-order lag (the simulated plant only): in place of
    the static gain of (41), the flow follows the spool's equivalent current u_v [mA] (the
    current whose static flow it passes), with

        u_v'' + 2 zeta omega u_v' + omega^2 u_v = omega^2 u,   omega = 2 pi ``hz``,

    from rest (u_v = u_v' = 0). Under continuous control the solver integrates (u_v, u_v')
    with the plant (:meth:`rate`; a fixed step must resolve omega: ``check_valve_step``).
    Under sampled control u is constant over each zero-order hold, so
    the valve's state e = (u_v - u, u_v') is advanced exactly: e(s) = Phi(s) e(0) with
    Phi(s) = exp(-zeta omega s) [C(s) I + S(s) (A + zeta omega I)], A = [[0, 1], [-omega^2,
    -2 zeta omega]], C = cos(omega_d s), S = sin(omega_d s) / omega_d, omega_d^2 = omega^2 (1 -
    zeta^2) (cosh and sinh for zeta > 1). No step size sees the valve's pole there: a fast
    valve costs nothing and, as hz grows, the plant is the paper's: ``hz = inf`` is the static
    valve itself (u_v = u), so that one compiled program serves both. The paper neglects
    the valve because "the cutoff frequency of a servo valve is far greater than the control
    system bandwidth" (III-A).

    Attributes:
        hz: natural frequency [Hz] (> 0; inf: the static valve).
        zeta: damping ratio [-] (> 0; ``--valve-zeta``).
    """

    hz: Float[ArrayLike, "*#batch"] = array_field(100.0)
    zeta: Float[ArrayLike, "*#batch"] = array_field(0.7)

    def __check_init__(self):
        if isinstance(self.hz, jax.core.Tracer) or isinstance(self.zeta, jax.core.Tracer):
            return
        hz, z = jax.device_get(self.hz), jax.device_get(self.zeta)
        if not (hz > 0).all():
            raise EhaarmError(
                f"the valve's natural frequency must be > 0 Hz (inf: static), got {hz}"
            )
        if not ((z > 0).all() and math.isfinite(float(z.max()))):
            raise EhaarmError(f"Valve.zeta must be a positive damping ratio, got {z}")

    def transition(self, s):
        """Phi(s) as its four entries (phi11, phi12, phi21, phi22), for s >= 0 [s] (a finite
        ``hz``; :meth:`advance` handles the static valve)."""
        w = 2.0 * jnp.pi * jnp.where(jnp.isfinite(self.hz), self.hz, 1.0)
        zw = self.zeta * w
        x = w * w * (1.0 - self.zeta * self.zeta) * s * s  # (omega_d s)^2, < 0 if zeta > 1
        # cos(sqrt x) and sin(sqrt x)/sqrt x are, for x < 0, cosh and sinh(r)/r of r =
        # sqrt(-x): one power series in x, used near x = 0 (each stage's s = 0 included)
        # so that values and gradients stay finite there
        small = jnp.abs(x) < 1e-6
        xs = jnp.where(small, 1.0, x)
        r = jnp.sqrt(jnp.abs(xs))
        c = jnp.where(
            small, 1.0 - x / 2.0 + x * x / 24.0, jnp.where(xs > 0, jnp.cos(r), jnp.cosh(r))
        )
        sr = jnp.where(
            small, 1.0 - x / 6.0 + x * x / 120.0, jnp.where(xs > 0, jnp.sin(r), jnp.sinh(r)) / r
        )
        sv = sr * s  # S(s)
        decay = jnp.exp(-zw * s)
        return (
            decay * (c + sv * zw),
            decay * sv,
            decay * (-sv * w * w),
            decay * (c - sv * zw),
        )

    def advance(self, u, e, s):
        """The valve state e = (u_v - u, u_v') after s [s] of the held current u, and the
        equivalent current u_v there: (e(s), u_v(s)); the static valve (``hz = inf``) passes
        u itself and keeps e = 0."""
        p11, p12, p21, p22 = self.transition(s)
        pos = p11 * e[0] + p12 * e[1]
        vel = p21 * e[0] + p22 * e[1]
        static = jnp.isinf(self.hz)
        zero = jnp.zeros_like(pos)
        return (jnp.where(static, zero, pos), jnp.where(static, zero, vel)), jnp.where(
            static, u, u + pos
        )

    def rate(self, u, state):
        """Continuous control: the current the valve passes and the time derivative of its
        state (u_v, u_v' / omega) [mA, mA] under the command u, as (u_v, d state) (the
        spool's rate scaled by omega, so that both states are currents and a float32
        solve's tolerances see them alike); the static valve (``hz = inf``) passes u itself
        and keeps its state."""
        uv, w = state
        static = jnp.isinf(self.hz)
        om = 2.0 * jnp.pi * jnp.where(static, 1.0, self.hz)
        zero = jnp.zeros_like(u + uv)
        d_uv = jnp.where(static, zero, om * w)
        d_w = jnp.where(static, zero, om * (u - uv) - 2.0 * self.zeta * om * w)
        return jnp.where(static, u, uv), (d_uv, d_w)
