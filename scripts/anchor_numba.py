"""A per-trajectory compiled anchor for the sweep engine: the same closed loop as the sweep's
fast loop on sim-uncertain (the paper's plant (8) with end stops, the TBC or ANNC law with its
exact alpha1dot and alpha2dot, saturation, Carpenter & Kennedy's ck45 at a fixed step), written
the way a C or Numba programmer would: scalar code, one trajectory per iteration, the
trajectories split over the cores (``numba.prange``), derivatives by hand.

    pip install -e ".[bench]"            # numba (never a dependency of the library)
    python scripts/anchor_numba.py       # check against the engine on 64 plants, then time

What it checks: on --check plants, the anchor (float64) against the library's fast loop in
float64 at the same step and method: status equal, RMS error and steady max |e| within 1e-3
deg (it stops if not). What it prints: the anchor's rollouts/s on --batch plants, and the
limit: the library's vector field counted in XLA's optimized program (FLOP-class and
transcendental operations per sample) at this CPU's measured cost of each, which bounds the
rate of any implementation of that arithmetic here. ``scripts/bench_sweep.py`` times the
anchor beside the engine and prints their ratio.

Written from the paper's equations (docs/model.md) and the tests' NumPy reference
(tests/reference.py), not from the library's code: plant (4)-(8) in the law-of-sines form of
the force arm, PPC (12)-(17), backstepping (18), (21)/(30), (24), (41), RBF features (27),
adaptive law (29), the ANNC's dirty-derivative estimate of qddot. The forward derivatives
that the library takes by ``jax.jvp`` are written out as tangent variables (``d*``) along
(t, q, qdot, W) -> (1, qdot, qddot_hat, Wdot).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

try:
    import numba as nb
except ImportError:  # pragma: no cover - a benchmark's optional dependency
    sys.exit('scripts/anchor_numba.py needs numba: pip install -e ".[bench]"')

DEG = math.pi / 180
P_SCALE = 1e6  # the state carries p_L in MPa, as the library's does
OK, NONFINITE, ENVELOPE = 0, 2, 3

# Carpenter & Kennedy's RK4(3)5[2N] (NASA TM-109112, 1994): dY = A_s dY + h k_s, Y += B_s dY
CK_A = np.array(
    [
        0.0,
        -567301805773 / 1357537059087,
        -2404267990393 / 2016746695238,
        -3550918686646 / 2091501179385,
        -1275806237668 / 842570457699,
    ]
)
CK_B = np.array(
    [
        1432997174477 / 9575080441755,
        5161836677717 / 13612068292357,
        1720146321549 / 2090206949498,
        3134564353537 / 4481467310338,
        2277821191437 / 14882151754819,
    ]
)
CK_C = np.array(
    [
        0.0,
        1432997174477 / 9575080441755,
        2526269341429 / 6820363962896,
        2006345519317 / 3224310063776,
        2802321613138 / 2924317926251,
        1.0,  # the time of the last stage's state: the step's end
    ]
)

# ------------------------------------------------------------------------------ packing
# One row of floats per plant (PL_*) and one for the law (LW_*), so that the compiled loop
# reads plain arrays. The arm's inertia terms n1..n5 are formed once here.
PL = (
    "n1 n2 n3 n4 n5 g mu visc fs ks0 ks1 kk0 kk1 eps0 eps1 A_p Ksa0 b0 "
    "lo0 lo1 hi0 hi1 st0 st1 dmp0 dmp1 engage"
).split()
LW = (
    "c1_0 c1_1 c2_0 c2_1 c3_0 c3_1 A_p Ksa0 b0 n1 n2 n3 n4 n5 g mu visc fs "
    "klo0 klo1 khi0 khi1 rho0_0 rho0_1 rinf0 rinf1 lam A0 A1 w0 w1 off0 off1 umax "
    "gamma eta tau prior"
).split()
IPL = {k: i for i, k in enumerate(PL)}
ILW = {k: i for i, k in enumerate(LW)}
# the compiled functions below index the rows by position, as a C programmer's struct would
assert [IPL[k] for k in "n1 ks0 kk0 eps0 A_p Ksa0 b0 lo0 hi0 st0 dmp0 engage".split()] == [
    0, 9, 11, 13, 15, 16, 17, 18, 20, 22, 24, 26,
]  # fmt: skip
assert [
    ILW[k]
    for k in "c1_0 c2_0 c3_0 A_p Ksa0 b0 n1 klo0 khi0 rho0_0 rinf0 lam A0 w0 off0 umax "
    "gamma eta tau prior".split()
] == [0, 2, 4, 6, 7, 8, 9, 18, 20, 22, 24, 26, 27, 29, 31, 33, 34, 35, 36, 37]


def _inertia(p):
    m1, m2, mf = p["m1"], p["m2"], p["mf"]
    L1, L2, Lc1, Lc2 = p["L1"], p["L2"], p["Lc1"], p["Lc2"]
    return (
        m1 * Lc1**2 + m2 * L1**2 + mf * L1**2 + p["I1"],
        m2 * Lc2**2 + mf * L2**2 + p["I2"],
        m2 * L1 * Lc2 + mf * L1 * L2,
        m1 * Lc1 + m2 * L1 + mf * L1,
        m2 * Lc2 + mf * L2,
    )


def _two(x):
    return np.broadcast_to(np.asarray(x, dtype=np.float64), (2,))


def pack_plant(p) -> np.ndarray:
    """A plant's row from a tests/reference.py parameter dict (the paper's plant: no supply,
    no rod, no delay, no valve, no sensors; end stops on)."""
    if p.get("supply") is not None or p.get("delay", 0.0) > 0 or p["stops"] is None:
        raise SystemExit("the anchor models the paper's plant with end stops only")
    s = p["stops"]
    ks, kk = (
        _two(p["kappa"]) * _two(p["varsigma"]),
        _two(p["kappa"]) ** 2 + _two(p["varsigma"]) ** 2,
    )
    vals = dict(zip(("n1", "n2", "n3", "n4", "n5"), _inertia(p)))
    vals.update(g=p["g"], mu=p["mu"], visc=p.get("viscous", 0.0), fs=p["friction_speed"])
    vals.update(ks0=ks[0], ks1=ks[1], kk0=kk[0], kk1=kk[1])
    vals.update(eps0=_two(p["eps"])[0], eps1=_two(p["eps"])[1], A_p=p["A_p"])
    vals.update(Ksa0=p["K_sv"] * p["a0"], b0=p["b0"], engage=s["engage"])
    for k, key in (("lo", "lower"), ("hi", "upper"), ("st", "stiffness"), ("dmp", "damping")):
        vals[k + "0"], vals[k + "1"] = _two(s[key])
    return np.array([float(vals[k]) for k in PL])


def pack_law(loop) -> tuple:
    """(law row, net arrays) of a tests/reference.py ClosedLoop (TBC or ANNC)."""
    law, ppc, act = loop.law, loop.ppc, loop.law["actuator"]
    vals = {}
    for k in ("c1", "c2", "c3"):
        vals[k + "_0"], vals[k + "_1"] = _two(law[k])
    vals.update(A_p=act["A_p"], Ksa0=act["K_sv"] * act["a0"], b0=act["b0"])
    for k, key in (("klo", "k_lo"), ("khi", "k_hi"), ("rho0_", "rho0"), ("rinf", "rho_inf")):
        vals[k + "0"], vals[k + "1"] = _two(ppc[key])
    vals.update(lam=ppc["lam"], umax=loop.umax)
    for k, v in (("A", loop.A), ("w", loop.w), ("off", loop.off)):
        vals[k + "0"], vals[k + "1"] = _two(v)
    nets = ()
    if loop.kind == "tbc":
        m = law["model"]
        if law["friction_at"] != "alpha1":
            raise SystemExit("the anchor's TBC takes its friction at alpha1 (the default)")
        vals.update(zip(("n1", "n2", "n3", "n4", "n5"), _inertia(m)))
        vals.update(g=m["g"], mu=m["mu"], visc=m.get("viscous", 0.0), fs=m["friction_speed"])
        vals.update(gamma=0.0, eta=0.0, tau=1.0, prior=0.0)
    else:
        vals.update(n1=0, n2=0, n3=0, n4=0, n5=0, g=0, mu=0, visc=0, fs=1)
        vals.update(gamma=law["gamma"], eta=law["eta"], tau=law["accel_tau"])
        vals.update(prior=1.0 if law["leak_to"] == "prior" else 0.0)
        for net, w0 in zip(law["nets"], (law["w1_0"], law["w2_0"])):
            sc = 2.0 / (net["hi"] - net["lo"])  # Xn = sc X + of
            of = -sc * net["lo"] - 1.0
            nets += (
                np.ascontiguousarray(net["centres"], dtype=np.float64),
                1.0 / np.asarray(net["sigma2"], dtype=np.float64),
                sc.astype(np.float64),
                of.astype(np.float64),
                np.asarray(w0, dtype=np.float64),
            )
    return np.array([float(vals[k]) for k in LW]), nets


def check_geometry(loop, plant_dict):
    """The anchor shares the force arm between plant and law: their geometry must agree."""
    act = loop.law["actuator"]
    for k in ("kappa", "varsigma", "eps", "A_p"):
        if not np.allclose(_two(act[k]), _two(plant_dict[k]), rtol=0, atol=0):
            raise SystemExit(f"the anchor assumes the law's {k} is the plant's")


# ------------------------------------------------------------------- the compiled loop
# LLVM's fast-math flags short of assuming finite values (the loop tests for NaN and inf):
# contraction into FMAs, reassociation, reciprocals, approximate functions, no signed zeros
FASTMATH = {"contract", "reassoc", "arcp", "afn", "nsz"}
_jit = nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")


@_jit
def force_arm(ks, kk, th):
    """(l, dl/dtheta) of the law-of-sines force arm: c^2 = k^2 + s^2 - 2 k s cos th,
    l = k s sin th / c (and dc/dth = l)."""
    st, ct = math.sin(th), math.cos(th)
    c = math.sqrt(kk - 2.0 * ks * ct)
    l = ks * st / c
    return l, (ks * ct - l * l) / c


@_jit
def contact(lo, hi, stiff, damp, engage, q, qd):
    """The end stop's joint torque (one-sided spring-damper, damping ramped over engage)."""
    if q < lo:
        d, d_rate, sign = lo - q, -qd, 1.0
    elif q > hi:
        d, d_rate, sign = q - hi, qd, -1.0
    else:
        return 0.0
    push = stiff * d + damp * min(1.0, d / engage) * d_rate
    return sign * push if push > 0.0 else 0.0


