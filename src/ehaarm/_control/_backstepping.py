"""Backstepping with the prescribed performance constraint, eqs. (15)-(25) and (30).

One :class:`Backstepping` controller serves both the TBC and the ANNC; they differ only in
the model term F of (21)/(30), supplied as an :class:`AbstractModelTerm`:

- :class:`NominalModel` (TBC, (21)): F = H alpha1dot + C alpha1 + G + f_v l from the nominal
  arm parameters;
- ``NeuralModel`` (ANNC, (28)-(30), in ``_annc.py``): F_hat = [W1' S1(X), W2' S2(X)] with the
  adaptive law (29) in the controller state.

alpha1dot and alpha2dot are computed exactly by forward-mode autodiff (jax.jvp / linearize)
of the pure virtual-control functions along the closed-loop vector field; the only
quantity a controller cannot differentiate for itself is qddot, which it takes from the
model term's own estimate (the nominal model for the TBC).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import ArrayLike, Float, PyTree

from .._errors import EhaarmError
from .._model import (
    ActuatorParams,
    ArmParams,
    acceleration,
    current_for_drive,
    force_arm,
    inertia,
    model_torque,
)
from ._controller import AbstractController, ControlOutput
from ._demand import demand_and_rate
from ._ppc import PPC, error_state, rho


def _arr(x):
    return jnp.asarray(x, dtype=float)


class AbstractModelTerm(eqx.Module):
    """The model term F(X) of (21)/(30), with any state of its own (adaptive weights,
    filters) and its estimate of qddot for alpha2dot."""

    @abc.abstractmethod
    def init_state(self, q, qdot) -> PyTree:
        """The model term's initial state (an empty array if it has none)."""

    @abc.abstractmethod
    def estimate(
        self, q, qdot, alpha1, alpha1dot, state, features=None
    ) -> Float[ArrayLike, "2 *#batch"]:
        """F [N m] for the backstepping step (21)/(30); ``features``: :meth:`features` of the
        same arguments, or None to compute them."""

    @abc.abstractmethod
    def state_rate(self, q, qdot, alpha1, alpha1dot, z2, state, features=None) -> PyTree:
        """d(state)/dt; ``features`` as for :meth:`estimate`."""

    def features(self, q, qdot, alpha1, alpha1dot) -> PyTree:
        """What :meth:`estimate` and :meth:`state_rate` both compute from X = [x1, x2,
        alpha1, alpha1dot] (the ANNC's S(X)). The law computes it once per evaluation and
        passes it to both as their keyword ``features``; with the default, None, it passes
        nothing, so a model term written without the keyword works unchanged."""
        return None

    @abc.abstractmethod
    def acceleration_estimate(self, q, qdot, p_L, state) -> Float[ArrayLike, "2 *#batch"]:
        """The controller's estimate of qddot [rad/s^2], used only inside alpha2dot."""

    def sampled(self, period: float) -> "AbstractModelTerm":
        """This model term as run digitally at period T (see
        :meth:`AbstractController.sampled`); default: unchanged."""
        return self

    def gain_table(self) -> dict:
        """Named gains of the model term (selecting its own fields); default none."""
        return {}


def _shared(features) -> dict:
    """The keyword arguments that pass a model term's :meth:`AbstractModelTerm.features` on."""
    return {} if features is None else {"features": features}


FRICTION_AT = ("alpha1", "qdot")


