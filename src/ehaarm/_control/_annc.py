"""The adaptive neural network controller (ANNC): RBF model term (28), adaptive law (29),
virtual control (30) through the shared :class:`~ehaarm._control._backstepping.Backstepping` law.

The ANNC uses no arm parameter. Two things in (24) need care:

- alpha2dot needs qddot. The TBC takes it from its nominal model; the ANNC must not. It uses
  a first-order "dirty derivative" of the measured velocity instead: a filter state y with
  y' = (qdot - y) / tau, qddot_hat = (qdot - y) / tau. tau defaults to 2 ms: fast against
  the 0.5-1 Hz demands, slow enough not to add a time scale faster than the pressure loop's
  (C3 = 2000 1/s). The remaining terms of alpha2dot (through t, x1 and the weights) are exact.
  A sampled ANNC (period T) uses tau = max(tau, T), i.e. the backward difference at 5 ms.
- F_hat = [W1' S1(X), W2' S2(X)]: one network per joint (docs/model.md, errata (30)).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float

from .._errors import EhaarmError
from .._model import ActuatorParams, Plant, acceleration, contact_torque, stack_rows
from ._backstepping import AbstractModelTerm, Backstepping
from ._rbf import DEFAULT_NODES, RBFNet, default_net, rbf_input


def _arr(x):
    return jnp.asarray(x, dtype=float)


class NeuralModel(AbstractModelTerm):
    """ANNC model term: two RBF networks, their initial weights W(0), the law (29).

    Attributes:
        net1, net2: the networks of joints 1 and 2 (68 and 57 nodes in the paper).
        w1_0, w2_0: pretrained initial weights W_i(0) [N m].
        gamma: adaptation gain Gamma_i = gamma I (paper: 20).
        eta: leakage eta_i (paper: 0.02).
        accel_tau: time constant [s] of the dirty derivative that estimates qddot.
        leak_prior: where the leakage of (29) leads, as a fraction of W(0): -Gamma eta (W -
            leak_prior W(0)). 0 (default, ``leak_to="zero"``): the leakage as printed, -Gamma
            eta W, which decays W(0) with time constant 1/(Gamma eta) = 2.5 s at the paper's
            gains, so the pretrained weights are forgotten within about 10 s; 1
            (``leak_to="prior"``): towards W(0), -Gamma eta (W - W(0)) (a sigma-modification
            that keeps the pretrained model as the estimate the law returns to; not the
            paper's law). A number, so that both share one compiled program.
        oracle: None (default), or a simulated plant whose exact qddot replaces the dirty
            derivative: an upper bound for the readings study only (an ANNC with an oracle
            reads the plant, which a real one cannot).
    """

    net1: RBFNet
    net2: RBFNet
    w1_0: Float[ArrayLike, "k1 *#batch"] = eqx.field(converter=_arr)
    w2_0: Float[ArrayLike, "k2 *#batch"] = eqx.field(converter=_arr)
    gamma: Float[ArrayLike, "*#batch"] = eqx.field(converter=_arr, default=20.0)
    eta: Float[ArrayLike, "*#batch"] = eqx.field(converter=_arr, default=0.02)
    accel_tau: Float[ArrayLike, "*#batch"] = eqx.field(converter=_arr, default=2e-3)
    leak_prior: Float[ArrayLike, "*#batch"] = eqx.field(converter=_arr, default=0.0)
    oracle: Plant | None = None

    def __check_init__(self):
        if not isinstance(self.leak_prior, jax.core.Tracer):
            lp = jax.device_get(self.leak_prior)
            if not ((lp >= 0) & (lp <= 1)).all():
                raise EhaarmError(f"leak_prior must be a fraction in [0, 1], got {lp}")
        if self.w1_0.shape != (self.net1.nodes,) or self.w2_0.shape != (self.net2.nodes,):
            raise EhaarmError(
                f"W(0) shapes {self.w1_0.shape}, {self.w2_0.shape} do not match the networks' "
                f"{self.net1.nodes}, {self.net2.nodes} nodes"
            )

    @property
    def leak_to(self) -> str | float:
        """The leakage's target by name: "zero" (``leak_prior`` 0), "prior" (1), else the
        fraction."""
        lp = float(self.leak_prior)
        return {0.0: "zero", 1.0: "prior"}.get(lp, lp)

    def gain_table(self) -> dict:
        """The law's named gains: Gamma and eta of (29), and the acceleration filter's time
        constant accel_tau [s]."""
        return {
            "Gamma": lambda m: m.gamma,
            "eta": lambda m: m.eta,
            "accel_tau": lambda m: m.accel_tau,
        }

    def init_state(self, q, qdot):
        """The weights W(0) of both networks and the velocity filter started at ``qdot``."""
        return {"W1": self.w1_0, "W2": self.w2_0, "qdot_filter": qdot}

    def features(self, q, qdot, alpha1, alpha1dot):
        """S(X) of (27) of each joint's network, on X = [x1, x2, alpha1, alpha1dot] of
        section III-C."""
        x = rbf_input(q, qdot, alpha1, alpha1dot)
        return self.net1.features(x), self.net2.features(x)

    def estimate(self, q, qdot, alpha1, alpha1dot, state, features=None):
        """F_hat = W' S(X) [N m] per joint, the network term of (30)."""
        s1, s2 = self.features(q, qdot, alpha1, alpha1dot) if features is None else features
        # W' S as a sum over the nodes (axis 0), so that batch-last weights (k, batch) work
        return stack_rows(jnp.sum(state["W1"] * s1, axis=0), jnp.sum(state["W2"] * s2, axis=0))

    def state_rate(self, q, qdot, alpha1, alpha1dot, z2, state, features=None):
        """The weights' update law (29), W' = -Gamma (S z2 + eta W) (W - W(0) in the leak
        with ``leak_prior`` 1), and the first-order velocity filter's rate."""
        s1, s2 = self.features(q, qdot, alpha1, alpha1dot) if features is None else features
        leak1 = state["W1"] - self.leak_prior * self.w1_0
        leak2 = state["W2"] - self.leak_prior * self.w2_0
        return {
            "W1": -self.gamma * (s1 * z2[0] + self.eta * leak1),  # (29)
            "W2": -self.gamma * (s2 * z2[1] + self.eta * leak2),
            "qdot_filter": (qdot - state["qdot_filter"]) / self.accel_tau,
        }

    def acceleration_estimate(self, q, qdot, p_L, state):
        """qddot [rad/s^2] as the velocity filter's derivative (qdot - filter) / accel_tau;
        with an ``oracle`` plant, that plant's exact qddot (an upper bound for the readings
        study, not a controller)."""
        if self.oracle is not None:
            p = self.oracle
            return acceleration(p.arm, p.actuator, q, qdot, p_L, contact_torque(p.stops, q, qdot))
        return (qdot - state["qdot_filter"]) / self.accel_tau

    def sampled(self, period: float) -> "NeuralModel":
        """At period T the filter advances by Euler steps y += (T / tau)(qdot - y), unstable
        for tau < T/2; with tau = max(tau, T) it is stable, and tau = T is exactly the
        backward difference (qdot_k - qdot_{k-1}) / T."""
        tau = jnp.maximum(self.accel_tau, period)
        return eqx.tree_at(lambda m: m.accel_tau, self, tau)


# the leakage's targets by name, as fractions of W(0) (NeuralModel.leak_prior)
LEAK_TARGETS = {"zero": 0.0, "prior": 1.0}


def annc(
    net1: RBFNet | None = None,
    net2: RBFNet | None = None,
    w1_0=None,
    w2_0=None,
    actuator: ActuatorParams | None = None,
    *,
    gamma=20.0,
    eta=0.02,
    accel_tau=2e-3,
    leak_to="zero",
    **gains,
) -> Backstepping:
    """The ANNC. Without networks, untrained ones with zero weights (68 and 57 nodes)."""
    net1 = default_net(DEFAULT_NODES[0], seed=1) if net1 is None else net1
    net2 = default_net(DEFAULT_NODES[1], seed=2) if net2 is None else net2
    w1_0 = jnp.zeros(net1.nodes) if w1_0 is None else w1_0
    w2_0 = jnp.zeros(net2.nodes) if w2_0 is None else w2_0
    if leak_to not in LEAK_TARGETS:
        raise EhaarmError(f"leak_to must be 'zero' or 'prior', got {leak_to!r}")
    model = NeuralModel(
        net1,
        net2,
        w1_0,
        w2_0,
        gamma=gamma,
        eta=eta,
        accel_tau=accel_tau,
        leak_prior=LEAK_TARGETS[leak_to],
    )
    actuator = ActuatorParams() if actuator is None else actuator
    return Backstepping(actuator=actuator, model=model, **gains)