@_jit
def arm_accel(n1, n2, n3, n4, n5, g, mu, visc, fs, c2, s2, c1q, c12, qd0, qd1, l0, l1, tau0, tau1):
    """qddot of (8): H^-1 (tau - friction l - C qdot - G), by Cramer's rule."""
    h11, h12, h22 = n1 + n2 + 2.0 * n3 * c2, n2 + n3 * c2, n2
    cq0 = -n3 * s2 * (qd1 * qd0 + (qd0 + qd1) * qd1)
    cq1 = n3 * s2 * qd0 * qd0
    g1 = n5 * g * c12
    g0 = n4 * g * c1q + g1
    r0 = tau0 - (mu * math.tanh(qd0 / fs) + visc * l0 * qd0) * l0 - cq0 - g0
    r1 = tau1 - (mu * math.tanh(qd1 / fs) + visc * l1 * qd1) * l1 - cq1 - g1
    det = h11 * h22 - h12 * h12
    return (h22 * r0 - h12 * r1) / det, (h11 * r1 - h12 * r0) / det


@_jit
def alpha1(t, ex, q, qd, qddh, A, w, off, c1, klo, khi, rho0, rinf, lam):
    """alpha1 (18), alpha1dot, z1 (12), r (17) of one joint, and their tangents along
    (t, q, qdot) -> (1, qdot, qddot_hat): (a1, a1d, z1, r, da1, da1d, dz1, dr)."""
    sw, cw = math.sin(w * t), math.cos(w * t)
    xd = A * w * cw
    xdd = -A * w * w * sw
    xddd = -A * w * w * w * cw
    e = q - (A * sw + off)
    ed = qd - xd
    de, ded = ed, qddh - xdd
    exs = (rho0 - rinf) * ex
    rho, rd, rdd, rddd = exs + rinf, -lam * exs, lam * lam * exs, -lam * lam * lam * exs
    s = e / rho
    ds = (de - s * rd) / rho
    sd = (ed - s * rd) / rho
    dsd = (ded - ds * rd - s * rdd) / rho - sd * rd / rho
    lo_s, hi_s = klo + 1e-9 * (khi - klo), khi - 1e-9 * (khi - klo)
    if s < lo_s or s > hi_s:  # outside the envelope: (12) at s clamped just inside
        s, ds = min(max(s, lo_s), hi_s), 0.0
    z1 = math.log(1.0 - s / klo) - math.log(1.0 - s / khi)
    ia, ib = 1.0 / (s - klo), 1.0 / (khi - s)
    gg = ia + ib
    gs = -ia * ia + ib * ib
    gss = 2.0 * (ia * ia * ia + ib * ib * ib)
    dz1, dg, dgs = gg * ds, gs * ds, gss * ds
    r = gg / rho
    dr = (dg - r * rd) / rho
    rdot = (gs * sd - r * rd) / rho
    drdot = (dgs * sd + gs * dsd - dr * rd - r * rdd) / rho - rdot * rd / rho
    a1 = xd + e * rd / rho - c1 * z1 / r
    da1 = (
        xdd
        + (de * rd + e * rdd) / rho
        - e * rd * rd / (rho * rho)
        - c1 * (dz1 / r - z1 * dr / (r * r))
    )
    P = ed * rd + e * rdd
    dP = ded * rd + ed * rdd + de * rdd + e * rddd
    Q = e * rd * rd
    dQ = de * rd * rd + 2.0 * e * rd * rdd
    R = gg * sd / r
    dR = (dg * sd + gg * dsd) / r - R * dr / r
    S = z1 * rdot / (r * r)
    dS = (dz1 * rdot + z1 * drdot) / (r * r) - 2.0 * S * dr / r
    a1d = xdd + P / rho - Q / (rho * rho) - c1 * (R - S)
    da1d = (
        xddd + dP / rho - P * rd / (rho * rho) - dQ / (rho * rho) + 2.0 * Q * rd / (rho * rho * rho)
    ) - c1 * (dR - dS)
    return a1, a1d, z1, r, da1, da1d, dz1, dr


