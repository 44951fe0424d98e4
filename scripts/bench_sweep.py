"""Benchmark of the sweep's batched closed loop.

Prints, per controller (TBC, ANNC; PID on request) at --batch samples of --t1 s:
rollouts/s after compilation, compile time, peak memory, the accuracy of the steady max |e|
against a tight-tolerance adaptive reference (core ``simulate``, Tsit5 rtol = atol = 1e-9,
float64), and the ratio against a serial SciPy ``solve_ivp`` baseline whose right-hand side
is the tests' independent NumPy implementation of the same closed loop
(``tests/reference.py``: plant (4)-(8) in the arccos form with the end stops, the PPC
backstepping law (12)-(24) with alpha1dot in closed form and alpha2dot by a complex step
along the closed-loop field; ANNC: RBF features (27), adaptive law (29), the
dirty-derivative estimate of qddot).

    python scripts/bench_sweep.py                 # batch 1024, 20 s rollouts (minutes)
    python scripts/bench_sweep.py --batch 64 --t1 2 --ref-samples 2 --check-samples 16
    python scripts/bench_sweep.py --end-stops-ab 3 --scipy-samples 0 --ref-samples 0 \
        --check-samples 0             # the cost of the end stops, as a ratio

With the ``bench`` extra (numba), it also times the per-trajectory compiled anchor
(``scripts/anchor_numba.py``: the same closed loop as scalar code, one trajectory per
iteration, over the cores) on the same plants, after checking it against the engine on 64
plants, and prints the two rates, their ratio and the limit that the library's arithmetic
allows on this CPU (``--anchor 0`` skips it).

The batch runs as ``ehaarm sweep`` runs it: on a CPU-only host in one pinned worker process
per core (``--cpu-workers``, default auto), else on all local devices (``--cpu-workers 0``
with ``--cpu-devices``: one JAX device per core in this process, or 1 multi-threaded one).
Accuracy is checked twice: the first --check-samples samples are re-run by float64 RK4 at
--check-dt (the step's error over many plants, worst case reported), and --ref-samples
samples against the tight adaptive reference.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import resource
import sys
import time
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

# the independent NumPy closed loop and its SciPy rollout live with the tests
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # (the anchor)
from tests.reference import numpy_loop_for, scipy_rollout  # noqa: E402

DEG = math.pi / 180


def steady_max(e, ts, frm=10.0):
    m = ts >= frm
    return np.max(np.abs(e[m]), axis=0) / DEG if np.any(m) else np.full(2, np.nan)


def reference(name, ctrl, plant, sc, t1, umax):
    import equinox as eqx

    import ehaarm as ea

    @eqx.filter_jit
    def go(plant):
        r = ea.simulate(
            plant,
            ctrl,
            sc.demand(),
            sc.q0(),
            t1=t1,
            umax=umax,
            solver=ea.SolverOptions(rtol=1e-9, atol=1e-9, max_steps=2_000_000),
        )
        m = ea.metrics(r, ea.signals(r, plant, ctrl, sc.demand(), umax), umax)
        return m.steady_max_e, m.rms_e, r.status

    return go(plant)


def peak_rss_mib() -> str:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return f"{own:.0f} MiB" + (f" (largest worker {child:.0f} MiB)" if child > 0 else "")


def _run_batch(
    name, fac, t1, dt, dtype, devices, block, method, workers=0, supply_bar=None, end_stops=True
):
    """(results, wall s, compile s, config) of the sweep's batch runner on factors fac."""
    from ehaarm.sweep import FastSolver, SweepConfig, make_runner

    n = fac.shape[0]
    cfg = SweepConfig(
        controllers=(name,),
        samples=n,
        chunk=n,
        block=block,  # (None: the sweep's default for this controller)
        t1=t1,
        solver=FastSolver(dt=dt, dtype=dtype, method=method),
        supply_bar=supply_bar,
        end_stops=end_stops,
    )
    per_device = max(1, n // (workers or len(devices)))  # (no block larger than the batch needs)
    if cfg.block_of(name) > per_device:
        cfg = dataclasses.replace(cfg, block=per_device)
    with make_runner(cfg, name, devices, workers) as runner:
        tc = runner.compile()
        t0 = time.perf_counter()
        res = runner(fac)
        return res, time.perf_counter() - t0, tc, cfg


def main(argv=None) -> int:
    from ehaarm.sweep import (
        DEFAULT_VARY,
        VarySpec,
        cpu_workers,
        perturbed_plant,
        sample_factors,
        set_cpu_devices,
    )

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--t1", type=float, default=20.0)
    ap.add_argument("--controllers", default="tbc,annc")
    ap.add_argument(
        "--method", default="ck45", help="fixed-step method (default ck45, as ehaarm sweep)"
    )
    ap.add_argument(
        "--dt", default="1/1200", help="step in s, a number or a fraction A/B (default 1/1200)"
    )
    ap.add_argument(
        "--check-dt",
        type=float,
        default=2.5e-4,
        help="step of the float64 RK4 re-run of the first --check-samples (default 2.5e-4)",
    )
    ap.add_argument("--dtype", default="float32")
    ap.add_argument(
        "--cpu-devices",
        default="auto",
        help="JAX CPU devices (default auto: one per core, as ehaarm sweep); 1 for one "
        "multi-threaded device",
    )
    ap.add_argument(
        "--cpu-workers",
        default="auto",
        help="worker processes, one per core (default auto, as ehaarm sweep; 0: this process)",
    )
    ap.add_argument(
        "--block",
        default="auto",
        help="samples per vmapped block on a device (default auto, as ehaarm sweep: 512 for "
        "pid and tbc, 256 for annc)",
    )
    ap.add_argument(
        "--check-samples",
        type=int,
        default=128,
        help="first samples of the batch re-run by float64 RK4 at --check-dt (0: skip)",
    )
    ap.add_argument(
        "--ref-samples", type=int, default=4, help="samples checked against the tight reference"
    )
    ap.add_argument(
        "--supply-bar",
        type=float,
        default=None,
        help="also run the batch with this supply pressure and print its rate as a ratio",
    )
    ap.add_argument(
        "--end-stops-ab",
        type=int,
        default=0,
        metavar="ROUNDS",
        help="also time the batch on the plant without end stops, interleaved with the "
        "default plant for ROUNDS rounds each, and print the ratio of the median rates",
    )
    ap.add_argument(
        "--anchor",
        type=int,
        default=1,
        metavar="ROUNDS",
        help="time the per-trajectory Numba anchor (scripts/anchor_numba.py) against the "
        "engine on the same plants, alternating for ROUNDS rounds, after checking it on 64 "
        "plants; print both rates, their ratio and the arithmetic limit (0: skip; needs the "
        "bench extra)",
    )
    ap.add_argument("--scipy-samples", type=int, default=1)
    ap.add_argument("--scipy-rtol", type=float, default=1e-6)
    ap.add_argument("--scipy-atol", type=float, default=1e-8)
    a = ap.parse_args(argv)
    a.dt = parse_step(ap, a.dt)
    a.block = None if a.block == "auto" else int(a.block)

    set_cpu_devices(a.cpu_devices)
    devices = jax.local_devices()
    workers = cpu_workers(a.cpu_workers)
    where = f"{workers} pinned worker process(es)" if workers else f"{len(devices)} device(s)"
    print(
        f"{where}; batch {a.batch} in blocks of {a.block or 'auto'}, t1 {a.t1} s, "
        f"{a.method} dt {a.dt:.4g} s, {a.dtype}",
        flush=True,
    )
    vary = VarySpec()
    fac = sample_factors(vary, 0, np.arange(a.batch))
    for name in a.controllers.split(","):
        res, wall, tc, cfg = _run_batch(
            name, fac, a.t1, a.dt, a.dtype, devices, a.block, a.method, workers
        )
        rate = a.batch / wall
        st = np.bincount(res["status"], minlength=4)
        print(
            f"[{name}] {rate:.1f} rollouts/s ({wall:.1f} s for {a.batch}, blocks of "
            f"{cfg.block_of(name)}); compile {tc:.1f} s; "
            f"peak RSS {peak_rss_mib()}; status ok/solver/nonfinite/envelope {st.tolist()}",
            flush=True,
        )
        if a.anchor > 0:
            anchor_vs_engine(a, name, fac, res, wall, devices, workers, cfg)
        if a.supply_bar is not None:  # the same batch with the valve's supply pressure
            _, w_s, _, _ = _run_batch(
                name, fac, a.t1, a.dt, a.dtype, devices, a.block, a.method, workers, a.supply_bar
            )
            print(
                f"[{name}] with --supply-bar {a.supply_bar:g}: {a.batch / w_s:.1f} rollouts/s, "
                f"{wall / w_s:.2f} x the plain sweep's rate",
                flush=True,
            )
        if a.end_stops_ab > 0:  # interleaved, so the machine's drift falls on both alike
            args = (name, fac, a.t1, a.dt, a.dtype, devices, a.block, a.method, workers)
            walls = {True: [], False: []}
            for _ in range(a.end_stops_ab):
                for stops in (False, True):
                    walls[stops].append(_run_batch(*args, end_stops=stops)[1])
            on, off = (a.batch / np.median(walls[k]) for k in (True, False))
            print(
                f"[{name}] end stops A/B, {a.end_stops_ab} interleaved rounds: without "
                f"{off:.1f}, with {on:.1f} rollouts/s (medians); with/without {on / off:.2f}",
                flush=True,
            )
        # the step's error over many samples: the same plants by float64 RK4 at a fine step
        if a.check_samples > 0:
            k = min(a.check_samples, a.batch)
            fine, wf, _, _ = _run_batch(
                name, fac[:k], a.t1, a.check_dt, "float64", devices, a.block, "rk4"
            )
            agree = np.mean(fine["status"] == res["status"][:k])
            ok = (fine["status"] == 0) & (res["status"][:k] == 0)
            if np.any(ok):
                d = np.abs(fine["steady_max_e"][ok] - res["steady_max_e"][:k][ok])
                dr = np.abs(fine["rms_e"][ok] - res["rms_e"][:k][ok])
                worst = int(np.flatnonzero(ok)[np.argmax(np.nanmax(d, axis=1))])
                print(
                    f"  vs float64 RK4 dt {a.check_dt:g} on samples 0-{k - 1} ({wf:.0f} s): status agrees on "
                    f"{agree:.1%}; max |d steady max e| {np.nanmax(d):.2e} deg (99th pct "
                    f"{np.nanquantile(d, 0.99):.2e}, worst sample {worst}); max |d rms e| "
                    f"{np.max(dr):.2e} deg",
                    flush=True,
                )
        # accuracy against the tight reference
        sc, umax = cfg.scenario_obj, cfg.saturation
        errs, rms_errs = [], []
        ok_idx = [int(i) for i in np.flatnonzero(res["status"] == 0)]
        for i in ok_idx[: a.ref_samples]:
            plant = perturbed_plant(DEFAULT_VARY, fac[i])
            e_ref, rms_ref, s_ref = reference(name, runner_ctrl(name), plant, sc, a.t1, umax)
            if int(s_ref) != int(res["status"][i]):
                print(f"  sample {i}: status {int(res['status'][i])} vs reference {int(s_ref)}")
            if int(s_ref) == 0:
                d = np.abs(np.asarray(e_ref) - res["steady_max_e"][i])
                errs.append(np.max(d) if np.all(np.isfinite(d)) else np.nan)
                rms_errs.append(np.max(np.abs(np.asarray(rms_ref) - res["rms_e"][i])))
        if errs:
            worst = np.max(errs) if np.all(np.isfinite(errs)) else float("nan")
            print(
                f"  accuracy vs tight reference ({len(errs)} ok samples): max |d steady max e| "
                f"{worst:.2e} deg (nan: t1 < 10 s), max |d rms e| {np.max(rms_errs):.2e} deg",
                flush=True,
            )
        # serial SciPy baseline, same closed loop and accuracy
        walls, e_sp = [], []
        for i in ok_idx[: a.scipy_samples]:
            plant = perturbed_plant(DEFAULT_VARY, fac[i])
            loop, y0 = numpy_loop_for(runner_ctrl(name), plant, sc.demand(), sc.q0(), umax)
            r = scipy_rollout(loop, y0, a.t1, cfg.solver.save_dt, a.scipy_rtol, a.scipy_atol)
            ts = r.ts[r.valid]
            e = loop.signals(ts, r.y[r.valid])["e"]  # [rad]
            walls.append(r.wall)
            e_sp.append(steady_max(e, ts))
            rms = np.sqrt(np.mean(e**2, axis=0)) / DEG
            print(
                f"  scipy RK45 sample {i}: {r.wall:.1f} s, {r.nfev} RHS calls, status {r.status}; steady max|e| "
                f"{np.round(e_sp[-1], 4).tolist()} vs sweep {np.round(res['steady_max_e'][i], 4).tolist()} deg; "
                f"rms e {np.round(rms, 4).tolist()} vs sweep {np.round(res['rms_e'][i], 4).tolist()} deg",
                flush=True,
            )
        if walls:
            base = 1.0 / np.mean(walls)
            print(
                f"  scipy baseline {base:.4f} rollouts/s -> sweep is {rate / base:.0f}x faster",
                flush=True,
            )
    return 0


def anchor_vs_engine(a, name, fac, res, wall, devices, workers, cfg):
    """The Numba anchor's check, its rate against the engine's (alternating rounds, the
    engine's first round being the run above) and the arithmetic limit."""
    import importlib.util

    if importlib.util.find_spec("numba") is None:
        print('  anchor skipped: it needs numba (pip install -e ".[bench]")', flush=True)
        return
    import anchor_numba as an

    from ehaarm.sweep import DEFAULT_VARY, perturbed_plant

    sc, umax = cfg.scenario_obj, cfg.saturation
    print(f"  {an.check(name, fac, a.t1, a.dt, sc, umax, min(64, a.batch))}", flush=True)
    plants = [perturbed_plant(DEFAULT_VARY, f) for f in fac]
    walls, anchor_walls = [wall], []
    for r in range(a.anchor):
        if r > 0:
            walls.append(
                _run_batch(name, fac, a.t1, a.dt, a.dtype, devices, a.block, a.method, workers)[1]
            )
        w_a, out = an.timed(name, plants, sc, umax, a.t1, a.dt)
        anchor_walls.append(w_a)
    same = np.mean(out[:, 0].astype(int) == res["status"])
    eng, anc = a.batch / np.median(walls), a.batch / np.median(anchor_walls)
    print(
        f"  anchor (Numba {an.nb.__version__}, float64, {an.nb.get_num_threads()} threads): "
        f"{anc:.1f} rollouts/s against the engine's {eng:.1f} ({a.anchor} alternating "
        f"round(s), medians): engine / anchor {eng / anc:.2f}; status equal on {same:.1%} "
        f"(float64 against float32)",
        flush=True,
    )
    lim = an.arithmetic_limit(name, a.t1, a.dt, 5 if a.method == "ck45" else 4)
    print(
        f"  {an.limit_line(lim)}: the engine reaches {eng / lim['rate']:.1%} of it, the "
        f"anchor {anc / lim['rate']:.1%}",
        flush=True,
    )


def runner_ctrl(name):
    """The controller the sweep's runner builds for ``name`` (no W(0) file, no gains)."""
    import ehaarm as ea

    if name == "pid":
        return ea.PID()
    if name == "tbc":
        return ea.tbc()
    if name == "annc":
        return ea.load_annc()  # the shipped W(0)
    raise SystemExit(f"unknown controller {name!r}; choose pid, tbc or annc")


def parse_step(ap, text):
    """--dt: a number of seconds or a fraction A/B (1/1200 is not a finite decimal)."""
    num, sep, den = text.partition("/")
    try:
        step = float(num) / float(den) if sep else float(text)
    except (ValueError, ZeroDivisionError):
        ap.error(f"--dt {text!r}: give a number of seconds or a fraction A/B")
    if not (step > 0 and math.isfinite(step)):
        ap.error(f"--dt {text!r}: the step must be a positive number of seconds")
    return step


if __name__ == "__main__":
    sys.exit(main())