class NominalModel(AbstractModelTerm):
    """TBC's model term: the nominal arm, (21). Model-based by design.

    F = H alpha1dot + C(x1, x2) alpha1 + G + f_v l, with the cylinder friction f_v of (5)
    evaluated at the velocity ``friction_at`` names:

    - ``"alpha1"`` (default): at the virtual velocity alpha1, the velocity the law asks for.
      Step 2 of the design then keeps a residual: with H z2dot = A_p l z3 - R z1 - (C2 + C)
      z2 + (f_v(alpha1) - f_v(x2)) l, dV3/dt of (25) gains z2'((f_v(alpha1) - f_v(x2)) l),
      which is never positive because the friction is a non-decreasing function of the
      velocity and z2 = x2 - alpha1 (l > 0). So (25) holds as an inequality, and the errors
      still converge. The friction's slope then no longer enters F's derivative with
      respect to x2, so alpha2dot does not multiply the controller's qddot estimate by it.
    - ``"qdot"``: at the measured velocity x2, as (21) prints it; (25) is then an identity
      on the exact model. (5)'s friction is mu sgn(cdot), which the plant smooths by a tanh
      of width ``friction_speed`` (0.1 rad/s); the exact derivative of that tanh puts the
      nominal qddot times its slope, mu l^2 / friction_speed, into alpha2dot. On a joint
      that rests against an end stop (the controller does not know the stops) the nominal
      qddot is that of a free arm, and the pressure loop runs away against the stop: in
      sim-tbc the unsaturated law drives the elbow with -1400 bar about 1.5 deg into its
      stop (docs/model.md).
    """

    arm: ArmParams
    actuator: ActuatorParams
    friction_at: str = eqx.field(static=True, default="alpha1")

    def __check_init__(self):
        if self.friction_at not in FRICTION_AT:
            raise EhaarmError(
                f"friction_at={self.friction_at!r}: choose from {', '.join(FRICTION_AT)}"
            )

    def init_state(self, q, qdot):
        """No state: an empty array."""
        # an empty array rather than (): diffrax's save buffers need array leaves (with
        # q's trailing axes, for batch-last callers)
        return jnp.zeros((0,) + q.shape[1:], dtype=q.dtype)

    def estimate(self, q, qdot, alpha1, alpha1dot, state, features=None):
        """F [N m] of (21) from the nominal arm (:func:`model_torque`), with the friction
        taken at alpha1 or at qdot (``friction_at``)."""
        v = alpha1 if self.friction_at == "alpha1" else None
        return model_torque(
            self.arm, self.actuator, q, qdot, alpha1dot, alpha1, friction_velocity=v
        )

    def state_rate(self, q, qdot, alpha1, alpha1dot, z2, state, features=None):
        """Zero: the nominal model does not adapt."""
        return jnp.zeros_like(state)

    def acceleration_estimate(self, q, qdot, p_L, state):
        """qddot [rad/s^2] of the nominal arm from (5) at the measured load pressure."""
        return acceleration(self.arm, self.actuator, q, qdot, p_L)