@_jit
def margin(t, ex, q0, q1, LW):
    """The envelope margin: min over joints of the error's distance to k rho(t), over the
    half-width (NaN for a non-finite angle)."""
    out = np.inf
    for i in range(2):
        A, w, off = LW[27 + i], LW[29 + i], LW[31 + i]
        klo, khi = LW[18 + i], LW[20 + i]
        rho = (LW[22 + i] - LW[24 + i]) * ex + LW[24 + i]
        e = (q0 if i == 0 else q1) - (A * math.sin(w * t) + off)
        lo, hi = klo * rho, khi * rho
        m = min(e - lo, hi - e) / (0.5 * (hi - lo))
        if not m >= out:
            out = m
    return out


@_jit
def law_out(a1, a1d, z1, r, da1, da1d, dz1, dr, qd, qddh, F, dF, l, dl, pL, c2, c3, LW):
    """u_cmd [mA] of (24)/(41) for one joint from alpha1's chain and the model term F."""
    A_p = LW[6]
    z2, dz2 = qd - a1, qddh - da1
    a2 = (-r * z1 + F - c2 * z2) / (A_p * l)
    da2 = (-(dr * z1 + r * dz1) + dF - c2 * dz2) / (A_p * l) - a2 * dl / l
    v = -c3 * (pL - a2) - A_p * l * z2 + LW[8] * pL + da2
    return v / LW[7], z2


