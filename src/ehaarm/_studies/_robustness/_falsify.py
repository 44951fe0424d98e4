"""Worst-case search (falsification): the plant in a box of the sweep's parameters with the
smallest envelope margin, found with as few rollouts as possible.

A Monte Carlo sweep says how often a controller holds its envelope; falsification looks for
a plant that breaks it. The robustness degree is the sweep's own: the envelope margin
(:func:`ehaarm.envelope_margin`, the error's distance to the envelope as a fraction of its
half-width) minimised over the run's saved times, ``min_margin``. A run that leaves the
envelope (or whose state becomes non-finite) is a violation; its score is
min(min_margin, 0) - (t1 - t_stop) / t1, so that an earlier violation ranks worse.

Four methods, each on the sweep's fixed-step loop, every start and hyperparameter drawn
from the seed alone:

- ``random``: uniform draws in the box, exactly the sweep's samples of the same seed (the
  Monte Carlo baseline);
- ``corners``: the box's 2^D corners in an order drawn from the seed (corners not yet drawn
  only; beyond 2^20 corners, random corners), then the random search's draws: the vertex
  test of robust control, as Breach's global Nelder-Mead starts with the corners of its
  box;
- ``cmaes``: CMA-ES (evosax) on the box scaled to [0, 1]^D, from its centre with a step of
  :data:`CMAES_SIGMA`, each generation of ``population`` candidates evaluated as one batch;
  candidates are clipped into the box (what is evaluated is what is told);
- ``gradient``: Adam (optax) on a smooth surrogate of the margin, its soft minimum over the
  saved times, -tau log sum exp(-m(t) / tau) (tau :data:`SOFT_TAU`), differentiated in
  reverse mode through the fast loop (float64, per sample, checkpointed), from
  ``population`` starts (the sweep's first samples), projected onto the box after each step.
  Parameters through which the loop has no useful gradient (an encoder's whole counts, a
  sampled delay's whole periods) keep their start's value (``held``). Each start's first
  point is evaluated by the forward program too, which measures a gradient pass's cost
  relative to a forward rollout (``gradient_cost``); a gradient pass counts as one
  simulation and that many forward-equivalents. A pass whose margin reaches 0 (or whose
  state blows up) is confirmed on the forward program, which stops at the envelope as the
  sweep's does: the batch's forward cost more, the same plants.

Each method stops at the first violation (``until="violation"``) or spends the budget. The
simulations to the first violation count rollouts in the order evaluated, within a batch by
its rows.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..._control._ppc import margin_within
from ..._errors import SpecError
from ..._errors import template_text as _text
from ..._io import OutputFolder, json_text, read_json, write_all
from ..._plots import figure_bytes, pyplot
from ..._simulate import ENVELOPE, NONFINITE, STATUS_NAMES, cast_floats, fast_signals
from ._config import SweepConfig
from ._replay import config_from_settings, replay_factors
from ._sampling import MAX_SAMPLES, perturbed_plant, sample_factors
from ._workers import make_runner

FALSIFY_METHODS = ("cmaes", "corners", "gradient", "random")
"""The search methods of :func:`falsify`."""
UNTIL = ("violation", "budget")
SOFT_TAU = 0.02  # the soft minimum's temperature [fraction of the envelope's half-width]
CMAES_SIGMA = 0.25  # CMA-ES's initial step, on the box scaled to [0, 1]
ADAM_RATE = 0.05  # the gradient method's Adam step, on the box scaled to [0, 1]
NO_GRADIENT = ("encoder_counts", "delay")
"""Box parameters the gradient method holds at their start's value: the loop sees them in
whole steps (counts, periods), so their gradient is zero or meaningless."""
MAX_BUDGET = 1_000_000
MAX_POPULATION = 4096  # a batch runs at once: its memory grows with it


@dataclasses.dataclass
class FalsifyResult:
    """One method's search: the worst plant found and what it cost.

    Attributes:
        method: "cmaes", "corners", "gradient" or "random".
        names, lo, hi: the box.
        rollouts: simulations run (forward rollouts and gradient passes).
        forward_equivalent: their cost in forward rollouts (a gradient pass counts
            ``gradient_cost``).
        first_violation: the simulations up to and including the first violating one, or None.
        worst: the worst plant: factors (dict), score, margin, status, t_stop, its sample
            index (its sensor noise key) and, from its saved trajectory, the time [s] and
            joint (1 or 2) of the smallest margin.
        history: (simulations, best score so far) after each batch.
        wall_s, compile_s: wall time of the search and, within it, of compiling.
        gradient_cost: a gradient pass's measured cost in forward rollouts (gradient only).
        held: parameters the method could not move (gradient only).
    """

    method: str
    names: tuple
    lo: tuple
    hi: tuple
    rollouts: int
    forward_equivalent: float
    first_violation: int | None
    worst: dict
    history: list
    wall_s: float
    compile_s: float
    gradient_cost: float | None = None
    held: tuple = ()

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["names"], d["lo"], d["hi"], d["held"] = (
            list(d[k]) for k in ("names", "lo", "hi", "held")
        )
        return d


def box_of(cfg: SweepConfig) -> SweepConfig:
    """``cfg`` with its ``vary`` ranges as a box: every point a draw of its own (no paper's
    case as sample 0)."""
    if not cfg.vary.paper_sample0:
        return cfg
    return dataclasses.replace(cfg, vary=dataclasses.replace(cfg.vary, paper_sample0=False))


def check_search(cfg: SweepConfig, method: str, budget, population, until: str) -> None:
    """One line (:class:`SpecError`) for a search that cannot run: an unknown method or
    stopping rule, a budget that is not a whole number in [population, MAX_BUDGET]."""
    if method not in FALSIFY_METHODS:
        raise SpecError(
            "method", f"{{method}} must be one of {', '.join(FALSIFY_METHODS)}, got "
            f"{_text(repr(method))}"
        )  # fmt: skip
    if until not in UNTIL:
        raise SpecError("until", f"{{until}} must be violation or budget, got {_text(repr(until))}")
    for name, v in (("population", population), ("budget", budget)):
        if isinstance(v, bool) or not (isinstance(v, (int, np.integer)) and v >= 1):
            raise SpecError(name, f"{{{name}}} must be a positive integer, got {_text(v)}")
    if not 2 <= population <= MAX_POPULATION:
        raise SpecError(
            "population", f"{{population}} must be in [2, {MAX_POPULATION}] (a batch runs at "
            f"once), got {population}"
        )  # fmt: skip
    if budget < population:
        raise SpecError(
            "budget", f"{{budget}} {budget} is below the population ({{population}} "
            f"{population}): one batch would not fit; give a budget of {population} or more"
        )  # fmt: skip
    if budget > MAX_BUDGET:
        raise SpecError("budget", f"{{budget}} {budget} is more than {MAX_BUDGET}")
    if len(cfg.controllers) != 1:
        raise SpecError("controllers", "falsify one controller at a time ({controllers})")
    if cfg.vary.design != "random" or cfg.vary.radius is not None:
        raise SpecError("vary", "{vary}: a falsification box is uniform NAME=LO:HI ranges only")
    if cfg.vary.dist != "uniform":
        raise SpecError("vary", "{vary}: a falsification box is uniform (no lognormal)")
    held = [n for n in cfg.vary.names if n in NO_GRADIENT]
    if method == "gradient" and len(held) == len(cfg.vary.names):
        raise SpecError(
            "method", f"{{method}} gradient has nothing to move: {', '.join(held)} have no "
            "useful gradient; use cmaes or random"
        )  # fmt: skip


def score(margin, status, t_stop, t1):
    """The robustness score of runs (lower is worse): the margin where the run held, else
    min(margin, 0) - (t1 - t_stop) / t1 (status ENVELOPE or NONFINITE, or margin <= 0)."""
    margin, status, t_stop = (np.asarray(a, dtype=float) for a in (margin, status, t_stop))
    bad = violated(margin, status)
    m = np.where(np.isfinite(margin), margin, 0.0)
    return np.where(bad, np.minimum(m, 0.0) - (t1 - t_stop) / t1, m)


def violated(margin, status):
    """Whether runs left the envelope (status ENVELOPE or a margin <= 0) or blew up."""
    status = np.asarray(status)
    margin = np.asarray(margin, dtype=float)
    return (status == int(ENVELOPE)) | (status == int(NONFINITE)) | ~(margin > 0)


class _Tracker:
    """The simulations, their cost, the best score and the first violation of a search."""

    def __init__(self, budget, t1):
        self.budget, self.t1 = budget, t1
        self.rollouts, self.cost, self.first = 0, 0.0, None
        self.best = (math.inf, None, None)  # (score, factors, record)
        self.history = []

    @property
    def left(self) -> int:
        return self.budget - self.rollouts

    def add(self, x, margin, status, t_stop, indices, cost_each=1.0):
        s = score(margin, status, t_stop, self.t1)
        bad = violated(margin, status)
        if self.first is None and bad.any():
            self.first = self.rollouts + int(np.argmax(bad)) + 1
        i = int(np.argmin(s))
        if s[i] < self.best[0]:
            rec = {"margin": float(margin[i]), "status": STATUS_NAMES[int(status[i])],
                   "t_stop": float(t_stop[i]), "index": int(indices[i])}  # fmt: skip
            self.best = (float(s[i]), np.asarray(x[i], float), rec)
        self.rollouts += len(s)
        self.cost += cost_each * len(s)
        self.history.append((self.rollouts, self.best[0]))
        return bad.any()


def _box(cfg):
    lo, hi = np.asarray(cfg.vary.lo, float), np.asarray(cfg.vary.hi, float)
    return lo, hi


def _to_box(cfg, u):
    """Points of [0, 1]^D as the box's values (clipped in, quantised as the sweep's)."""
    lo, hi = _box(cfg)
    x = lo + np.clip(np.asarray(u, float), 0.0, 1.0) * (hi - lo)
    return cfg.vary.quantised(x)


def falsify(
    cfg: SweepConfig,
    method: str = "cmaes",
    budget: int = 512,
    *,
    population: int = 16,
    until: str = "violation",
    log=None,
) -> FalsifyResult:
    """Search the box of ``cfg`` (a :class:`~ehaarm.sweep.SweepConfig` of one controller:
    its scenario, horizon, gains, plant options, fixed-step solver, seed and ``vary`` ranges,
    uniform, the paper's case left out) for the plant with the smallest envelope margin, by ``method`` (see
    the module), with at most ``budget`` simulations in batches of ``population``; stops at the
    first violation unless ``until="budget"``. The forward rollouts of a batch run on the
    local devices side by side (one block each: ``ehaarm falsify`` makes one CPU device per
    core); ``log``: a callable for progress lines."""
    cfg = box_of(cfg)
    check_search(cfg, method, budget, population, until)
    devices = jax.local_devices()
    block = -(-int(population) // len(devices))  # a batch: one block per device
    cfg = dataclasses.replace(cfg, block=block)
    name = cfg.labels[0]
    t0 = time.perf_counter()
    track = _Tracker(int(budget), cfg.horizon)
    say = log or (lambda m: None)
    with make_runner(cfg, name, devices) as run:
        compile_s = run.compile()
        noisy = cfg.nominal_plant().sensors is not None

        def forward(x, indices):
            r = run(np.asarray(x, float), np.asarray(indices)) if noisy else run(np.asarray(x))
            return r["min_margin"], r["status"], r["t_stop"]

        extra = {}
        if method == "random":
            _random(cfg, track, forward, population, until)
        elif method == "corners":
            _corners(cfg, track, forward, population, until)
        elif method == "cmaes":
            _cmaes(cfg, track, forward, population, until)
        else:
            t_c = time.perf_counter()
            grad = soft_margin_gradient(cfg, name, population)
            compile_s += time.perf_counter() - t_c
            extra = _gradient(cfg, track, forward, grad, population, until, say)
        say(f"{method}: {track.rollouts} simulations, best score {track.best[0]:.4g}")
        x_best, rec = track.best[1], track.best[2]
        worst = {"factors": dict(zip(cfg.vary.names, x_best.tolist())), "score": track.best[0],
                 **rec, **_minimum_of(cfg, name, x_best, rec["index"])}  # fmt: skip
    return FalsifyResult(
        method=method,
        names=cfg.vary.names,
        lo=cfg.vary.lo,
        hi=cfg.vary.hi,
        rollouts=track.rollouts,
        forward_equivalent=float(track.cost),
        first_violation=track.first,
        worst=worst,
        history=[list(h) for h in track.history],
        wall_s=time.perf_counter() - t0,
        compile_s=float(compile_s),
        **extra,
    )


def _minimum_of(cfg, name, x, index) -> dict:
    """The time [s] and joint (1, 2) of the smallest margin along the worst plant's saved
    trajectory (the sweep's block program, as a replay runs it)."""
    rep = replay_factors(cfg, name, x, index, "fixed")
    a = rep.arrays
    per_joint = np.stack(
        [np.asarray(margin_within(*(a[k][None, :, j] for k in ("e", "bound_lo", "bound_hi"))))
         for j in range(2)], axis=1)  # fmt: skip
    k = np.unravel_index(int(np.nanargmin(per_joint)), per_joint.shape)
    return {"t_min_s": float(a["t"][k[0]]), "joint": int(k[1]) + 1}


def _random(cfg, track, forward, population, until, first=0):
    """Uniform draws: the sweep's samples first, first + 1, ... of the seed."""
    while track.left > 0:
        idx = np.arange(track.rollouts, track.rollouts + min(population, track.left))
        x = sample_factors(cfg.vary, cfg.seed, idx - first)
        if track.add(x, *forward(x, idx), idx) and until == "violation":
            return


MAX_CORNER_BITS = 20  # up to 2^20 corners drawn without repeats, beyond that at random
CORNER_STREAM = 0x636F726E  # the corners' random stream, apart from the sweep's samples


def corners_of(cfg, n: int) -> np.ndarray:
    """The first n corners of the box of ``cfg`` (n, D) in the order that its seed draws:
    without repeats for D <= MAX_CORNER_BITS, at most 2^D of them."""
    lo, hi = _box(cfg)
    d = lo.size
    rng = np.random.default_rng([int(cfg.seed) % 2**63, CORNER_STREAM])
    if d <= MAX_CORNER_BITS:
        order = rng.permutation(2**d)[:n]
        bits = (order[:, None] >> np.arange(d)) & 1
    else:
        bits = rng.integers(0, 2, (n, d))
    return cfg.vary.quantised(np.where(bits == 1, hi, lo))


def _corners(cfg, track, forward, population, until):
    """The box's corners (:func:`corners_of`) in batches, then uniform draws."""
    d = len(cfg.vary.names)
    n_corners = min(track.left, 2**d if d <= MAX_CORNER_BITS else track.left)
    pts = corners_of(cfg, n_corners)
    for at in range(0, n_corners, population):
        x = pts[at : at + population]
        idx = np.arange(track.rollouts, track.rollouts + len(x))
        if track.add(x, *forward(x, idx), idx) and until == "violation":
            return
    _random(cfg, track, forward, population, until, first=track.rollouts)


def _cmaes(cfg, track, forward, population, until):
    from evosax.algorithms import CMA_ES  # (as the tuner: evosax adds ~1 s to an import)

    d = len(cfg.vary.names)
    with jax.enable_x64(False), jax.numpy_rank_promotion("allow"):  # (evosax broadcasts)
        x0 = jnp.full((d,), 0.5, jnp.float32)
        es = CMA_ES(population_size=population, solution=x0)
        params = es.default_params.replace(std_init=CMAES_SIGMA)
        key = jax.random.PRNGKey(int(cfg.seed) % 2**32)
        key, k0 = jax.random.split(key)
        state = es.init(k0, x0, params)
    while track.left >= population:
        with jax.enable_x64(False), jax.numpy_rank_promotion("allow"):
            key, k1, k2 = jax.random.split(key, 3)
            us, state = es.ask(k1, state, params)
        u = np.clip(np.asarray(us, float), 0.0, 1.0)
        x = _to_box(cfg, u)
        idx = np.arange(track.rollouts, track.rollouts + population)
        margin, status, t_stop = forward(x, idx)
        stop = track.add(x, margin, status, t_stop, idx)
        if stop and until == "violation":
            return
        fit = score(margin, status, t_stop, cfg.horizon)
        with jax.enable_x64(False), jax.numpy_rank_promotion("allow"):
            state, _ = es.tell(k2, jnp.asarray(u, jnp.float32), jnp.asarray(fit, jnp.float32),
                               state, params)  # fmt: skip


def soft_margin_gradient(cfg, name: str, population: int):
    """The compiled batch of ``population`` plants of ``cfg``'s box: (factors (K, D), sample
    indices (K,)) -> (soft-min margin (K,), (hard-min margin, status, t_stop), its gradient in
    the factors (K, D)), in float64, reverse mode per sample through the checkpointed fast
    loop (``stop=False``: the law runs on past the envelope, so a violating plant's margins
    turn non-finite; the hard minimum then takes -1 for them)."""
    noisy = cfg.nominal_plant().sensors is not None
    program = _soft_program(cfg, name, noisy)
    with jax.enable_x64(True):
        d = len(cfg.vary.names)
        spec = (jax.ShapeDtypeStruct((population, d), jnp.float64),
                jax.ShapeDtypeStruct((population,), jnp.uint32))  # fmt: skip
        compiled = program.lower(*spec).compile()

    def grad(x, idx):
        with jax.enable_x64(True):
            (val, aux), g = compiled(jnp.asarray(x, jnp.float64), jnp.asarray(idx, jnp.uint32))
            return np.asarray(val), tuple(np.asarray(a) for a in aux), np.asarray(g)

    return grad


def _soft_program(cfg, name, noisy):
    """The jitted batch of (soft-min margin, (hard-min margin, status)) and its gradient in
    the box's values, per sample, in float64 (reverse mode through the checkpointed loop)."""
    sc = cfg.scenario_obj
    with jax.enable_x64(True):
        f64 = jnp.float64
        ctrl = cast_floats(cfg.controller(name), f64)
        demand, q0 = cast_floats(sc.demand(), f64), cast_floats(sc.q0(), f64)
        umax = jnp.asarray(cfg.saturation, f64)
        nominal = cast_floats(cfg.nominal_plant(), f64)
    solver = dataclasses.replace(cfg.solver, dtype="float64")
    names, t1, period = cfg.vary.names, cfg.horizon, sc.sample_period

    def soft(x, i):
        plant = perturbed_plant(names, x, nominal)
        if noisy:
            plant = dataclasses.replace(plant, sensors=plant.sensors.for_sample(i))
        r, s = fast_signals(plant, ctrl, demand, q0, umax, t1, solver, stop=False,
                            sample_period=period, layout="per-sample", checkpoint=True)  # fmt: skip
        m = s.margin
        finite = jnp.isfinite(m)
        m_safe = jnp.where(finite, m, -1.0)  # (a blown-up run: its score says so)
        value = -SOFT_TAU * jax.nn.logsumexp(-m_safe / SOFT_TAU)
        return value, (jnp.min(m_safe), r.status, r.t_stop)

    return jax.jit(jax.vmap(jax.value_and_grad(soft, has_aux=True)))


def _gradient(cfg, track, forward, grad, population, until, say) -> dict:
    """Projected Adam from the sweep's first ``population`` samples; ``grad(x, idx)`` gives
    (value, (hard-min margin, status, t_stop), d value / d x) of a batch."""
    lo, hi = _box(cfg)
    held = tuple(n for n in cfg.vary.names if n in NO_GRADIENT)
    free = np.array([n not in NO_GRADIENT for n in cfg.vary.names], float)
    idx = np.arange(population)
    x = sample_factors(cfg.vary, cfg.seed, idx)  # the starts: the sweep's first samples
    u = (x - lo) / np.where(hi > lo, hi - lo, 1.0)
    t_f = time.perf_counter()
    hit = track.add(x, *forward(x, idx), idx)  # the starts, forward: the cost's yardstick
    t_fwd = time.perf_counter() - t_f
    if hit and until == "violation":
        return {"gradient_cost": None, "held": held}
    opt = optax.adam(ADAM_RATE)
    with jax.enable_x64(True):
        state = opt.init(jnp.asarray(u))
    ratio = None
    while track.left >= population:
        t_g = time.perf_counter()
        val, (hard, status, t_stop), g = grad(x, idx)
        if ratio is None:
            ratio = (time.perf_counter() - t_g) / max(t_fwd, 1e-9)
            say(f"gradient: a gradient pass costs {ratio:.2f} forward rollouts")
        suspect = violated(hard, status) | ~np.isfinite(val)
        if suspect.any():  # confirm on the forward program, which stops at the envelope
            m_f, s_f, t_f = forward(x, idx)
            hard = np.where(suspect, m_f, hard)
            status = np.where(suspect, s_f, status)
            t_stop = np.where(suspect, t_f, t_stop)
        hit = track.add(x, hard, status, t_stop, idx, cost_each=ratio)
        if suspect.any():  # (the confirmation re-runs the batch: its cost, the same plants)
            track.cost += float(len(x))
        if hit and until == "violation":
            break
        g_u = np.where(np.isfinite(g), g, 0.0) * (hi - lo)[None, :] * free[None, :]
        # each start's gradient to a largest entry of 1: near the envelope the transform's
        # gradient grows without bound, and Adam's steps do not depend on its scale
        top = np.max(np.abs(g_u), axis=1, keepdims=True)
        g_u = np.where(top > 0, g_u / np.where(top > 0, top, 1.0), 0.0)
        with jax.enable_x64(True):
            step, state = opt.update(jnp.asarray(g_u), state)
        u = np.clip(u + np.asarray(step), 0.0, 1.0)
        x = _to_box(cfg, u)
    return {"gradient_cost": ratio, "held": held}


def plot_falsification(results, title: str = ""):
    """The best score against simulations of each method's search (a figure)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    for res in results:
        h = np.asarray(res.history, float)
        ax.step(h[:, 0], h[:, 1], where="post", label=res.method)
        if res.first_violation is not None:
            ax.axvline(res.first_violation, ls=":", lw=1, color=ax.lines[-1].get_color())
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("simulations")
    ax.set_ylabel("best score (envelope margin; < 0: violated)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    return fig


FALSIFY_FILES = ("falsify.json", "falsify.png")
"""The files :func:`run_falsification` writes into its folder."""


def run_falsification(
    cfg: SweepConfig,
    out,
    methods=FALSIFY_METHODS,
    budget: int = 512,
    *,
    population: int = 16,
    until: str = "violation",
    overwrite: bool = False,
    log=print,
    inputs=None,
) -> dict:
    """Run each of ``methods`` on the box of ``cfg`` (:func:`falsify`) and write
    ``falsify.json`` (the settings, every method's result, the worst plant over them and the
    command that replays it) and ``falsify.png`` (:func:`plot_falsification`) into the folder
    ``out`` (:class:`~ehaarm.OutputFolder`: refused if it holds files another command
    wrote, unless ``overwrite``; and an input file inside it under a name it writes,
    ``inputs``: {name: path}, default the W(0) file ``cfg.w0``). Returns the JSON
    document."""
    cfg = box_of(cfg)
    methods = tuple(methods)
    if not methods or len(set(methods)) != len(methods):
        raise SpecError(
            "method", "{method}: name each method once (cmaes, corners, gradient, random)"
        )
    for m in methods:
        check_search(cfg, m, budget, population, until)
    cfg.check_controllers()
    inputs = {"w0": cfg.w0} if inputs is None else inputs
    folder = OutputFolder(out, "falsify", FALSIFY_FILES, overwrite=overwrite, inputs=inputs)
    results = []
    for m in methods:
        log(f"{m}: searching {len(cfg.vary.names)} parameters, budget {budget}, population "
            f"{population}")  # fmt: skip
        results.append(falsify(cfg, m, budget, population=population, until=until, log=log))
    worst = min(results, key=lambda r: r.worst["score"])
    path = Path(out) / "falsify.json"
    doc = {
        "schema_version": 1,
        "command": "ehaarm falsify",
        "sweep": cfg.to_dict(),
        "budget": int(budget),
        "population": int(population),
        "until": until,
        "methods": {r.method: r.to_dict() for r in results},
        "worst": {"method": worst.method, **worst.worst},
        "replay": f"ehaarm simulate --from-falsify {path} --out worst.npz",
    }
    title = (f"{cfg.scenario}, {cfg.labels[0].upper()}: best score against simulations "
             f"(budget {budget})")  # fmt: skip
    folder.record()
    write_all({path: json_text(doc).encode(),
               Path(out) / "falsify.png": figure_bytes(plot_falsification(results, title),
                                                       "falsify.png")})  # fmt: skip
    return doc


def format_falsification(doc: dict) -> str:
    """A falsification's result as text: per method, the simulations and their cost, the
    first violation and the best score; then the worst plant and its replay command."""
    lines = [f"  {'method':9s} {'sims':>6s} {'fwd-equiv':>10s} {'first viol.':>11s} "
             f"{'best score':>10s} {'wall s':>7s}"]  # fmt: skip
    for m, r in doc["methods"].items():
        first = "-" if r["first_violation"] is None else str(r["first_violation"])
        lines.append(f"  {m:9s} {r['rollouts']:6d} {r['forward_equivalent']:10.1f} {first:>11s} "
                     f"{r['worst']['score']:10.4f} {r['wall_s']:7.1f}")  # fmt: skip
        if r.get("held"):
            lines.append(f"    ({m} held {', '.join(r['held'])} at their starts: no gradient)")
        if r.get("gradient_cost"):
            lines.append(f"    (a gradient pass cost {r['gradient_cost']:.2f} forward rollouts)")
    w = doc["worst"]
    where = f"{w['margin']:.4f} at t = {w['t_min_s']:.2f} s on joint {w['joint']}"
    if w["score"] <= 0:
        verdict = (f"left the envelope ({w['status']} at t = {w['t_stop']:.3f} s); its "
                   f"smallest saved margin {where}")  # fmt: skip
    else:
        verdict = f"held the envelope; its smallest margin {where}"
    lines.append(f"  worst plant ({w['method']}): {verdict}")
    lines.append("    " + ", ".join(f"{k} {v:.4g}" for k, v in w["factors"].items()))
    lines.append(f"  replay: {doc['replay']}")
    return "\n".join(lines)


def replay_worst(path, method: str | None = None, engine: str = "adaptive"):
    """Re-simulate the worst plant of a falsification result ``path`` (``falsify.json``):
    the worst over its methods or ``method``'s, on the adaptive solver (or ``engine``
    "fixed": the search's block program). Returns (:class:`~ehaarm.sweep.Replay`, the
    search's record of that plant)."""
    where = _text(repr(str(path)))
    doc = read_json(path, "falsification result")
    ok = isinstance(doc, dict) and doc.get("command") == "ehaarm falsify"
    ok = ok and isinstance(doc.get("methods"), dict) and isinstance(doc.get("sweep"), dict)
    if not ok:
        raise SpecError("from_falsify", f"{{from_falsify}} {where} is not a falsification result")
    if method is None:
        rec = doc.get("worst")
    elif method in doc["methods"]:
        rec = doc["methods"][method]
        rec = rec.get("worst") if isinstance(rec, dict) else None
    else:
        raise SpecError(
            "method", f"{{method}} {_text(repr(method))}: {where} holds "
            f"{', '.join(doc['methods'])}"
        )  # fmt: skip
    cfg = config_from_settings(doc["sweep"], "from_falsify", where, path)
    damaged = f"{{from_falsify}} {where}: its worst plant"
    try:
        x = [float(rec["factors"][n]) for n in cfg.vary.names]
        index = rec["index"]
    except (TypeError, KeyError, ValueError):
        raise SpecError("from_falsify", f"{damaged} is not readable") from None
    # what a search writes: an index of its samples, factors inside its box
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < MAX_SAMPLES:
        raise SpecError(
            "from_falsify", f"{damaged} has the sample index {_text(repr(index))}, which no "
            f"search gives (an integer in [0, {MAX_SAMPLES})): the file was edited or damaged"
        )  # fmt: skip
    for name, v, lo, hi in zip(cfg.vary.names, x, cfg.vary.lo, cfg.vary.hi):
        slack = 1e-9 * max(abs(lo), abs(hi), 1.0)  # (lo + u (hi - lo) rounds)
        if not lo - slack <= v <= hi + slack:
            raise SpecError(
                "from_falsify", f"{damaged} has {name} = {v:g}, outside the searched box "
                f"[{lo:g}, {hi:g}]: the file was edited or damaged"
            )  # fmt: skip
    return replay_factors(cfg, cfg.labels[0], x, index, engine), rec