class Backstepping(AbstractController):
    """The PPC backstepping law: alpha1 (18), alpha2 (21)/(30), v (24), u = v/(K_sv a0) (41).

    Attributes:
        actuator: the (known) actuator geometry and hydraulics.
        model: the model term (TBC: nominal model; ANNC: adaptive RBF networks).
        ppc: the prescribed performance envelope (12).
        c1, c2, c3: diagonals of C1 [1/s], C2 [1/s] and C3 [1/s] (the paper's 1, 10, 2000).
    """

    actuator: ActuatorParams
    model: AbstractModelTerm
    ppc: PPC = eqx.field(default_factory=PPC)
    c1: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr, default=(1.0, 1.0))
    c2: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr, default=(10.0, 10.0))
    c3: Float[ArrayLike, "2 *#batch"] = eqx.field(converter=_arr, default=(2000.0, 2000.0))

    batch_last_safe = True

    @property
    def uses_ppc(self) -> bool:
        """True: the transformed error z1 of (12) is defined only inside the envelope."""
        return True

    def gain_table(self) -> dict:
        """The law's named gains: C1 (18), C2 (21)/(30), C3 (24), the envelope's rho0,
        rho_inf and lambda (Definition 2), and the model term's own (the ANNC's Gamma,
        eta, accel_tau)."""
        table = {
            "C1": lambda c: c.c1,
            "C2": lambda c: c.c2,
            "C3": lambda c: c.c3,
            "rho0": lambda c: c.ppc.rho0,
            "rho_inf": lambda c: c.ppc.rho_inf,
            "lambda": lambda c: c.ppc.lam,
        }
        for name, select in self.model.gain_table().items():
            table[name] = lambda c, select=select: select(c.model)
        return table

    def init_state(self, t0, q, qdot, p_L):
        """The model term's initial state (the ANNC's W(0) and filter; none for the TBC)."""
        return self.model.init_state(q, qdot)

    def sampled(self, period: float) -> "Backstepping":
        """The law with its model term as run at period T (the ANNC's filter slowed to T)."""
        return eqx.tree_at(lambda c: c.model, self, self.model.sampled(period))

    def sampled_pressure_factor(self, period: float):
        """The factor by which one period T of zero-order hold multiplies the pressure error
        z3 = p_L - alpha2, per joint: 1 - C3 (1 - exp(-b0 T)) / b0.

        Over a hold the plant's p_L' = v_k - b0 p_L of (2)-(3) integrates exactly to
        p_L(k+1) = exp(-b0 T) p_L(k) + g v_k with g = (1 - exp(-b0 T)) / b0. The law's
        v_k = -C3 z3(k) + b0 p_L(k) + w_k (24) then gives p_L(k+1) = p_L(k) + g (w_k - C3
        z3(k)); w_k and alpha2 move on the arm's time scale, not the pressure loop's, so
        z3(k+1) = (1 - g C3) z3(k) + (slow terms). A magnitude below 1 is necessary for the
        sampled loop to be stable (rail saturation aside; the continuous law only needs
        C3 > 0): the paper's C3 = 2000 under the bench's 5 ms hold gives -6.45."""
        b0 = self.actuator.b0
        return 1.0 - self.c3 * (-jnp.expm1(-b0 * period)) / b0

    # -- step 1 -------------------------------------------------------------------
    def alpha1(self, t, q, demand):
        """alpha1 of (18) and (z1, r) of (12), (17); a function of (t, x1) only."""
        qd, qd_dot = demand_and_rate(demand, t)
        e = q - qd
        rho_t, rho_dot = jax.jvp(lambda s: rho(self.ppc, s), (t,), (jnp.ones_like(t),))
        z1, r = error_state(self.ppc, t, e)
        a1 = qd_dot + e * rho_dot / rho_t - self.c1 * z1 / r
        return a1, (z1, r)

    def alpha1_and_rate(self, t, q, qdot, demand):
        """(alpha1, alpha1dot, z1, r): alpha1dot = d alpha1/dt along xdot1 = x2, exactly."""
        t = jnp.asarray(t, dtype=q.dtype)
        (a1, (z1, r)), (a1dot, _) = jax.jvp(
            lambda s, x: self.alpha1(s, x, demand), (t, q), (jnp.ones_like(t), qdot)
        )
        return a1, a1dot, z1, r

    # -- step 2 -------------------------------------------------------------------
    def alpha2(self, t, q, qdot, mstate, demand):
        """alpha2 of (21) (TBC) or (30) (ANNC), as a function of (t, x1, x2, model state)."""
        a1, a1dot, z1, r = self.alpha1_and_rate(t, q, qdot, demand)
        z2 = qdot - a1
        features = self.model.features(q, qdot, a1, a1dot)
        f = self.model.estimate(q, qdot, a1, a1dot, mstate, **_shared(features))
        l = force_arm(self.actuator, q)
        a2 = (-r * z1 + f - self.c2 * z2) / (self.actuator.A_p * l)
        aux = {"alpha1": a1, "alpha1dot": a1dot, "z1": z1, "z2": z2, "F_hat": f, "l": l}
        return a2, aux | {"features": features}

    # -- step 3 -------------------------------------------------------------------
    def __call__(self, t, q, qdot, p_L, state, demand) -> ControlOutput:
        t = jnp.asarray(t, dtype=q.dtype)
        (a2, aux), a2_jvp = jax.linearize(
            lambda s, x1, x2, m: self.alpha2(s, x1, x2, m, demand), t, q, qdot, state
        )
        state_dot = self.model.state_rate(
            q, qdot, aux["alpha1"], aux["alpha1dot"], aux["z2"], state, **_shared(aux["features"])
        )
        qddot_hat = self.model.acceleration_estimate(q, qdot, p_L, state)
        a2dot, _ = a2_jvp(jnp.ones_like(t), qdot, qddot_hat, state_dot)
        z3 = p_L - a2
        act = self.actuator
        v = -self.c3 * z3 - act.A_p * aux["l"] * aux["z2"] + act.b0 * p_L + a2dot  # (24)
        out = {k: aux[k] for k in ("alpha1", "alpha1dot", "z1", "z2", "F_hat")}
        out["z3"] = z3
        return ControlOutput(u=current_for_drive(act, v), state_dot=state_dot, aux=out)


def lyapunov_v3(ctrl: Backstepping, arm_true: ArmParams, t, q, qdot, p_L, state, demand):
    """V3 of (16): z1'z1/2 + z2' H z2/2 + z3'z3/2 (H of the given arm)."""

    a2, aux = ctrl.alpha2(t, q, qdot, state, demand)
    z1, z2, z3 = aux["z1"], aux["z2"], p_L - a2
    return 0.5 * (z1 @ z1 + z2 @ inertia(arm_true, q) @ z2 + z3 @ z3)


def tbc(
    arm: ArmParams | None = None,
    actuator: ActuatorParams | None = None,
    *,
    friction_at: str = "alpha1",
    **gains,
) -> Backstepping:
    """The traditional backstepping controller of (18), (21), (24), (41) on a nominal model;
    ``friction_at`` as in :class:`NominalModel`."""
    arm = ArmParams() if arm is None else arm
    actuator = ActuatorParams() if actuator is None else actuator
    model = NominalModel(arm=arm, actuator=actuator, friction_at=friction_at)
    return Backstepping(actuator=actuator, model=model, **gains)
