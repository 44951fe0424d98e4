"""Benchmark of the gain tuner: gradient descent (Adam through the fixed-step loop) against a
gradient-free baseline (CMA-ES, evosax) at equal wall time, and the cost of one gradient
step as a ratio to a forward batch of the same plants in the sweep engine.

Both methods start from the same gains (default: the paper's, unstable under the bench's
5 ms hold), train on the same plants, pick their best step on the same validation plants,
and get the same wall-time budget. At a few moments of the budget the best-so-far gains of
each are evaluated on held-out plants (seed 0, disjoint from the training seed); the table
prints the held-out mean loss and the envelope-held rate with its exact interval.

    python scripts/bench_tune.py --quick            # 4 s horizon, small batches (minutes)
    python scripts/bench_tune.py                    # bench-b TBC, 20 s, 16 + 16 plants, 256 held out
    python scripts/bench_tune.py --set C3=1000      # another start
    python scripts/bench_tune.py --ratio-only       # the gradient step's cost, both modes
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import ehaarm as ea  # noqa: E402
from ehaarm.tune import (  # noqa: E402
    batch_value_and_grad,
    draw_plants,
    evaluate,
    gradient_mode,
    initial_theta,
    make_param,
    make_problem,
    summarise,
    tune,
)


def _ratio(ctrl, problem, names, n, scenario):
    """({mode: gradient step [s]} for forward and reverse mode, forward batch in the sweep
    engine [s]) over the same n plants, all on one device."""
    import ehaarm.sweep as sw

    param = make_param(ctrl, names)
    theta = initial_theta(ctrl, param)
    f = jnp.asarray(draw_plants(1, n, problem.perturb))
    t_grad = {}
    for mode in ("forward", "reverse"):
        batch_value_and_grad(theta, param, ctrl, problem, f, mode=mode)  # compile
        t0 = time.perf_counter()
        jax.block_until_ready(batch_value_and_grad(theta, param, ctrl, problem, f, mode=mode))
        t_grad[mode] = time.perf_counter() - t0
    cfg = sw.SweepConfig(
        scenario=scenario,
        controllers=(("c", ctrl),),
        samples=n,
        block=n,
        chunk=n,
        t1=problem.t1,
        vary=sw.VarySpec(
            names=problem.perturb,
            lo=(0.5,) * len(problem.perturb),
            hi=(1.5,) * len(problem.perturb),
            paper_sample0=False,
        ),
    )
    runner = sw.BatchRunner(cfg, "c", jax.local_devices()[:1])
    runner.compile()
    fac = np.asarray(f)
    t0 = time.perf_counter()
    runner(fac)
    t_fwd = time.perf_counter() - t0
    return t_grad, t_fwd


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="4 s horizon, small batches")
    ap.add_argument("--scenario", default="bench-b")
    ap.add_argument("--controller", default="tbc")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--seconds", type=float, default=None, help="wall budget per method")
    ap.add_argument("--ratio-plants", type=int, default=None)
    ap.add_argument("--ratio-only", action="store_true", help="only the gradient cost ratio")
    a = ap.parse_args()
    quick = a.quick
    t1 = 4.0 if quick else None
    batch, heldout = (4, 32) if quick else (16, 256)
    budget = a.seconds or (60.0 if quick else 420.0)
    sc = ea.get_scenario(a.scenario)
    set_gains = ea.set_gains

    ctrl = {"tbc": ea.tbc, "annc": ea.load_annc, "pid": ea.PID}[a.controller]()
    start = {k: float(v) for k, v in (t.split("=") for t in a.set)}
    if start:
        ctrl = set_gains(ctrl, start)
    names = {
        "tbc": ("C1", "C2", "C3"),
        "annc": ("C1", "C2", "C3", "Gamma"),
        "pid": ("kp", "ki", "kd"),
    }[a.controller]
    problem = make_problem(sc, t1=t1, engine="fixed")
    print(
        f"{a.scenario} / {a.controller}, horizon {problem.t1:g} s, {batch} training + {batch} "
        f"validation plants, {heldout} held out, {budget:.0f} s per method; start "
        + ", ".join(
            f"{k}={np.round(np.asarray(v), 4).tolist()}"
            for k, v in ea.get_gains(ctrl).items()
            if k in names
        )
    )
    n_ratio = a.ratio_plants or (16 if quick else 64)
    t_grad, t_fwd = _ratio(ctrl, problem, names, n_ratio, a.scenario)
    auto = gradient_mode(initial_theta(ctrl, make_param(ctrl, names)))
    print(
        f"a forward batch of {n_ratio} plants x {problem.t1:g} s in the sweep engine (float32, "
        f"batch-last, one device): {t_fwd:.2f} s"
    )
    for mode, t in t_grad.items():
        print(
            f"one gradient step over the same plants, {mode} mode (float64, one device): "
            f"{t:.2f} s; ratio {t / t_fwd:.1f}"
            + ("  <- the tuner's choice" if mode == auto else "")
        )
    if a.ratio_only:
        return
    rows = []
    for method in ("adam", "cmaes"):
        res = tune(
            ctrl,
            problem,
            names,
            batch=batch,
            steps=10**6,
            seed=1,
            method=method,
            learning_rate=0.05,
            time_limit_s=budget,
        )
        hist = res.history
        print(
            f"{method}: {len(hist) - 1} steps in {hist[-1]['elapsed_s']:.0f} s, best step {res.best_step}"
        )
        for frac in (0.25, 0.5, 1.0):
            upto = [
                h for h in hist if h["elapsed_s"] <= frac * budget + hist[0]["elapsed_s"]
            ] or hist[:1]
            k = upto[-1]["best_step"]
            g = hist[k]["gains"]
            c = ctrl if k == 0 else set_gains(ctrl, g)
            s = summarise(evaluate(c, problem, n=heldout, seed=0))
            lo, hi = s["envelope_held_ci"]
            rows.append(
                (
                    method,
                    frac * budget,
                    k,
                    s["loss_mean"],
                    s["loss_median"],
                    s["envelope_held_frac"],
                    lo,
                    hi,
                )
            )
    print(
        f"\n{'method':6s} {'wall s':>7s} {'step':>5s} {'held-out mean':>14s} {'median':>9s}  envelope held [95 % CI]"
    )
    for m, w, k, mean, med, held, lo, hi in rows:
        print(
            f"{m:6s} {w:7.0f} {k:5d} {mean:14.2f} {med:9.2f}  {100 * held:5.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"
        )


if __name__ == "__main__":
    main()
