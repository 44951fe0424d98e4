"""The parametrisation of the tuned gains that keeps them admissible by construction:

- every gain but the envelope's rho's (C1, C2, C3 of (18), (21)/(30), (24), lambda of
  Definition 2, Gamma, eta of (29), the PID gains kp, ki, kd, and any gain a user's
  controller names in its ``gain_table``) is optimised as a log-gain: g = exp(theta) > 0.
- rho(0), rho(inf) of Definition 2 must satisfy 0 < rho_inf < rho0 <= 1 (the check in
  ``PPC.check``). They are optimised through sigmoids: rho0 = rho_inf_lo + (1 - rho_inf_lo)
  sigmoid(theta) when only rho0 is tuned (rho_inf_lo: the fixed rho_inf), rho_inf = rho0
  sigmoid(theta) when only rho_inf is tuned, and when both are, rho0 = sigmoid(theta0),
  rho_inf = rho0 sigmoid(theta1). Clipping would leave a zero gradient on the bound; the
  sigmoid never reaches it. Tuning the rho's changes the prescribed envelope itself (the spec
  that the barrier term measures), so they are not in the default set (``DEFAULT_TUNE``).
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from ..._control._gains import gain_table, set_gains
from ..._errors import EhaarmError

RHO_GAINS = ("rho0", "rho_inf")
"""The PPC gains rho(0), rho(inf) of Definition 2, tuned through sigmoids that keep
0 < rho_inf < rho0 <= 1 (see above) rather than on a log scale."""
DEFAULT_TUNE = {
    "pid": ("kp", "ki", "kd"),
    "tbc": ("C1", "C2", "C3"),
    "annc": ("C1", "C2", "C3", "Gamma"),
}
"""The gains tuned by default for each built-in controller (:data:`~ehaarm.CONTROLLERS`): the
PID's kp, ki, kd; the TBC's C1, C2, C3 of (18), (21) and (24); the ANNC's C1, C2 (of (30)),
C3 and the adaptive law's Gamma of (29)."""


class GainParam(eqx.Module):
    """The unconstrained parametrisation theta of the tuned gains (module docstring).

    ``names`` is static; ``fixed`` holds the untuned rho's that the sigmoid maps need."""

    names: tuple[str, ...] = eqx.field(static=True)
    fixed_rho0: Float[ArrayLike, "2"]
    fixed_rho_inf: Float[ArrayLike, "2"]

    def to_gains(self, theta: dict) -> dict:
        g = {k: jnp.exp(theta[k]) for k in self.names if k not in RHO_GAINS}
        both = "rho0" in self.names and "rho_inf" in self.names
        if both:
            g["rho0"] = jax.nn.sigmoid(theta["rho0"])
            g["rho_inf"] = g["rho0"] * jax.nn.sigmoid(theta["rho_inf"])
        elif "rho0" in self.names:
            lo = self.fixed_rho_inf
            g["rho0"] = lo + (1.0 - lo) * jax.nn.sigmoid(theta["rho0"])
        elif "rho_inf" in self.names:
            g["rho_inf"] = self.fixed_rho0 * jax.nn.sigmoid(theta["rho_inf"])
        return g

    def from_gains(self, gains: dict) -> dict:
        """theta for the given gain values (the inverse of :meth:`to_gains`)."""
        th = {
            k: jnp.log(jnp.asarray(gains[k], dtype=float)) for k in self.names if k not in RHO_GAINS
        }
        logit = lambda p: jnp.log(p) - jnp.log1p(-p)  # noqa: E731
        r0 = jnp.asarray(gains.get("rho0", self.fixed_rho0), dtype=float)
        ri = jnp.asarray(gains.get("rho_inf", self.fixed_rho_inf), dtype=float)
        if "rho0" in self.names and "rho_inf" in self.names:
            th["rho0"], th["rho_inf"] = logit(r0), logit(ri / r0)
        elif "rho0" in self.names:
            lo = self.fixed_rho_inf
            # rho0 = 1 exactly (allowed by Definition 2) maps to theta = +inf: back off
            th["rho0"] = logit(jnp.clip((r0 - lo) / (1.0 - lo), 1e-6, 1 - 1e-6))
        elif "rho_inf" in self.names:
            th["rho_inf"] = logit(ri / self.fixed_rho0)
        return th


def make_param(controller, names: Sequence[str]) -> GainParam:
    """Check the gain names against the controller and build the parametrisation."""
    table = gain_table(controller)
    names = tuple(names)
    if not names:
        raise EhaarmError("choose at least one gain to tune")
    for n in names:
        if n not in table:
            raise EhaarmError(
                f"unknown gain {n!r} for {type(controller).__name__}; choose from {', '.join(table)}"
            )
    if len(set(names)) != len(names):
        raise EhaarmError(f"gain names repeat in {','.join(names)}")
    return GainParam(
        names=names,
        fixed_rho0=jnp.asarray(controller.ppc.rho0),
        fixed_rho_inf=jnp.asarray(controller.ppc.rho_inf),
    )


def initial_theta(controller, param: GainParam) -> dict:
    """theta of the controller's current values of the tuned gains."""
    cur = gains_of(controller, param)
    if "rho0" in cur or "rho_inf" in cur:
        r0, ri = np.asarray(controller.ppc.rho0), np.asarray(controller.ppc.rho_inf)
        if not (np.all(0 < ri) and np.all(ri < r0) and np.all(r0 <= 1)):
            raise EhaarmError("the starting gains need 0 < rho_inf < rho0 <= 1")
    return param.from_gains(cur)


def apply_theta(controller, param: GainParam, theta: dict):
    """The controller with the tuned gains set to those of theta."""
    return set_gains(controller, param.to_gains(theta))


def gains_of(controller, param: GainParam) -> dict:
    """The controller's current values of the tuned gains."""
    return {k: gain_table(controller)[k](controller) for k in param.names}


def plain_gains(g: dict) -> dict:
    """Gain values as plain numbers and lists (for JSON)."""
    return {k: np.asarray(v).tolist() for k, v in g.items()}


def format_values(v) -> str:
    """A value or one per joint, as 4 significant digits joined by '/'."""
    a = np.atleast_1d(np.asarray(v, dtype=float))
    return "/".join(f"{x:.4g}" for x in a)
