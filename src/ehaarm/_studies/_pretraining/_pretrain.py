"""Offline RBFNN pretraining of W(0) on TBC rollouts (paper Section III-C, (26)-(28), Fig. 6).

The pipeline:

1. **Data** (:func:`collect`): traditional-backstepping (TBC) rollouts on the nominal plant,
   vmapped over a set of demands. Rollouts 0-3 use the scenarios' own demands (sim-tbc,
   sim-uncertain, bench-a, bench-b) from rest at the lower joint limits; the others draw
   amplitudes (0.4-1.2 x the scenarios' 33/34 deg), frequencies omega/pi in 0.3-2.2 1/s per
   joint and offsets that keep the demand inside the joint ranges, and start either from
   rest at the lower joint limits (even index) or from a random in-range angle with a random
   velocity of up to 1 rad/s (odd index), so that the transients the ANNC sees at start-up
   are covered. Each draw uses ``fold_in(key, rollout_index)``. On the saved grid the input
   X = [x1, x2, alpha1, alpha1dot] (alpha1 and its exact rate from
   :meth:`Backstepping.alpha1_and_rate`) and the target F = H alpha1dot + C alpha1 + G + f_v l
   of the simulated plant ((28), :func:`model_torque`) are recorded per joint.
   The start-up transients are kept: the ANNC starts from the same states and needs its
   model there most.
2. **Split**: whole rollouts are held out for validation (every ``holdout_every``-th random
   rollout); the scenario rollouts always train.
3. **Normalisation**: each input is mapped to [-1, 1] from the training data's range widened
   by ``margin`` of that range on each side, so closed-loop inputs slightly outside the
   training set still land inside the cube. Centres: the seeded scrambled Halton set of
   :func:`halton_centres` (seeds 2 s + 1, 2 s + 2 for run seed s); sigma^2 = 1 (section IV).
4. **Target normalisation**: each joint's F is divided by its standard deviation over the
   training set, s_i [N m]; the training loss and the Fig. 6 curve are the MSE of F / s_i
   (dimensionless). The saved weights are multiplied back by s_i, so W'S is F in N m.
5. **Training** (:func:`train`): full-batch Adam in a jitted optax step (one trace for the
   whole run), on the weights, optionally also on the centres and log-widths. Because the
   weights-only problem is linear least squares, :func:`lstsq_weights` gives its exact
   optimum for comparison.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, ArrayLike, Float

from ..._control._backstepping import tbc
from ..._control._demand import SineDemand
from ..._control._rbf import DEFAULT_NODES, RBFNet, gaussian_features, halton_centres, rbf_input
from ..._errors import EhaarmError, SpecError
from ..._model import JOINT_RANGE_DEG, Plant, model_torque
from ..._plots import pyplot
from ..._simulate import OK, SCENARIOS, SolverOptions, simulate
from ..._units import DEG

# The scenarios whose demands are always part of the training set (sim-pid = sim-tbc).
SCENARIO_DEMANDS = ("sim-tbc", "sim-uncertain", "bench-a", "bench-b")
# Ranges of the random demands: amplitude factor on the scenarios' (33, 34) deg, omega / pi.
AMP_FACTOR = (0.4, 1.2)
BASE_AMP_DEG = (33.0, 34.0)
FREQ_PI = (0.3, 2.2)
# Keep random demands this far inside the joint ranges [deg].
EDGE_DEG = 1.0
# Largest initial speed of the random (non-rest) starts [rad/s].
QDOT0_MAX = 1.0
# Paper Fig. 6 goals (MSE of the normalised target, see the module docstring).
MSE_GOALS = (0.1, 0.15)


# ----------------------------------------------------------------------------- data
@dataclasses.dataclass(frozen=True)
class DataConfig:
    """How the training data is generated.

    Attributes:
        rollouts: number of TBC rollouts (the first ones use the scenario demands).
        t1: horizon of each rollout [s]; save_dt: sample spacing [s].
        holdout_every: every n-th random rollout is held out for validation.
        seed: seed of the demand and initial-state draws.
    """

    rollouts: int = 64
    t1: float = 8.0
    save_dt: float = 0.01
    holdout_every: int = 8
    seed: int = 0

    def check(self) -> None:
        """Refuse settings that collect no usable data (a :class:`~ehaarm.SpecError` names
        the field)."""
        if self.rollouts < 2:
            raise SpecError(
                "rollouts", "{rollouts} must be at least 2 (one to train, one to hold out), "
                f"got {self.rollouts}"
            )  # fmt: skip
        if not (self.t1 > 0 and math.isfinite(self.t1)):
            raise SpecError(
                "t1", f"{{t1}} (a rollout's length) must be a positive number of seconds, got "
                f"{self.t1}"
            )  # fmt: skip
        if not (self.save_dt > 0 and math.isfinite(self.save_dt)):
            raise SpecError(
                "save_dt", f"{{save_dt}} must be a positive number of seconds, got {self.save_dt}"
            )
        if self.save_dt > self.t1:
            raise SpecError(
                "t1", f"{{t1}} = {self.t1:g} s is shorter than {{save_dt}} = {self.save_dt:g} s: "
                f"a rollout holds no sample; take {{t1}} >= {self.save_dt:g}"
            )  # fmt: skip
        if self.holdout_every < 2:
            raise SpecError(
                "holdout_every", f"{{holdout_every}} must be >= 2, got {self.holdout_every}"
            )


class Dataset(eqx.Module):
    """TBC rollout samples, with a leading rollout axis.

    X (R, T, 8): [q, qdot, alpha1, alpha1dot] [rad, rad/s, rad/s, rad/s^2]; F (R, T, 2): the
    model term (28) of the simulated plant [N m]; valid (R, T); status (R,); the demands'
    amplitude, omega, offset (R, 2) [rad, rad/s, rad]; q0, qdot0 (R, 2) [rad, rad/s];
    holdout (R,) bool.
    """

    X: Float[ArrayLike, "R T 8"]
    F: Float[ArrayLike, "R T 2"]
    valid: ArrayLike
    status: ArrayLike
    amplitude: ArrayLike
    omega: ArrayLike
    offset: ArrayLike
    q0: ArrayLike
    qdot0: ArrayLike
    holdout: ArrayLike


def demand_set(cfg: DataConfig) -> dict:
    """The rollouts' demands and initial states (numpy arrays, SI units), and the hold-out mask."""
    n_scen = min(len(SCENARIO_DEMANDS), cfg.rollouts - 1)
    lo = np.asarray([r[0] for r in JOINT_RANGE_DEG])
    hi = np.asarray([r[1] for r in JOINT_RANGE_DEG])
    key = jax.random.PRNGKey(cfg.seed)
    amp, om, off, q0, qd0, hold = [], [], [], [], [], []
    for i in range(cfg.rollouts):
        if i < n_scen:
            sc = SCENARIOS[SCENARIO_DEMANDS[i]]
            amp.append(sc.amplitude_deg)
            om.append(np.multiply(sc.freq_pi, math.pi))
            off.append(sc.offset_deg)
            q0.append(sc.q0_deg)
            qd0.append((0.0, 0.0))
            hold.append(False)
            continue
        k = jax.random.split(jax.random.fold_in(key, i), 5)
        a = (
            np.asarray(jax.random.uniform(k[0], (2,), minval=AMP_FACTOR[0], maxval=AMP_FACTOR[1]))
            * BASE_AMP_DEG
        )
        f = np.asarray(jax.random.uniform(k[1], (2,), minval=FREQ_PI[0], maxval=FREQ_PI[1]))
        o_lo, o_hi = lo + a + EDGE_DEG, hi - a - EDGE_DEG
        o = o_lo + (o_hi - o_lo) * np.asarray(jax.random.uniform(k[2], (2,)))
        if i % 2 == 0:
            q, qd = lo, np.zeros(2)
        else:
            q = lo + (hi - lo) * np.asarray(jax.random.uniform(k[3], (2,)))
            qd = np.asarray(jax.random.uniform(k[4], (2,), minval=-QDOT0_MAX, maxval=QDOT0_MAX))
        amp.append(a)
        om.append(f * math.pi)
        off.append(o)
        q0.append(q)
        qd0.append(qd)
        hold.append((i - n_scen) % cfg.holdout_every == cfg.holdout_every - 1)
    hold = np.asarray(hold)
    if not hold.any():  # tiny sets: hold out the last random rollout
        hold[-1] = True
    return {
        "amplitude": np.asarray(amp, float) * DEG,
        "omega": np.asarray(om, float),
        "offset": np.asarray(off, float) * DEG,
        "q0": np.asarray(q0, float) * DEG,
        "qdot0": np.asarray(qd0, float),
        "holdout": hold,
    }