@_jit
def plant_rates(y, u0, u1, PL, c2, s2, c1q, c12, l0, l1, k):
    """The plant's (qdot, qddot, p_L') into k[0:6] (p_L in MPa), u the applied currents."""
    pL0, pL1 = y[4] * P_SCALE, y[5] * P_SCALE
    A_p = PL[15]
    tau0 = pL0 * l0 * A_p + contact(PL[18], PL[20], PL[22], PL[24], PL[26], y[0], y[2])
    tau1 = pL1 * l1 * A_p + contact(PL[19], PL[21], PL[23], PL[25], PL[26], y[1], y[3])
    a0, a1 = arm_accel(
        PL[0], PL[1], PL[2], PL[3], PL[4], PL[5], PL[6], PL[7], PL[8],
        c2, s2, c1q, c12, y[2], y[3], l0, l1, tau0, tau1,
    )  # fmt: skip
    k[0], k[1], k[2], k[3] = y[2], y[3], a0, a1
    k[4] = (PL[16] * u0 - PL[17] * pL0) / P_SCALE
    k[5] = (PL[16] * u1 - PL[17] * pL1) / P_SCALE


@_jit
def tbc_rhs(t, y, PL, LW, k):
    """The TBC closed loop's rate: its law (21) on the nominal model (friction at alpha1)
    with qddot_hat from the nominal model without end stops; the plant."""
    q0, q1, qd0, qd1 = y[0], y[1], y[2], y[3]
    pL0, pL1 = y[4] * P_SCALE, y[5] * P_SCALE
    c2, s2 = math.cos(q1), math.sin(q1)
    c1q, s1q = math.cos(q0), math.sin(q0)
    c12, s12 = math.cos(q0 + q1), math.sin(q0 + q1)
    l0, dl0 = force_arm(PL[9], PL[11], q0 + PL[13])
    l1, dl1 = force_arm(PL[10], PL[12], q1 + PL[14])
    n1, n2, n3, n4, n5, g, mu, visc, fs = (
        LW[9],
        LW[10],
        LW[11],
        LW[12],
        LW[13],
        LW[14],
        LW[15],
        LW[16],
        LW[17],
    )
    A_p = LW[6]
    # qddot_hat: the nominal model at the measured pressures, u = 0, no stops
    h0, h1 = arm_accel(n1, n2, n3, n4, n5, g, mu, visc, fs, c2, s2, c1q, c12, qd0, qd1, l0, l1,
                       pL0 * l0 * A_p, pL1 * l1 * A_p)  # fmt: skip
    ex = math.exp(-LW[26] * t)
    b0 = alpha1(
        t, ex, q0, qd0, h0, LW[27], LW[29], LW[31], LW[0], LW[18], LW[20], LW[22], LW[24], LW[26]
    )
    b1 = alpha1(
        t, ex, q1, qd1, h1, LW[28], LW[30], LW[32], LW[1], LW[19], LW[21], LW[23], LW[25], LW[26]
    )
    a10, a1d0, da10, da1d0 = b0[0], b0[1], b0[4], b0[5]
    a11, a1d1, da11, da1d1 = b1[0], b1[1], b1[4], b1[5]
    # F = H(q) a1dot + C(q, qdot) a1 + G(q) + friction(a1) l, and its tangent
    dc2, ds2 = -s2 * qd1, c2 * qd1
    h11, h12, h22 = n1 + n2 + 2.0 * n3 * c2, n2 + n3 * c2, n2
    dh11, dh12 = 2.0 * n3 * dc2, n3 * dc2
    u1 = qd1 * a10 + (qd0 + qd1) * a11
    du1 = h1 * a10 + qd1 * da10 + (h0 + h1) * a11 + (qd0 + qd1) * da11
    G1 = n5 * g * c12
    dG1 = -n5 * g * s12 * (qd0 + qd1)
    th0, th1 = math.tanh(a10 / fs), math.tanh(a11 / fs)
    f0 = (mu * th0 + visc * l0 * a10) * l0
    f1 = (mu * th1 + visc * l1 * a11) * l1
    dl0q, dl1q = dl0 * qd0, dl1 * qd1
    df0 = (mu * (1.0 - th0 * th0) / fs * da10 + visc * (dl0q * a10 + l0 * da10)) * l0 + (
        mu * th0 + visc * l0 * a10
    ) * dl0q
    df1 = (mu * (1.0 - th1 * th1) / fs * da11 + visc * (dl1q * a11 + l1 * da11)) * l1 + (
        mu * th1 + visc * l1 * a11
    ) * dl1q
    F0 = h11 * a1d0 + h12 * a1d1 - n3 * s2 * u1 + n4 * g * c1q + G1 + f0
    F1 = h12 * a1d0 + h22 * a1d1 + n3 * s2 * qd0 * a10 + G1 + f1
    dF0 = (
        dh11 * a1d0 + h11 * da1d0 + dh12 * a1d1 + h12 * da1d1
        - n3 * (ds2 * u1 + s2 * du1) - n4 * g * s1q * qd0 + dG1 + df0
    )  # fmt: skip
    dF1 = (
        dh12 * a1d0 + h12 * da1d0 + h22 * da1d1
        + n3 * (ds2 * qd0 * a10 + s2 * (h0 * a10 + qd0 * da10)) + dG1 + df1
    )  # fmt: skip
    um = LW[33]
    uc0, _ = law_out(b0[0], b0[1], b0[2], b0[3], b0[4], b0[5], b0[6], b0[7], qd0, h0, F0, dF0,
                     l0, dl0q, pL0, LW[2], LW[4], LW)  # fmt: skip
    uc1, _ = law_out(b1[0], b1[1], b1[2], b1[3], b1[4], b1[5], b1[6], b1[7], qd1, h1, F1, dF1,
                     l1, dl1q, pL1, LW[3], LW[5], LW)  # fmt: skip
    plant_rates(y, min(max(uc0, -um), um), min(max(uc1, -um), um), PL, c2, s2, c1q, c12, l0, l1, k)


