"""Benchmark of the sweep's batched closed loop (issue 5).

Prints, per controller (TBC, ANNC) at --batch samples of --t1 s: rollouts/s after
compilation, compile time, peak memory, the accuracy of the steady max |e| against a
tight-tolerance adaptive reference (core ``simulate``, Tsit5 rtol = atol = 1e-9, float64),
and the ratio against a serial SciPy ``solve_ivp`` baseline whose right-hand side is an
independent NumPy implementation of the same closed loop (plant (4)-(8) in the arccos form,
the PPC backstepping law (12)-(24) with alpha1dot by complex step and alpha2dot by a central
difference along the closed-loop field; ANNC: RBF features (27), adaptive law (29), the
dirty-derivative estimate of qddot).

    python scripts/bench_sweep.py                 # batch 1024, 20 s rollouts (minutes)
    python scripts/bench_sweep.py --batch 64 --t1 2 --ref-samples 2 --check-samples 16

The batch runs as ``ehaarm sweep`` runs it: on a CPU-only host in one pinned worker process
per core (``--cpu-workers``, default auto), else on all local devices (``--cpu-workers 0``
with ``--cpu-devices``: one JAX device per core in this process, or 1 multi-threaded one).
Accuracy is checked twice: the first --check-samples samples are re-run by float64 RK4 at
--check-dt (the step's error over many plants, worst case reported), and --ref-samples
samples against the tight adaptive reference.
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

DEG = math.pi / 180


# ----------------------------------------------------------------------------- NumPy loop
class NumpyLoop:
    """Independent NumPy closed loop of TBC or ANNC on a (perturbed) plant."""

    def __init__(self, controller, plant_params: dict, nominal: dict, demand, umax, ppc):
        self.kind = controller  # "tbc" or ("annc", nets, w0)
        self.p, self.nom = plant_params, nominal
        self.A, self.w, self.off = demand
        self.umax = umax
        self.k_lo, self.k_hi, self.r0, self.rinf, self.lam = ppc
        self.c1, self.c2, self.c3 = 1.0, 10.0, 2000.0

    @staticmethod
    def force_arm(p, q):
        k, s = p["kappa"], p["varsigma"]
        th = q + p["eps"]
        c = np.sqrt(k * k + s * s - 2 * k * s * np.cos(th))
        return k * np.sin(np.arccos((k * k + c * c - s * s) / (2 * k * c)))

    @staticmethod
    def hcg(p, q, qd):
        n1 = p["m1"] * p["Lc1"] ** 2 + (p["m2"] + p["mf"]) * p["L1"] ** 2 + p["I1"]
        n2 = p["m2"] * p["Lc2"] ** 2 + p["mf"] * p["L2"] ** 2 + p["I2"]
        n3 = p["m2"] * p["L1"] * p["Lc2"] + p["mf"] * p["L1"] * p["L2"]
        n4 = p["m1"] * p["Lc1"] + (p["m2"] + p["mf"]) * p["L1"]
        n5 = p["m2"] * p["Lc2"] + p["mf"] * p["L2"]
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        H = np.array([[n1 + n2 + 2 * n3 * c2, n2 + n3 * c2], [n2 + n3 * c2, n2 + 0 * c2]])
        C = np.array([[-n3 * qd[1] * s2, -n3 * (qd[0] + qd[1]) * s2], [n3 * qd[0] * s2, 0 * s2]])
        g = p["g"]
        G = np.array(
            [n4 * g * np.cos(q[0]) + n5 * g * np.cos(q[0] + q[1]), n5 * g * np.cos(q[0] + q[1])]
        )
        return H, C, G

    @staticmethod
    def contact(p, q, qd):
        """End stops: the bumper max(0, k d + c min(1, d / d_c) d') for penetration d past a
        stop, pushing back."""
        if p.get("stops") is None:
            return np.zeros(2)
        lo, hi, k, c, dc = p["stops"]

        def push(d, rate):
            return np.clip(k * d + c * np.clip(d / dc, None, 1.0) * rate, 0, None)

        return push(np.clip(lo - q, 0, None), -qd) - push(np.clip(q - hi, 0, None), qd)

    def accel(self, p, q, qd, pL):
        """qddot of the plant p; the controller's nominal model (stops None) has no contact."""
        H, C, G = self.hcg(p, q, qd)
        l = self.force_arm(p, q)
        return np.linalg.solve(
            H,
            pL * l * p["A_p"]
            - p["mu"] * np.tanh(qd / p["fs"]) * l
            - C @ qd
            - G
            + self.contact(p, q, qd),
        )

    def alpha1(self, t, q):
        qd_ = self.A * np.sin(self.w * t) + self.off
        qd_dot = self.A * self.w * np.cos(self.w * t)
        ex = np.exp(-self.lam * t)
        rho = (self.r0 - self.rinf) * ex + self.rinf
        rho_dot = -self.lam * (self.r0 - self.rinf) * ex
        e = q - qd_
        s = e / rho
        z1 = np.log(1 - s / self.k_lo) - np.log(1 - s / self.k_hi)
        r = ((-1 / self.k_lo) / (1 - s / self.k_lo) + (1 / self.k_hi) / (1 - s / self.k_hi)) / rho
        return qd_dot + e * rho_dot / rho - self.c1 * z1 / r, z1, r

    def features(self, X):
        out = []
        for net in self.kind[1]:
            xn = 2 * (X - net["lo"]) / (net["hi"] - net["lo"]) - 1
            d = xn[None, :] - net["c"]
            out.append(np.exp(-np.sum(d * d, axis=1) / net["s2"]))
        return out

    def alpha2(self, t, q, qd, W):
        h = 1e-30  # complex step: alpha1dot = d alpha1 / dt along qdot, exact to rounding
        a1c, _, _ = self.alpha1(t + 1j * h, q + 1j * h * qd)
        a1dot = a1c.imag / h
        a1, z1, r = self.alpha1(
            t.real if np.iscomplexobj(t) else t, q.real if np.iscomplexobj(q) else q
        )
        z2 = qd - a1
        if self.kind == "tbc":
            H, C, G = self.hcg(self.nom, q, qd)
            F = (
                H @ a1dot
                + C @ a1
                + G
                + self.nom["mu"] * np.tanh(qd / self.nom["fs"]) * self.force_arm(self.nom, q)
            )
        else:
            S1, S2 = self.features(np.concatenate([q, qd, a1, a1dot]))
            F = np.array([W[0] @ S1, W[1] @ S2])
        l = self.force_arm(self.nom, q)
        return (-r * z1 + F - self.c2 * z2) / (self.nom["A_p"] * l), z1, z2, a1, a1dot, l

    def rhs(self, t, y):
        q, qd, pL = y[0:2], y[2:4], y[4:6] * 1e6
        if self.kind == "tbc":
            W, Wdot, filt = None, None, None
            qdd_hat = self.accel(self.nom, q, qd, pL)
        else:
            k1 = self.kind[1][0]["c"].shape[0]
            W = (y[6 : 6 + k1], y[6 + k1 : -2])
            filt = y[-2:]
            tau = self.kind[2]["tau"]
            qdd_hat = (qd - filt) / tau
        a2, z1, z2, a1, a1dot, l = self.alpha2(t, q, qd, W)
        if W is not None:
            S1, S2 = self.features(np.concatenate([q, qd, a1, a1dot]))
            gam, eta = self.kind[2]["gamma"], self.kind[2]["eta"]
            Wdot = (-gam * (S1 * z2[0] + eta * W[0]), -gam * (S2 * z2[1] + eta * W[1]))
        # alpha2dot: central difference along (1, qdot, qddot_hat, Wdot)
        eps = 1e-6

        def a2_at(s):
            Ws = None if W is None else (W[0] + s * Wdot[0], W[1] + s * Wdot[1])
            return self.alpha2(t + s, q + s * qd, qd + s * qdd_hat, Ws)[0]

        a2dot = (a2_at(eps) - a2_at(-eps)) / (2 * eps)
        z3 = pL - a2
        v = -self.c3 * z3 - self.nom["A_p"] * l * z2 + self.nom["b0"] * pL + a2dot
        u = np.clip(v / (self.nom["K_sv"] * self.nom["a0"]), -self.umax, self.umax)
        p = self.p
        qdd = self.accel(p, q, qd, pL)
        pdot = p["K_sv"] * p["a0"] * u - p["b0"] * pL
        out = [qd, qdd, pdot / 1e6]
        if W is not None:
            out += [Wdot[0], Wdot[1], (qd - filt) / tau]
        return np.concatenate(out)


def numpy_params(plant) -> dict:
    a, b = plant.arm, plant.actuator

    def g(x):
        return np.asarray(x, float)

    return dict(
        m1=g(a.m1),
        m2=g(a.m2),
        mf=g(a.mf),
        I1=g(a.I1),
        I2=g(a.I2),
        Lc1=g(a.Lc1),
        Lc2=g(a.Lc2),
        L1=g(a.L1),
        L2=g(a.L2),
        g=g(a.g),
        mu=g(a.mu),
        fs=g(a.friction_speed),
        kappa=g(b.kappa),
        varsigma=g(b.varsigma),
        eps=g(b.eps),
        A_p=g(b.A_p),
        K_sv=g(b.K_sv),
        a0=g(b.a0),
        b0=g(b.b0),
        stops=None
        if plant.stops is None
        else tuple(
            g(x)
            for x in (
                plant.stops.lower,
                plant.stops.upper,
                plant.stops.stiffness,
                plant.stops.damping,
                plant.stops.engage,
            )
        ),
    )


def numpy_loop_for(name, ctrl, plant, sc, umax):
    from ehaarm._model._plant import Plant

    d = sc.demand()
    ppc = ctrl.ppc
    kind = "tbc"
    y0 = np.concatenate([np.asarray(sc.q0()), np.zeros(4)])
    if name == "annc":
        m = ctrl.model
        nets = [
            dict(
                c=np.asarray(n.centres),
                s2=np.asarray(n.sigma2),
                lo=np.asarray(n.in_lo),
                hi=np.asarray(n.in_hi),
            )
            for n in (m.net1, m.net2)
        ]
        kind = ("annc", nets, dict(gamma=float(m.gamma), eta=float(m.eta), tau=float(m.accel_tau)))
        y0 = np.concatenate([y0, np.asarray(m.w1_0), np.asarray(m.w2_0), np.zeros(2)])
    loop = NumpyLoop(
        kind,
        numpy_params(plant),
        numpy_params(Plant(stops=None)),  # the controller's model knows no stops
        (np.asarray(d.amplitude), np.asarray(d.omega), np.asarray(d.offset)),
        umax,
        (
            np.asarray(ppc.k_lo),
            np.asarray(ppc.k_hi),
            np.asarray(ppc.rho0),
            np.asarray(ppc.rho_inf),
            float(ppc.lam),
        ),
    )
    return loop, y0


def scipy_rollout(loop, y0, t1, save_dt, rtol, atol, method="RK45"):
    """Serial solve_ivp; returns (saved q errors (T, 2) [rad], wall seconds, nfev)."""
    from scipy.integrate import solve_ivp

    ts = np.linspace(0, t1, int(round(t1 / save_dt)) + 1)
    t0 = time.perf_counter()
    sol = solve_ivp(loop.rhs, (0, t1), y0, method=method, t_eval=ts, rtol=rtol, atol=atol)
    wall = time.perf_counter() - t0
    qd = loop.A[None, :] * np.sin(loop.w[None, :] * ts[:, None]) + loop.off[None, :]
    return sol.y[0:2].T - qd, wall, sol.nfev, sol.status


def steady_max(e, ts, frm=10.0):
    m = ts >= frm
    return np.max(np.abs(e[m]), axis=0) / DEG if np.any(m) else np.full(2, np.nan)


def reference(name, ctrl, plant, sc, t1, umax):
    import equinox as eqx

    from ehaarm._simulate._closed_loop import SolverOptions, signals, simulate
    from ehaarm._simulate._metrics import metrics

    @eqx.filter_jit
    def go(plant):
        r = simulate(
            plant,
            ctrl,
            sc.demand(),
            sc.q0(),
            t1=t1,
            umax=umax,
            solver=SolverOptions(rtol=1e-9, atol=1e-9, max_steps=2_000_000),
        )
        m = metrics(r, signals(r, plant, ctrl, sc.demand(), umax), umax)
        return m.steady_max_e, m.rms_e, r.status

    return go(plant)


def peak_rss_mib() -> str:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return f"{own:.0f} MiB" + (f" (largest worker {child:.0f} MiB)" if child > 0 else "")


def _run_batch(name, fac, t1, dt, dtype, devices, block, method, workers=0):
    """(results, wall s, compile s, config) of the sweep's batch runner on factors fac."""
    from ehaarm._studies._sweep import FastSolver, SweepConfig, make_runner

    n = fac.shape[0]
    cfg = SweepConfig(
        controllers=(name,),
        samples=n,
        chunk=n,
        block=max(1, min(block, n // (workers or len(devices)))),
        t1=t1,
        solver=FastSolver(dt=dt, dtype=dtype, method=method),
    )
    with make_runner(cfg, name, devices, workers) as runner:
        tc = runner.compile()
        t0 = time.perf_counter()
        res = runner(fac)
        return res, time.perf_counter() - t0, tc, cfg


def main(argv=None) -> int:
    from ehaarm._studies._sweep import DEFAULT_VARY, VarySpec, perturbed_plant, sample_factors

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
        type=int,
        default=128,
        help="samples per vmapped block on a device (default 128, as ehaarm sweep)",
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
    ap.add_argument("--scipy-samples", type=int, default=1)
    ap.add_argument("--scipy-rtol", type=float, default=1e-6)
    ap.add_argument("--scipy-atol", type=float, default=1e-8)
    a = ap.parse_args(argv)
    from ehaarm._cli._sweep import cpu_workers, parse_step, set_cpu_devices

    a.dt = parse_step(a.dt)

    set_cpu_devices(a.cpu_devices)
    devices = jax.local_devices()
    workers = cpu_workers(a.cpu_workers)
    where = f"{workers} pinned worker process(es)" if workers else f"{len(devices)} device(s)"
    print(
        f"{where}; batch {a.batch} in blocks of {a.block}, t1 {a.t1} s, "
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
            f"[{name}] {rate:.1f} rollouts/s ({wall:.1f} s for {a.batch}); compile {tc:.1f} s; "
            f"peak RSS {peak_rss_mib()}; status ok/solver/nonfinite/envelope {st.tolist()}",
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
            loop, y0 = numpy_loop_for(name, runner_ctrl(name), plant, sc, umax)
            e, w, nfev, status = scipy_rollout(
                loop, y0, a.t1, cfg.solver.save_dt, a.scipy_rtol, a.scipy_atol
            )
            ts = np.linspace(0, a.t1, e.shape[0])
            walls.append(w)
            e_sp.append(steady_max(e, ts))
            rms = np.sqrt(np.mean(e**2, axis=0)) / DEG
            print(
                f"  scipy RK45 sample {i}: {w:.1f} s, {nfev} RHS calls, status {status}; steady max|e| "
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


def runner_ctrl(name):
    from ehaarm._simulate._run import make_controller

    return make_controller(name)


if __name__ == "__main__":
    sys.exit(main())