def _rollout_samples(plant, ctrl, demand, q0, qdot0, t1, save_dt, solver):
    r = simulate(plant, ctrl, demand, q0, qdot0=qdot0, t1=t1, save_dt=save_dt, solver=solver)

    def at(t, q, qdot):
        a1, a1dot, _, _ = ctrl.alpha1_and_rate(t, q, qdot, demand)
        f = model_torque(plant.arm, plant.actuator, q, qdot, a1dot, a1)  # (28)
        return rbf_input(q, qdot, a1, a1dot), f

    X, F = jax.vmap(at)(r.ts, r.q, r.qdot)
    return X, F, r.valid, r.status


_collect_batch = eqx.filter_jit(
    eqx.filter_vmap(_rollout_samples, in_axes=(None, None, 0, 0, 0, None, None, None))
)


def collect(
    cfg: DataConfig, plant: Plant | None = None, solver: SolverOptions | None = None
) -> Dataset:
    """Run the TBC rollouts of ``cfg`` (vmapped) and record (X, F) on the save grid."""
    cfg.check()
    plant = Plant() if plant is None else plant
    solver = SolverOptions() if solver is None else solver
    ds = demand_set(cfg)
    demand = SineDemand(ds["amplitude"], ds["omega"], ds["offset"])
    X, F, valid, status = _collect_batch(
        plant,
        tbc(),
        demand,
        jnp.asarray(ds["q0"]),
        jnp.asarray(ds["qdot0"]),
        float(cfg.t1),
        float(cfg.save_dt),
        solver,
    )
    valid = valid & jnp.all(jnp.isfinite(X), axis=-1) & jnp.all(jnp.isfinite(F), axis=-1)
    return Dataset(
        X=X,
        F=F,
        valid=valid,
        status=status,
        amplitude=ds["amplitude"],
        omega=ds["omega"],
        offset=ds["offset"],
        q0=ds["q0"],
        qdot0=ds["qdot0"],
        holdout=ds["holdout"],
    )