@_jit
def rbf(X, dX, cen, isig, sc, of, W, W0, z2, gamma, eta, prior, k, at, xn, dxn):
    """One net's F = W'S(X) (27)/(30), its tangent (along dX and Wdot) and Wdot of (29)
    into k[at:at+K]. X, dX: the 8 inputs and their tangents; xn, dxn: work registers."""
    n_in = 8
    for m in range(n_in):
        xn[m] = sc[m] * X[m] + of[m]
        dxn[m] = sc[m] * dX[m]
    F = 0.0
    dF = 0.0
    for j in range(cen.shape[0]):
        D = 0.0
        dD = 0.0
        for m in range(n_in):
            d = xn[m] - cen[j, m]
            D += d * d
            dD += d * dxn[m]
        S = math.exp(-D * isig[j])
        dS = -2.0 * S * isig[j] * dD
        w = W[j]
        leak = w - W0[j] if prior else w
        wd = -gamma * (S * z2 + eta * leak)
        k[at + j] = wd
        F += w * S
        dF += wd * S + w * dS
    return F, dF


@_jit
def annc_rhs(t, y, PL, LW, cen1, isig1, sc1, of1, w01, cen2, isig2, sc2, of2, w02, k, wk):
    """The ANNC closed loop's rate: state (q, qdot, p_L, W1, W2, the velocity filter);
    qddot_hat = (qdot - filter) / tau, F_i = W_i' S_i(X), X = (q, qdot, a1, a1dot)."""
    K1, K2 = cen1.shape[0], cen2.shape[0]
    q0, q1, qd0, qd1 = y[0], y[1], y[2], y[3]
    pL0, pL1 = y[4] * P_SCALE, y[5] * P_SCALE
    fa = 6 + K1 + K2
    tau = LW[36]
    h0, h1 = (qd0 - y[fa]) / tau, (qd1 - y[fa + 1]) / tau
    ex = math.exp(-LW[26] * t)
    b0 = alpha1(
        t, ex, q0, qd0, h0, LW[27], LW[29], LW[31], LW[0], LW[18], LW[20], LW[22], LW[24], LW[26]
    )
    b1 = alpha1(
        t, ex, q1, qd1, h1, LW[28], LW[30], LW[32], LW[1], LW[19], LW[21], LW[23], LW[25], LW[26]
    )
    X, dX, xn, dxn = wk[0:8], wk[8:16], wk[16:24], wk[24:32]
    X[0], X[1], X[2], X[3], X[4], X[5], X[6], X[7] = q0, q1, qd0, qd1, b0[0], b1[0], b0[1], b1[1]
    dX[0], dX[1], dX[2], dX[3], dX[4], dX[5], dX[6], dX[7] = (
        qd0,
        qd1,
        h0,
        h1,
        b0[4],
        b1[4],
        b0[5],
        b1[5],
    )
    gamma, eta, prior = LW[34], LW[35], LW[37] > 0.5
    z20, z21 = qd0 - b0[0], qd1 - b1[0]
    F0, dF0 = rbf(
        X, dX, cen1, isig1, sc1, of1, y[6 : 6 + K1], w01, z20, gamma, eta, prior, k, 6, xn, dxn
    )
    F1, dF1 = rbf(
        X,
        dX,
        cen2,
        isig2,
        sc2,
        of2,
        y[6 + K1 : fa],
        w02,
        z21,
        gamma,
        eta,
        prior,
        k,
        6 + K1,
        xn,
        dxn,
    )
    k[fa], k[fa + 1] = h0, h1
    c2, s2 = math.cos(q1), math.sin(q1)
    c1q, c12 = math.cos(q0), math.cos(q0 + q1)
    l0, dl0 = force_arm(PL[9], PL[11], q0 + PL[13])
    l1, dl1 = force_arm(PL[10], PL[12], q1 + PL[14])
    um = LW[33]
    uc0, _ = law_out(b0[0], b0[1], b0[2], b0[3], b0[4], b0[5], b0[6], b0[7], qd0, h0, F0, dF0,
                     l0, dl0 * qd0, pL0, LW[2], LW[4], LW)  # fmt: skip
    uc1, _ = law_out(b1[0], b1[1], b1[2], b1[3], b1[4], b1[5], b1[6], b1[7], qd1, h1, F1, dF1,
                     l1, dl1 * qd1, pL1, LW[3], LW[5], LW)  # fmt: skip
    plant_rates(y, min(max(uc0, -um), um), min(max(uc1, -um), um), PL, c2, s2, c1q, c12, l0, l1, k)


@_jit
def _finish(status, t_stop, sum2, smax, n_valid, out, p):
    out[p, 0] = status
    out[p, 1] = t_stop
    out[p, 2] = math.sqrt(sum2[0] / max(n_valid, 1)) / DEG
    out[p, 3] = math.sqrt(sum2[1] / max(n_valid, 1)) / DEG
    out[p, 4] = smax[0] / DEG if status == OK else np.nan
    out[p, 5] = smax[1] / DEG if status == OK else np.nan


@_jit
def _save(t, y, LW, sum2, smax, steady_from):
    for i in range(2):
        e = y[i] - (LW[27 + i] * math.sin(LW[29 + i] * t) + LW[31 + i])
        sum2[i] += e * e
        if t >= steady_from - 1e-9 and abs(e) > smax[i]:
            smax[i] = abs(e)


@nb.njit(parallel=True, cache=True, fastmath=FASTMATH, error_model="numpy")
def rollouts(kind, PLs, LW, nets, y0, h, n_steps, per_save, steady_from, CA, CB, CC):
    """Rollouts of every plant row of PLs (prange over plants): ck45 at step h for n_steps,
    the envelope checked on every stage state, a non-finite state or a violation stopping
    the run at its step's start; metrics on the save grid every per_save steps. Returns
    (n, 6): status, t_stop, rms e (2) [deg], steady max |e| (2) [deg]."""
    cen1, isig1, sc1, of1, w01, cen2, isig2, sc2, of2, w02 = nets
    n, m = PLs.shape[0], y0.shape[0]
    out = np.empty((n, 6))
    for p in nb.prange(n):
        PL = PLs[p]
        y = y0.copy()
        ys = np.empty(m)
        dY = np.zeros(m)
        k = np.empty(m)
        wk = np.empty(32)
        sum2 = np.zeros(2)
        smax = np.zeros(2)
        _save(0.0, y, LW, sum2, smax, steady_from)
        n_valid = 1
        status, t_stop = OK, n_steps * h
        for step in range(n_steps):
            t = step * h
            ys[:] = y
            bad = False
            for s in range(5):
                ts = t + CC[s] * h
                if kind == 0:
                    tbc_rhs(ts, ys, PL, LW, k)
                else:
                    annc_rhs(
                        ts,
                        ys,
                        PL,
                        LW,
                        cen1,
                        isig1,
                        sc1,
                        of1,
                        w01,
                        cen2,
                        isig2,
                        sc2,
                        of2,
                        w02,
                        k,
                        wk,
                    )
                a, b = CA[s], CB[s]
                for i in range(m):
                    dY[i] = a * dY[i] + h * k[i]
                    ys[i] += b * dY[i]
                tn = t + CC[s + 1] * h
                if margin(tn, math.exp(-LW[26] * tn), ys[0], ys[1], LW) <= 0.0:
                    bad = True
            finite = True
            for i in range(m):
                if not math.isfinite(ys[i]):
                    finite = False
            if bad or not finite:
                status, t_stop = (ENVELOPE if bad else NONFINITE), t
                break
            y[:] = ys
            if (step + 1) % per_save == 0:
                _save((step + 1) * h, y, LW, sum2, smax, steady_from)
                n_valid += 1
        _finish(status, t_stop, sum2, smax, n_valid, out, p)
    return out


# ------------------------------------------------------------------------- the harness
def build(name, plants, sc, umax):
    """(kind, plant rows, law row, nets, y0) of controller ``name`` on ehaarm plants."""
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
    from tests.reference import numpy_loop_for

    import ehaarm as ea

    ctrl = ea.tbc() if name == "tbc" else ea.load_annc()
    rows, loop, y0 = [], None, None
    for plant in plants:
        loop, y0 = numpy_loop_for(ctrl, plant, sc.demand(), sc.q0(), umax)
        check_geometry(loop, loop.p)
        rows.append(pack_plant(loop.p))
    LWrow, nets = pack_law(loop)
    if not nets:  # (a TBC: placeholders of the right types)
        z1, z2 = np.zeros((1, 8)), np.zeros(1)
        nets = (z1, z2, np.zeros(8), np.zeros(8), z2) * 2
    return (0 if name == "tbc" else 1), np.array(rows), LWrow, nets, np.asarray(y0, float)


def run_anchor(built, t1, dt, save_dt=0.01, steady_from=10.0):
    kind, rows, LWrow, nets, y0 = built
    n_steps = int(round(t1 / dt))
    per_save = int(round(save_dt / dt))
    return rollouts(
        kind, rows, LWrow, nets, y0, dt, n_steps, per_save, steady_from, CK_A, CK_B, CK_C
    )