def split(data: Dataset) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """((X_train, F_train), (X_val, F_val)) as flat numpy sample arrays; whole rollouts held out."""
    X, F, v = np.asarray(data.X), np.asarray(data.F), np.asarray(data.valid)
    hold = np.asarray(data.holdout)

    def flat(mask):
        m = v & mask[:, None]
        return X[m], F[m]

    return flat(~hold), flat(hold)


def input_ranges(X: np.ndarray, margin: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(in_lo, in_hi): the data's range of each input, widened by ``margin`` x range per side."""
    lo, hi = X.min(axis=0), X.max(axis=0)
    width = np.maximum(hi - lo, 1e-6)
    return lo - margin * width, hi + margin * width


def make_nets(nodes: tuple[int, int], in_lo, in_hi, seed: int = 0) -> tuple[RBFNet, RBFNet]:
    """The two untrained networks: Halton centres (seeds 2s+1, 2s+2), sigma^2 = 1, the given
    input normalisation."""
    return tuple(
        RBFNet(
            centres=halton_centres(k, 2 * seed + 1 + j), sigma2=np.ones(k), in_lo=in_lo, in_hi=in_hi
        )
        for j, k in enumerate(nodes)
    )


def design_matrix(net: RBFNet, X) -> np.ndarray:
    """S(X) for every sample: (n, k), (27)."""
    return np.asarray(jax.jit(jax.vmap(net.features))(jnp.asarray(X)))


def lstsq_weights(net: RBFNet, X, y) -> tuple[np.ndarray, float]:
    """The closed-form least-squares optimum of mean (S(X) w - y)^2 over w, and its loss."""
    A = design_matrix(net, X)
    w, *_ = np.linalg.lstsq(A, np.asarray(y), rcond=None)
    return w, float(np.mean((A @ w - y) ** 2))


# ----------------------------------------------------------------------------- training
class _Fit(eqx.Module):
    """Trainable parameters of one network: weights, centres, log sigma^2."""

    w: Array
    centres: Array
    log_sigma2: Array

    def predict(self, Xn):
        sigma2 = jnp.exp(self.log_sigma2)
        s = jax.vmap(lambda x: gaussian_features(x, self.centres, sigma2))(Xn)
        return s @ self.w


class _LinearFit(eqx.Module):
    """Weights only: the features S(X) are fixed, so they are computed once."""

    w: Array

    def predict(self, S):
        return S @ self.w


def _loss(fit, Xn, y):
    r = fit.predict(Xn) - y
    return jnp.mean(r * r)


# Python side-effect counters: incremented only when the functions are traced, so a test
# can prove that the training loop compiles its step once.
TRACE_COUNTS = {"step": 0, "eval": 0}


@eqx.filter_jit
def _step(diff, static, opt_state, Xn, y, optimiser):
    TRACE_COUNTS["step"] += 1

    def loss(d):
        return _loss(eqx.combine(d, static), Xn, y)

    value, grads = jax.value_and_grad(loss)(diff)
    updates, opt_state = optimiser.update(grads, opt_state, diff)
    return eqx.apply_updates(diff, updates), opt_state, value


@eqx.filter_jit
def _eval(fit, Xn, y):
    TRACE_COUNTS["eval"] += 1
    return _loss(fit, Xn, y)


@dataclasses.dataclass
class TrainResult:
    """One network's training outcome (losses on the normalised target)."""

    net: RBFNet
    weights: np.ndarray  # on the normalised target; multiply by the target scale for N m
    history: np.ndarray  # (steps,) training loss before each update
    val_steps: np.ndarray
    val_history: np.ndarray
    train_loss: float
    val_loss: float
    wall_s: float
    step_s: float


@functools.lru_cache(maxsize=8)
def default_optimiser(steps: int, lr: float = 0.2) -> optax.GradientTransformation:
    """Adam with a cosine decay of the learning rate to 1 % (full batch: a step is an epoch).
    One object per (steps, lr): the jitted step takes it as a static argument, which hashes
    by identity, so a second training of the same settings traces nothing."""
    return optax.adam(optax.cosine_decay_schedule(lr, max(steps, 1), alpha=0.01))


def train(
    net: RBFNet,
    X,
    y,
    *,
    steps: int,
    X_val=None,
    y_val=None,
    train_centres: bool = False,
    optimiser: optax.GradientTransformation | None = None,
    eval_every: int = 10,
    callback: Callable[[int, float, float], None] | None = None,
) -> TrainResult:
    """Full-batch Adam on mean (W'S(X) - y)^2: weights only, or also centres and log-widths.

    The weights start at zero; X is physical input (normalised here by ``net``), y the
    normalised target. ``callback(step, train_loss, val_loss)`` is called every
    ``eval_every`` steps (for a progress bar).
    """
    if steps < 1:
        raise EhaarmError(f"steps must be a positive integer, got {steps}")
    # weights only: the loss is quadratic in w on fixed features, so feed S(X) itself
    prep = jax.vmap(net.normalise) if train_centres else jax.vmap(net.features)
    Xn = prep(jnp.asarray(X))
    y = jnp.asarray(y)
    have_val = X_val is not None and len(X_val) > 0
    Xn_val = prep(jnp.asarray(X_val)) if have_val else None
    y_val = jnp.asarray(y_val) if have_val else None
    if train_centres:
        fit = _Fit(w=jnp.zeros(net.nodes), centres=net.centres, log_sigma2=jnp.log(net.sigma2))
    else:
        fit = _LinearFit(w=jnp.zeros(net.nodes))
    diff, static = eqx.partition(fit, eqx.is_inexact_array)
    optimiser = default_optimiser(int(steps)) if optimiser is None else optimiser
    opt_state = optimiser.init(diff)
    hist = np.empty(steps)
    vsteps, vhist = [], []
    t_start = time.perf_counter()
    t_first = None
    for k in range(steps):
        diff, opt_state, value = _step(diff, static, opt_state, Xn, y, optimiser)
        if k == 0:
            value.block_until_ready()
            t_first = time.perf_counter()
        hist[k] = float(value) if (k % eval_every == 0 or k == steps - 1) else np.nan
        if k % eval_every == 0 or k == steps - 1:
            vl = float(_eval(eqx.combine(diff, static), Xn_val, y_val)) if have_val else math.nan
            vsteps.append(k)
            vhist.append(vl)
            if callback is not None:
                callback(k + 1, hist[k], vl)
    fit = eqx.combine(diff, static)
    train_loss = float(_eval(fit, Xn, y))
    val_loss = float(_eval(fit, Xn_val, y_val)) if have_val else math.nan
    t_end = time.perf_counter()
    step_s = (t_end - t_first) / max(steps - 1, 1)
    if train_centres:
        trained = RBFNet(
            centres=fit.centres, sigma2=jnp.exp(fit.log_sigma2), in_lo=net.in_lo, in_hi=net.in_hi
        )
    else:
        trained = net
    return TrainResult(
        net=trained,
        weights=np.asarray(fit.w),
        history=hist,
        val_steps=np.asarray(vsteps),
        val_history=np.asarray(vhist),
        train_loss=train_loss,
        val_loss=val_loss,
        wall_s=t_end - t_start,
        step_s=step_s,
    )


# ----------------------------------------------------------------------------- end to end
@dataclasses.dataclass
class PretrainResult:
    nets: tuple[RBFNet, RBFNet]
    weights: tuple[np.ndarray, np.ndarray]  # [N m]
    results: tuple[TrainResult, TrainResult]
    lstsq: tuple[dict, dict]
    target_scale: np.ndarray  # (2,) s_i [N m]
    meta: dict


def pretrain(
    nodes: tuple[int, int] = DEFAULT_NODES,
    *,
    steps: int = 3000,
    seed: int = 0,
    train_centres: bool = False,
    data: DataConfig | None = None,
    margin: float = 0.1,
    lr: float = 0.2,
    eval_every: int = 10,
    progress: Callable[[int, int, float, float], None] | None = None,
    end_stops: bool = True,
) -> PretrainResult:
    """Pretrain the ANNC's initial RBF weights W(0) (paper Section III-C, (26)-(28), Fig. 6):
    collect TBC rollouts on the nominal plant (``data``, a :class:`DataConfig`; default 64
    rollouts of 8 s drawn with ``seed``), record the input X = [x1, x2, alpha1, alpha1dot]
    and the target F of (28) per joint, hold out whole rollouts, normalise the inputs to
    [-1, 1] (the training range widened by ``margin`` on each side) and each target by its
    standard deviation, and train both networks of ``nodes`` = (k1, k2) Halton-centred nodes
    (sigma^2 = 1) with ``steps`` full-batch Adam steps from the learning rate ``lr`` (also
    the centres and log-widths with ``train_centres``), comparing with the exact
    least-squares optimum of the weights.

    Returns the networks, the weights [N m] (W'S is F in N m), each network's training
    history, the least-squares comparison and the metadata that a W(0) file records
    (:func:`~ehaarm.weights_bytes`). ``progress(joint, step, train_loss, val_loss)`` reports
    training progress every ``eval_every`` steps; ``end_stops=False`` collects the rollouts
    on the arm without its end stops."""
    if len(nodes) != 2 or any(int(k) != k or k < 1 for k in nodes):
        raise EhaarmError(f"nodes must be two positive integers, got {nodes}")
    if steps < 1:
        raise EhaarmError(f"steps must be a positive integer, got {steps}")
    if not (lr > 0 and math.isfinite(lr)):
        raise EhaarmError(f"the learning rate lr must be a positive number, got {lr}")
    data = DataConfig(seed=seed) if data is None else data
    t0 = time.perf_counter()
    ds = collect(data, Plant() if end_stops else Plant(stops=None))
    jax.block_until_ready(ds.F)
    collect_s = time.perf_counter() - t0
    (Xt, Ft), (Xv, Fv) = split(ds)
    if len(Xt) == 0:
        raise EhaarmError("no valid training samples (every TBC rollout failed)")
    in_lo, in_hi = input_ranges(Xt, margin)
    nets0 = make_nets(tuple(int(k) for k in nodes), in_lo, in_hi, seed)
    scale = Ft.std(axis=0)
    results, lsq, weights, nets = [], [], [], []
    for j in range(2):
        cb = None if progress is None else (lambda k, a, b, j=j: progress(j, k, a, b))
        res = train(
            nets0[j],
            Xt,
            Ft[:, j] / scale[j],
            X_val=Xv,
            y_val=Fv[:, j] / scale[j],
            steps=steps,
            train_centres=train_centres,
            optimiser=default_optimiser(int(steps), float(lr)),
            eval_every=eval_every,
            callback=cb,
        )
        w_ls, loss_ls = lstsq_weights(nets0[j], Xt, Ft[:, j] / scale[j])
        A_val = design_matrix(nets0[j], Xv) if len(Xv) else None
        val_ls = (
            float(np.mean((A_val @ w_ls - Fv[:, j] / scale[j]) ** 2))
            if A_val is not None
            else math.nan
        )
        lsq.append(
            {
                "train_mse_norm": loss_ls,
                "val_mse_norm": val_ls,
                "gap_rel": (res.train_loss - loss_ls) / loss_ls,
                "max_abs_weight_Nm": float(np.abs(w_ls).max() * scale[j]),
            }
        )
        if not (math.isfinite(res.train_loss) and np.all(np.isfinite(res.weights))):
            raise SpecError(
                "lr",
                f"training network {j + 1} diverged (training MSE {res.train_loss:g} after "
                f"{steps} steps from the learning rate {{lr}} = {lr:g}): lower {{lr}} (the "
                "shipped W(0) used 0.02)",
            )
        results.append(res)
        nets.append(res.net)
        weights.append(res.weights * scale[j])
    n_hold = int(np.asarray(ds.holdout).sum())
    status = np.asarray(ds.status)
    meta = {
        "kind": "ehaarm W(0)",
        "paper": "Section III-C, (26)-(28), Fig. 6",
        "nodes": [int(k) for k in nodes],
        "centres": f"scrambled Halton (scipy.stats.qmc), seeds {2 * seed + 1}, {2 * seed + 2}, in [-1, 1]^8",
        "sigma2_initial": 1.0,
        "input": "X = [q1, q2, qdot1, qdot2, alpha1_1, alpha1_2, alpha1dot_1, alpha1dot_2] [rad, rad/s, rad/s, rad/s^2]",
        "input_normalisation": f"affine to [-1, 1] from the training data's range widened by {margin} x range per side",
        "target": "F = H alpha1dot + C alpha1 + G + f_v l of the nominal plant (28), per joint [N m]",
        "target_normalisation": "F_i / s_i, s_i = std of F_i over the training samples; MSE goals apply to it",
        "target_scale_Nm": scale.tolist(),
        "provenance": {
            "controller": "tbc (nominal model, paper gains)",
            "plant": "nominal, " + ("with" if end_stops else "without") + " end stops",
            "rollouts": int(data.rollouts),
            "scenario_rollouts": list(
                SCENARIO_DEMANDS[: min(len(SCENARIO_DEMANDS), data.rollouts - 1)]
            ),
            "random_demands": {
                "amplitude_deg": f"U({AMP_FACTOR[0]}, {AMP_FACTOR[1]}) x {list(BASE_AMP_DEG)}",
                "omega_over_pi": list(FREQ_PI),
                "offset": f"uniform, demand kept {EDGE_DEG} deg inside the joint ranges",
                "start": "even index: rest at the lower joint limits; odd: uniform q0 in "
                f"the joint ranges, qdot0 in +-{QDOT0_MAX} rad/s",
            },
            "demands": {
                "amplitude_deg": (np.asarray(ds.amplitude) / DEG).round(4).tolist(),
                "omega_over_pi": (np.asarray(ds.omega) / math.pi).round(4).tolist(),
                "offset_deg": (np.asarray(ds.offset) / DEG).round(4).tolist(),
                "q0_deg": (np.asarray(ds.q0) / DEG).round(4).tolist(),
                "qdot0": np.asarray(ds.qdot0).round(4).tolist(),
            },
            "horizon_s": data.t1,
            "save_dt_s": data.save_dt,
            "transients": "kept (start-up included)",
            "holdout": {
                "rule": f"every {data.holdout_every}-th random rollout (whole rollouts)",
                "rollouts": np.flatnonzero(np.asarray(ds.holdout)).tolist(),
                "count": n_hold,
            },
            "samples": {"train": int(len(Xt)), "val": int(len(Xv))},
            "failed_rollouts": int(np.sum(status != OK)),
            "seed": seed,
        },
        "training": {
            "optimiser": f"adam, cosine decay from lr {lr} to 1 %",
            "steps": steps,
            "full_batch": True,
            "train_centres": train_centres,
            "collect_s": collect_s,
            "wall_s": [r.wall_s for r in results],
            "step_s": [r.step_s for r in results],
        },
        "mse": {
            "goal_norm": list(MSE_GOALS),
            "train_norm": [r.train_loss for r in results],
            "val_norm": [r.val_loss for r in results],
            "train_raw_Nm2": [r.train_loss * scale[j] ** 2 for j, r in enumerate(results)],
            "val_raw_Nm2": [r.val_loss * scale[j] ** 2 for j, r in enumerate(results)],
            "goal_met_val": [bool(r.val_loss <= g) for r, g in zip(results, MSE_GOALS)],
        },
        "lstsq_weights_only": lsq,
    }
    return PretrainResult(
        nets=tuple(nets),
        weights=tuple(weights),
        results=tuple(results),
        lstsq=tuple(lsq),
        target_scale=scale,
        meta=meta,
    )


def plot_training(res: PretrainResult, *, title: str = ""):
    """Fig. 6: the normalised MSE against the epoch (log y), with the goals and the
    least-squares optimum."""

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for j, ax in enumerate(axes):
        r = res.results[j]
        k = np.arange(1, len(r.history) + 1)
        m = np.isfinite(r.history)
        ax.semilogy(k[m], r.history[m], "C0", lw=1.2, label="train")
        if np.isfinite(r.val_history).any():
            ax.semilogy(r.val_steps + 1, r.val_history, "C1", lw=1.0, label="held-out")
        ax.axhline(MSE_GOALS[j], color="k", ls="--", lw=1.0, label=f"goal {MSE_GOALS[j]:g}")
        ax.axhline(
            res.lstsq[j]["train_mse_norm"],
            color="C2",
            ls=":",
            lw=1.0,
            label="least-squares optimum (train)",
        )
        ax.set_xlabel("epoch (full-batch Adam step)")
        ax.set_ylabel(f"MSE of F{j + 1} / {res.target_scale[j]:.1f} N m")
        ax.set_title(f"joint {j + 1}: {r.net.nodes} nodes")
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def incremental_design(
    Xn: np.ndarray,
    y: np.ndarray,
    goal: float,
    max_nodes: int,
    sigma2: float = 1.0,
    candidates: int = 1000,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, list]:
    """An RBF network grown one node at a time until its training MSE meets ``goal``, in the
    manner of MATLAB's ``newrb``: each new node (width sigma2) is centred on the candidate
    sample whose Gaussian lowers the training error the most (orthogonal least squares:
    the candidates' columns are kept orthogonal to the chosen ones), and the output weights
    are the least-squares fit on the chosen nodes. ``Xn``: (n, 8) normalised inputs; ``y``:
    (n,) normalised target; the candidates are ``candidates`` samples drawn with ``seed``.

    Returns (centres (k, 8), weights (k,), the training MSE after each node)."""
    Xn, y = np.asarray(Xn, float), np.asarray(y, float)
    if not (max_nodes >= 1 and goal > 0 and sigma2 > 0 and len(y) > 0):
        raise EhaarmError("incremental design needs max_nodes >= 1, goal > 0, sigma2 > 0, data")
    n = len(y)
    pick = np.random.default_rng(seed).permutation(n)[: min(candidates, n)]
    sq = np.sum(Xn**2, axis=1)
    Q = np.exp(-(sq[:, None] - 2 * Xn @ Xn[pick].T + sq[pick][None, :]) / sigma2)
    cols = Q.copy()  # the raw candidate columns, for the final least squares
    resid, chosen, curve = y.copy(), [], []
    free = np.ones(len(pick), bool)
    while len(chosen) < max_nodes and free.any():
        norm2 = np.sum(Q**2, axis=0)
        gain = np.where(
            free & (norm2 > 1e-12 * n), (resid @ Q) ** 2 / np.maximum(norm2, 1e-300), -1
        )
        j = int(np.argmax(gain))
        if gain[j] <= 0:
            break
        q = Q[:, j] / np.sqrt(norm2[j])
        resid = resid - (resid @ q) * q
        Q = Q - np.outer(q, q @ Q)  # keep the candidates orthogonal to the chosen columns
        free[j] = False
        chosen.append(j)
        curve.append(float(np.mean(resid**2)))
        if curve[-1] <= goal:
            break
    w, *_ = np.linalg.lstsq(cols[:, chosen], y, rcond=None)
    return Xn[pick[chosen]], w, curve


def pretrain_incremental(
    goals=(0.1, 0.15), max_nodes: int = 300, *, seed: int = 0, margin: float = 0.1
) -> PretrainResult:
    """W(0) by :func:`incremental_design` per joint on the data of :func:`pretrain` (same
    rollouts, normalisations and hold-out), sigma^2 = 1."""
    data = DataConfig(seed=seed)
    t0 = time.perf_counter()
    ds = collect(data, Plant())
    (Xt, Ft), (Xv, Fv) = split(ds)
    collect_s = time.perf_counter() - t0
    in_lo, in_hi = input_ranges(Xt, margin)
    scale = Ft.std(axis=0)
    nets, weights, curves, val = [], [], [], []
    for j in range(2):
        proto = RBFNet(centres=np.zeros((1, 8)), sigma2=np.ones(1), in_lo=in_lo, in_hi=in_hi)
        norm = jax.jit(jax.vmap(proto.normalise))
        c, w, curve = incremental_design(
            np.asarray(norm(jnp.asarray(Xt))), Ft[:, j] / scale[j], goals[j], max_nodes
        )
        net = RBFNet(centres=c, sigma2=np.ones(len(c)), in_lo=in_lo, in_hi=in_hi)
        pred = design_matrix(net, Xv) @ w
        val.append(float(np.mean((pred - Fv[:, j] / scale[j]) ** 2)))
        nets.append(net)
        weights.append(w * scale[j])
        curves.append(curve)
    meta = {
        "kind": "ehaarm W(0)",
        "paper": "Section III-C, (26)-(28), Fig. 6",
        "design": "incremental (newrb-like): a node at the largest residual, least-squares "
        "weights, until the training MSE meets the goal or max_nodes",
        "nodes": [len(c) for c in curves],
        "max_nodes": max_nodes,
        "sigma2": 1.0,
        "target_normalisation": "F_i / s_i, s_i = std of F_i over the training samples; MSE goals apply to it",
        "target_scale_Nm": scale.tolist(),
        "mse": {
            "train_norm": [c[-1] for c in curves],
            "val_norm": val,
            "goal_norm": list(goals),
            "goal_met_train": [c[-1] <= g for c, g in zip(curves, goals)],
            "curve_train_norm": curves,
        },
        "provenance": {"rollouts": int(data.rollouts), "seed": seed, "collect_s": collect_s},
    }
    return nets, weights, meta