# XLA's elementwise opcodes that are one arithmetic operation per element (FLOP class), and
# the transcendental ones, timed one by one (:func:`op_ns`); data movement (broadcast,
# slice, copy, ...) is not counted.
FLOP_OPS = frozenset(
    "add subtract multiply negate abs compare select and or not xor maximum minimum clamp "
    "divide round-nearest-even round-nearest-afz floor ceil sign convert".split()
)
TRANSCENDENTAL_OPS = (
    "tanh",
    "exponential",
    "log",
    "log-plus-one",
    "sqrt",
    "rsqrt",
    "sine",
    "cosine",
)


def rhs_ops(name: str, batch: int = 1024) -> dict:
    """Elementwise operations per sample of one evaluation of the library's closed-loop vector
    field on sim-uncertain (float32, vmapped over ``batch`` samples), counted in XLA's
    optimized program (its forward derivatives and fused computations included):
    {"flops": FLOP-class operations, opcode: count for each transcendental opcode}."""
    import re

    import jax
    import jax.numpy as jnp
    from profile_rhs import to_f32 as f32  # (scripts/: the float32 cast of the profile)

    import ehaarm as ea

    sc = ea.get_scenario("sim-uncertain")
    ctrl = f32(ea.tbc() if name == "tbc" else ea.load_annc())
    plant, dem = f32(sc.plant()), f32(sc.demand())
    rng = np.random.default_rng(0)
    q = jnp.asarray(np.asarray(dem(0.5))[None] + rng.normal(0, 0.02, (batch, 2)), jnp.float32)
    qd = jnp.asarray(rng.normal(0, 0.5, (batch, 2)), jnp.float32)
    p = jnp.asarray(rng.normal(0, 1, (batch, 2)), jnp.float32)
    c = jax.vmap(lambda a, b: ctrl.init_state(0.0, a, b, None))(q, qd)
    args = (plant, ctrl, dem, jnp.float32(20.0))
    t = jnp.float32(0.5)
    fn = jax.jit(jax.vmap(lambda a, b, m, s: ea.closed_loop_rhs(t, (a, b, m, s), args)))
    text = fn.lower(q, qd, p, c).compile().as_text()
    counts = {"flops": 0.0, **{k: 0.0 for k in TRANSCENDENTAL_OPS}}
    for m in re.finditer(r"= [a-z0-9]+\[([0-9,]*)\][^ ]* ([a-z\-]+)\(", text):
        shape, op = m.group(1), m.group(2)
        n = float(np.prod([int(d) for d in shape.split(",") if d])) / batch
        if op in FLOP_OPS:
            counts["flops"] += n
        elif op in counts:
            counts[op] += n
    return counts


def measured(name: str) -> tuple[dict, dict]:
    """(:func:`rhs_ops`, :func:`op_ns`) of controller ``name``, measured in a fresh process
    pinned to one core before JAX starts (as the sweep's workers are) and with JAX's
    defaults (float32)."""
    import json
    import subprocess

    core = min(os.sched_getaffinity(0))
    cmd = [sys.executable, __file__, "--measure", name, str(core)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    return got["counts"], got["ns_op"]


def op_ns(n: int = 4096, iters: int = 64) -> dict:
    """This CPU's time [ns] per element, on the core this process runs on, of XLA's fused
    float32 code: "flops", one FLOP-class operation at its best (16
    independent multiply-adds per element, summed: the instruction-level parallelism a
    vector field offers); each transcendental opcode, its cost on top of a multiply-add."""
    import jax
    import jax.numpy as jnp

    def ilp(x):
        return sum(x * (0.999 - 0.001 * i) + 1e-4 * i for i in range(16)) * (1 / 16)

    def chain(f):
        return lambda x: f(x * 0.999 + 1e-4)

    kernels = {
        "fma": (lambda x: x * 0.999 + 1e-4, 1),
        "flops": (ilp, 47),  # 16 multiply-adds, 15 adds, 1 multiply
        "tanh": (chain(jnp.tanh), 1),
        "exponential": (chain(lambda v: jnp.exp(v - 1.0)), 1),
        "log": (chain(lambda v: jnp.log(1.5 + v)), 1),
        "log-plus-one": (chain(lambda v: jnp.log1p(0.5 + v)), 1),
        "sqrt": (chain(lambda v: jnp.sqrt(1.5 + v)), 1),
        "rsqrt": (chain(lambda v: jax.lax.rsqrt(1.5 + v)), 1),
        "sine": (chain(jnp.sin), 1),
        "cosine": (chain(jnp.cos), 1),
    }
    x = jnp.linspace(-0.5, 0.5, n, dtype=jnp.float32)
    out = {}
    for key, (f, ops) in kernels.items():
        k = jax.jit(lambda x, f=f: jax.lax.fori_loop(0, iters, lambda i, v: f(v), x))
        k(x).block_until_ready()
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(10):
                y = k(x)
            y.block_until_ready()
            best = min(best, (time.perf_counter() - t0) / 10)
        out[key] = best / (n * iters) * 1e9 / ops
    fma = out.pop("fma")
    for key in TRANSCENDENTAL_OPS:  # (the multiply-add that feeds it, taken off)
        out[key] = max(out[key] - fma, 0.0)
    return out


def arithmetic_limit(name: str, t1: float, dt: float, stages: int = 5) -> dict:
    """The rate [rollouts/s] that the library's arithmetic allows on this machine: its
    operations per vector field (:func:`rhs_ops`) at this CPU's measured time for each
    (:func:`op_ns`), times the evaluations per rollout (stages per step times steps), over
    all cores; with the counts and the ns per evaluation."""
    counts, ns_op = measured(name)
    ns = sum(counts[k] * ns_op[k] for k in counts)
    evals = stages * round(t1 / dt)
    cores = len(os.sched_getaffinity(0))
    trans = sum(counts[k] for k in TRANSCENDENTAL_OPS)
    return dict(
        flops=counts["flops"],
        trans=trans,
        counts=counts,
        ns_op=ns_op,
        ns=ns,
        rate=cores / (evals * ns * 1e-9),
        cores=cores,
    )


def limit_line(lim: dict) -> str:
    """The limit as one printed line."""
    parts = ", ".join(
        f"{k} {lim['counts'][k]:.0f} x {lim['ns_op'][k]:.2f}"
        for k in TRANSCENDENTAL_OPS
        if lim["counts"][k] > 0
    )
    return (
        f"the library's vector field per sample: {lim['flops']:.0f} FLOP-class operations "
        f"x {lim['ns_op']['flops']:.4f} ns, {parts} ns (XLA's program, this CPU's fused float32 "
        f"code at its best, one core): {lim['ns']:.1f} ns per evaluation, a limit of "
        f"{lim['rate']:.0f} rollouts/s on {lim['cores']} cores"
    )


def check(name, fac, t1, dt, sc, umax, k=64) -> str:
    """The anchor (float64) against the library's fast loop in float64 at the same step and
    method on the first k plants of fac: status equal, RMS error and steady max |e| within
    1e-3 deg. Returns the line to print; raises SystemExit if the check fails."""
    import jax

    from ehaarm.sweep import DEFAULT_VARY, perturbed_plant

    sys.path.insert(0, os.path.dirname(__file__))
    from bench_sweep import _run_batch

    fac = fac[:k]
    mine = run_anchor(
        build(name, [perturbed_plant(DEFAULT_VARY, f) for f in fac], sc, umax), t1, dt
    )
    ref, _, _, _ = _run_batch(name, fac, t1, dt, "float64", jax.local_devices(), 128, "ck45", 0)
    same = mine[:, 0].astype(int) == ref["status"]
    ok = same & (ref["status"] == 0)
    d_rms = float(np.max(np.abs(mine[ok, 2:4] - ref["rms_e"][ok]))) if ok.any() else 0.0
    d_max = np.abs(mine[ok, 4:6] - ref["steady_max_e"][ok]) if ok.any() else np.zeros(1)
    d_max = float(np.nanmax(d_max)) if np.any(np.isfinite(d_max)) else float("nan")
    line = (
        f"anchor vs the engine (both float64) on {len(fac)} plants: status equal on "
        f"{int(same.sum())}/{len(fac)}; max |d rms e| {d_rms:.1e} deg, max |d steady max e| "
        f"{d_max:.1e} deg (nan: t1 < 10 s)"
    )
    if not (same.all() and d_rms <= 1e-3 and not d_max > 1e-3):
        raise SystemExit(f"the anchor disagrees with the engine: {line}")
    return line


def timed(name, plants, sc, umax, t1, dt) -> tuple[float, np.ndarray]:
    """(wall s, results) of the anchor on ehaarm plants, compiled beforehand (Numba's
    compilation, cached on disk, happens on a two-plant warm-up run)."""
    built = build(name, plants, sc, umax)
    run_anchor((built[0], built[1][:2], *built[2:]), 2 * dt, dt)
    t0 = time.perf_counter()
    out = run_anchor(built, t1, dt)
    return time.perf_counter() - t0, out


def main(argv=None) -> int:
    if argv is None and sys.argv[1:2] == ["--measure"]:  # (measured()'s process)
        import json

        os.sched_setaffinity(0, {int(sys.argv[3])})  # before JAX starts its threads
        print(json.dumps(dict(counts=rhs_ops(sys.argv[2]), ns_op=op_ns())))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="tbc,annc")
    ap.add_argument("--batch", type=int, default=1024, help="plants timed (default 1024)")
    ap.add_argument("--t1", type=float, default=20.0)
    ap.add_argument("--check", type=int, default=64, help="plants checked against the engine")
    a = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import ehaarm as ea
    from ehaarm.sweep import DEFAULT_VARY, VarySpec, perturbed_plant, sample_factors

    dt, umax = 1 / 1200, 20.0
    sc = ea.get_scenario("sim-uncertain")
    fac = sample_factors(VarySpec(), 0, np.arange(a.batch))
    plants = [perturbed_plant(DEFAULT_VARY, f) for f in fac]
    print(f"numba {nb.__version__}, {nb.get_num_threads()} threads; batch {a.batch}, t1 {a.t1} s")
    for name in a.controllers.split(","):
        print(f"[{name}] {check(name, fac, a.t1, dt, sc, umax, a.check)}", flush=True)
        wall, out = timed(name, plants, sc, umax, a.t1, dt)
        print(f"[{name}] anchor {a.batch / wall:.1f} rollouts/s ({wall:.1f} s)", flush=True)
        lim = arithmetic_limit(name, a.t1, dt)
        print(f"[{name}] {limit_line(lim)}; the anchor reaches {a.batch / wall / lim['rate']:.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
