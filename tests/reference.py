"""An independent NumPy implementation of the plant, written from the paper's equations
(4)-(8) with the errata of docs/model.md, for the tests. It deliberately uses the paper's arccos form of
the force arm (4) and numpy.linalg.solve, not the package's law-of-sines form and Cramer.
The hydraulics beyond the paper's model (``ehaarm.Hydraulics``): the valve-controlled
cylinder in physical units (:func:`load_rate` for the symmetric cylinder, :func:`chamber_rhs`
for the two chambers of a single-rod one), with its own stroke geometry (:func:`rod_position`).

On that plant, the independent closed loop of PID, TBC and ANNC (:class:`ClosedLoop`, built
from ehaarm's objects by :func:`numpy_loop_for`), its SciPy rollout (:func:`scipy_rollout`)
and its metrics (:func:`reference_metrics`): the reference of ``tests/test_fast_loop.py``
and of ``scripts/bench_sweep.py``'s SciPy baseline. NumPy and SciPy only, float64; nothing
of ehaarm is called, only the fields of its objects are read."""

import math
import time
from typing import NamedTuple

import numpy as np

DEG = np.pi / 180

NOMINAL = dict(
    m1=6.012,
    m2=1.479,
    mf=1.068,
    I1=0.118,
    I2=0.017,
    Lc1=0.177,
    Lc2=0.114,
    L1=0.438,
    L2=0.345,
    g=9.81,
    mu=500.0,
    friction_speed=0.1,
    kappa=0.403,
    varsigma=0.055,
    eps=(6.1 * DEG, 13.8 * DEG),
    A_p=4.91e-4,
    K_sv=0.125,
    a0=2.2e8,
    b0=124.0,
)


def force_arm(p, q):
    k, s = p["kappa"], p["varsigma"]
    th = np.asarray(q) + np.asarray(p["eps"])
    c = np.sqrt(k**2 + s**2 - 2 * k * s * np.cos(th))
    return k * np.sin(np.arccos((k**2 + c**2 - s**2) / (2 * k * c)))


def matrices(p, q, qd):
    m1, m2, mf = p["m1"], p["m2"], p["mf"]
    L1, L2, Lc1, Lc2 = p["L1"], p["L2"], p["Lc1"], p["Lc2"]
    n1 = m1 * Lc1**2 + m2 * L1**2 + mf * L1**2 + p["I1"]
    n2 = m2 * Lc2**2 + mf * L2**2 + p["I2"]
    n3 = m2 * L1 * Lc2 + mf * L1 * L2
    n4 = m1 * Lc1 + m2 * L1 + mf * L1
    n5 = m2 * Lc2 + mf * L2
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    H = np.array([[n1 + n2 + 2 * n3 * c2, n2 + n3 * c2], [n2 + n3 * c2, n2]])
    C = np.array([[-n3 * qd[1] * s2, -n3 * (qd[0] + qd[1]) * s2], [n3 * qd[0] * s2, 0.0]])
    g = p["g"]
    G = np.array(
        [n4 * g * np.cos(q[0]) + n5 * g * np.cos(q[0] + q[1]), n5 * g * np.cos(q[0] + q[1])]
    )
    return H, C, G


# The end stops at the joint ranges of section IV: a one-sided spring-damper bumper.
STOPS = dict(
    lower=np.array([29.84, 47.85]) * DEG,
    upper=np.array([115.76, 135.92]) * DEG,
    stiffness=np.array([1.5e5, 1.5e5]),
    damping=np.array([100.0, 30.0]),
    engage=1e-4,
)


def friction(p, qd, l):
    """Coulomb (tanh-smoothed) plus viscous friction force of the cylinders [N]."""
    qd = np.asarray(qd)
    return p["mu"] * np.tanh(qd / p["friction_speed"]) + p.get("viscous", 0.0) * l * qd


def contact(stops, q, qd):
    """Joint torque of the end stops, joint by joint: k d + c min(1, d / d_c) d' while the
    penetration d past a stop is positive and the force pushes, else zero."""
    tau = np.zeros(2)
    if stops is None:
        return tau
    for i in range(2):
        if q[i] < stops["lower"][i]:
            d, d_rate, sign = stops["lower"][i] - q[i], -qd[i], 1.0
        elif q[i] > stops["upper"][i]:
            d, d_rate, sign = q[i] - stops["upper"][i], qd[i], -1.0
        else:
            continue
        c = stops["damping"][i] * min(1.0, d / stops["engage"])
        push = stops["stiffness"][i] * d + c * d_rate
        tau[i] = sign * push if push > 0 else 0.0
    return tau


# ======================================================================== the hydraulics
# The valve-controlled cylinder of each joint (issue 31), in physical units, written from
# its equations (piston flow, stroke-dependent chamber volumes, a valve rated by its flow,
# separate leakages) with its own geometry: the pin-to-pin length c(q) by the law of
# cosines, the rod velocity l(q) qdot with the arccos form of the force arm (4) above. With
# no supply (None) or an infinite one the plant is the paper's (2), p_L' = K_sv a0 u - b0
# p_L; with a finite supply, a0 and b0 do not enter it.

# Hydraulics' defaults: the parameters a dict lacks (:func:`hydraulics`). Units SI, u in mA.
HYDRAULICS = dict(
    supply=50e5,  # p_s [Pa]
    supply_rise=0.0,  # the supply line's build-up time [s] (0: p_s from t = 0)
    tank=0.0,  # p_T, the return's pressure [Pa]
    beta=6.9e8,  # the oil's effective bulk modulus [Pa]
    stroke=0.08,  # L [m]
    dead=1.0e-5,  # V_0, each chamber's volume at the stroke's end [m^3]
    rated_flow=4e-3 / 60,  # Q_n [m^3/s] at rated_current and rated_drop
    rated_current=20.0,  # i_n [mA]
    rated_drop=70e5,  # dp_n [Pa] over the whole valve: dp_n / 2 per land
    leak_in=2e-13,  # C_in [m^3/(s Pa)] across the piston, a -> b
    leak_ex=0.0,  # C_ex [m^3/(s Pa)] from each chamber to tank
    cavitation=-1e5,  # [Pa]: where a falling chamber pressure stops (0 bar absolute)
)
CAVITATION_BAND = 0.5e5  # [Pa] above it, over which the fall is throttled
# the joint ranges of section IV, whose travel is centred in the stroke (not the end stops:
# a plant without stops has the same cylinders)
JOINT_RANGE = (np.array([29.84, 47.85]) * DEG, np.array([115.76, 135.92]) * DEG)
ORIFICE_DELTA = 1e-2  # the regularisation of the orifices' root, a fraction of p_s


def hydraulics(p) -> dict:
    """The hydraulic parameters of the parameter dict p, HYDRAULICS's where p has none."""
    return {k: v if p.get(k) is None else p[k] for k, v in HYDRAULICS.items()}


def pin_length(p, q):
    """c(q) [m]: the cylinder's pin-to-pin length, by the law of cosines in the triangle
    of sides kappa and varsigma at the angle q + eps."""
    k, s = p["kappa"], p["varsigma"]
    return np.sqrt(k**2 + s**2 - 2 * k * s * np.cos(np.asarray(q) + np.asarray(p["eps"])))


def rod_position(p, q):
    """y [m]: the piston's travel from the bore side's end, c(q) - c_0, with c_0 the length
    that centres the joint range's travel in the stroke."""
    stroke = hydraulics(p)["stroke"]
    lo, hi = JOINT_RANGE
    c0 = (pin_length(p, lo) + pin_length(p, hi)) / 2 - stroke / 2
    return pin_length(p, q) - c0


def rod_velocity(p, q, qd):
    """y' = dc/dq qdot [m/s], dc/dq the force arm (4) (the arccos form, :func:`force_arm`)."""
    return force_arm(p, q) * np.asarray(qd)


def chamber_volumes(p, q, alpha=1.0):
    """(V_a, V_b) [m^3]: V_0 + A_p y and V_0 + alpha A_p (L - y)."""
    h = hydraulics(p)
    y = rod_position(p, q)
    return h["dead"] + p["A_p"] * y, h["dead"] + alpha * p["A_p"] * (h["stroke"] - y)


def valve_coefficient(p):
    """K_v [m^3/(s mA Pa^0.5)] of one land: Q_n at i_n with dp_n / 2 across it."""
    h = hydraulics(p)
    return h["rated_flow"] / (h["rated_current"] * np.sqrt(h["rated_drop"] / 2))


def signed_root(drop, supply, delta=ORIFICE_DELTA):
    """The signed square root of a pressure drop [Pa^0.5]: exact (delta None) or
    regularised, sqrt(p_s) z (z^2 + d^2)^(-1/4) / (1 + d^2)^(-1/4) with z = drop / p_s."""
    drop = np.asarray(drop, dtype=np.float64)
    if delta is None:
        return np.sign(drop) * np.sqrt(np.abs(drop))
    z = drop / supply
    return np.sqrt(supply) * z * (z * z + delta * delta) ** -0.25 / (1 + delta * delta) ** -0.25


def line_pressure(p, t):
    """P(t) [Pa]: the supply line's pressure, rising linearly from tank pressure over
    ``supply_rise`` seconds (p_s throughout without a build-up)."""
    h = hydraulics(p)
    if not np.any(h["supply_rise"]):
        return h["supply"]
    frac = np.minimum(1.0, t / np.where(h["supply_rise"] > 0, h["supply_rise"], 1.0))
    frac = np.where(h["supply_rise"] > 0, frac, 1.0)
    return h["tank"] + (h["supply"] - h["tank"]) * frac


def load_rate(p, q, qd, pL, u, supply=None, line=None, delta=ORIFICE_DELTA):
    """p_L' [Pa/s] of the symmetric cylinder (no rod), Merritt's load-pressure form at
    mid-stroke: (V_t / 4 beta) p_L' = Q_L - C_tl p_L - A_p y', V_t = 2 V_0 + A_p L,
    C_tl = C_in + C_ex / 2, Q_L = K_v u r((P - p_T - sgn(u) p_L) / 2) (sgn(0) = +1);
    ``supply`` (default p's) None or inf: the paper's K_sv a0 u - b0 p_L. ``line``: P
    (default p_s)."""
    h = hydraulics(p)
    supply = p.get("supply") if supply is None else supply
    pL, u = np.asarray(pL, dtype=np.float64), np.asarray(u, dtype=np.float64)
    if supply is None or not np.all(np.isfinite(supply)):
        return p["K_sv"] * p["a0"] * u - p["b0"] * pL
    line = supply if line is None else line
    v_t = 2 * h["dead"] + p["A_p"] * h["stroke"]
    c_tl = h["leak_in"] + h["leak_ex"] / 2
    drop = (line - h["tank"] - np.where(u >= 0, pL, -pL)) / 2
    q_l = valve_coefficient(p) * u * signed_root(drop, supply, delta)
    return 4 * h["beta"] / v_t * (q_l - c_tl * pL - p["A_p"] * rod_velocity(p, q, qd))


def plant_rhs(p, q, qd, pL, u, stops=STOPS, supply=None, delta=None, line=None):
    """(qdot, qddot, pLdot) of (8) with the end stops' contact; p_L' the paper's K_sv a0 u -
    b0 p_L or, with a finite ``supply`` pressure [Pa], the symmetric cylinder's
    (:func:`load_rate`: the parameters of ``hydraulics(p)``, the exact root for delta None,
    ``line``: the supply line's pressure while it builds up)."""
    q, qd, pL, u = map(np.asarray, (q, qd, pL, u))
    H, C, G = matrices(p, q, qd)
    l = force_arm(p, q)
    tau = pL * l * p["A_p"] + contact(stops, q, qd)
    qdd = np.linalg.solve(H, tau - friction(p, qd, l) * l - C @ qd - G)
    if supply is None:
        pdot = p["K_sv"] * p["a0"] * u - p["b0"] * pL
    else:
        pdot = load_rate(p, q, qd, pL, u, supply=supply, line=line, delta=delta)
    return qd, qdd, pdot


def chamber_rhs(p, q, qd, pa, pb, u, line=None, delta=ORIFICE_DELTA):
    """(p_a', p_b') [Pa/s] of the bore (a) and annulus (b) chambers of a single-rod cylinder
    (area ratio p["alpha"], supply p["supply"]; ``line``: P, default p_s):
    (V_a / beta) p_a' = Q_a - C_in (p_a - p_b) - C_ex (p_a - p_T) - A_p y',
    (V_b / beta) p_b' = Q_b + C_in (p_a - p_b) - C_ex (p_b - p_T) + A_b y', with
    u >= 0: Q_a = K_v u r(P - p_a), Q_b = -K_v u r(p_b - p_T); u < 0: Q_a = K_v u r(p_a - p_T),
    Q_b = -K_v u r(P - p_b)."""
    h = hydraulics(p)
    alpha, supply = p["alpha"], h["supply"]
    line = supply if line is None else line
    pa, pb, u = (np.asarray(a, dtype=np.float64) for a in (pa, pb, u))
    fwd = u >= 0
    k_v, p_t = valve_coefficient(p), h["tank"]
    q_a = k_v * u * signed_root(np.where(fwd, line - pa, pa - p_t), supply, delta)
    q_b = -k_v * u * signed_root(np.where(fwd, pb - p_t, line - pb), supply, delta)
    v_a, v_b = chamber_volumes(p, q, alpha)
    yd = rod_velocity(p, q, qd)
    leak = h["leak_in"] * (pa - pb)
    dpa = h["beta"] / v_a * (q_a - leak - h["leak_ex"] * (pa - p_t) - p["A_p"] * yd)
    dpb = h["beta"] / v_b * (q_b + leak - h["leak_ex"] * (pb - p_t) + alpha * p["A_p"] * yd)
    return cavitating(dpa, pa, h["cavitation"]), cavitating(dpb, pb, h["cavitation"])


def cavitating(rate, p, cavitation):
    """A chamber's pressure rate with cavitation: falling rates scaled by the cubic
    smoothstep 3 x^2 - 2 x^3 of x = (p - cavitation) / CAVITATION_BAND in [0, 1]."""
    x = np.clip((np.asarray(p) - cavitation) / CAVITATION_BAND, 0.0, 1.0)
    scale = 3 * x**2 - 2 * x**3
    return np.where(np.asarray(rate) < 0, rate * scale, rate)


def chamber_null(line, alpha, pL=0.0, tank=0.0):
    """(p_a, p_b) at the valve's null with load pressure pL: p_a + p_b = P + p_T (equal
    drops over the two metering orifices) and p_a - alpha p_b = pL, p_b kept >= 0 with
    p_a >= 0."""
    pb = np.maximum(np.maximum((line + tank - pL) / (1 + alpha), -pL / alpha), 0.0)
    return pL + alpha * pb, pb


# ============================================================================= closed loop
# An independent NumPy closed loop of PID, TBC and ANNC on the plant above (plant_rhs, with
# the end stops), for the tests and scripts/bench_sweep.py: the laws are written here from
# the paper's equations (PID of section IV; PPC (12)-(17); backstepping (18), (21)/(30),
# (24), (41); RBF features (27), adaptive law (29) with leakage; the ANNC's dirty-derivative
# estimate of qddot), reading only the fields of ehaarm's objects, never calling ehaarm.
# The package computes alpha1dot and alpha2dot by forward-mode autodiff; here alpha1dot is
# the closed-form chain rule and alpha2dot a complex step (exact to rounding, no step
# size to tune) along (1, qdot, qddot_hat, controller state rate).

# the solver's state carries p_L in MPa, as the package's does
P_SCALE = 1e6
# status codes, as ehaarm's
OK, SOLVER, NONFINITE, ENVELOPE = 0, 1, 2, 3
_STEP = 1e-30  # the complex step


def _f64(x):
    """float64: a Python float for a scalar (cheap arithmetic), else an array."""
    a = np.asarray(x, dtype=np.float64)
    return float(a) if a.ndim == 0 else a


def _arm_dict(arm) -> dict:
    if bool(getattr(arm, "exact_sign", False)):
        raise NotImplementedError("the reference's friction is the tanh form only")
    names = ("m1", "m2", "mf", "I1", "I2", "Lc1", "Lc2", "L1", "L2", "g", "mu", "viscous")
    return {**{k: _f64(getattr(arm, k)) for k in names}, "friction_speed": _f64(arm.friction_speed)}


def _actuator_dict(act) -> dict:
    return {
        k: _f64(getattr(act, k)) for k in ("kappa", "varsigma", "eps", "A_p", "K_sv", "a0", "b0")
    }


def _stops_dict(stops):
    if stops is None:
        return None
    names = ("lower", "upper", "stiffness", "damping", "engage")
    return {k: _f64(getattr(stops, k)) for k in names}


def numpy_params(plant) -> dict:
    """The parameters of an ``ehaarm.Plant`` as this module's parameter dict (the keys of
    NOMINAL, plus ``viscous`` and ``stops``: a dict as STOPS, or None; the hydraulics: the
    keys of HYDRAULICS, ``supply`` None without Hydraulics, ``rod`` and its area ratio
    ``alpha`` (None: the symmetric cylinder) and ``reading``), float64. A field the
    Hydraulics lacks takes HYDRAULICS's value."""
    h = plant.hydraulics
    out = {
        **_arm_dict(plant.arm),
        **_actuator_dict(plant.actuator),
        "stops": _stops_dict(plant.stops),
        "delay": float(plant.delay),
    }
    fields = dict(supply_rise="rise")  # this module's names of Hydraulics' fields
    for k, default in HYDRAULICS.items():
        v = None if h is None else getattr(h, fields.get(k, k), None)
        out[k] = default if v is None else _f64(v)
    out["supply"] = None if h is None else _f64(h.supply)
    rod = None if h is None else getattr(h, "rod", None)
    out["rod"] = None if rod is None else _f64(rod)
    # the chambers' area ratio A_b / A_p from the rod: (D^2 - d^2) / D^2, D the bore
    out["alpha"] = None if rod is None else 1 - out["rod"] ** 2 / (4 * out["A_p"] / math.pi)
    out["reading"] = "force" if h is None else h.reading_name
    return out


def rbf_features(net: dict, X):
    """S(X) of (27): exp(-|Xn - mu_j|^2 / sigma_j^2) on Xn = 2 (X - lo) / (hi - lo) - 1."""
    xn = 2.0 * (X - net["lo"]) / (net["hi"] - net["lo"]) - 1.0
    d = xn[None, :] - net["centres"]
    return np.exp(-np.sum(d * d, axis=1) / net["sigma2"])


class ClosedLoop:
    """The closed loop of one controller on one plant, as an ODE on
    y = [q (2), qdot (2), p_L / 1e6 (2), controller state]: PID, the error's integral (2);
    TBC, none; ANNC, W1 (k1), W2 (k2) and the velocity filter (2).

    ``law``: dict with ``kind`` ("pid", "tbc" or "annc") and the controller's gains and
    nominal parameters (see :func:`numpy_loop_for`); ``plant``: a :func:`numpy_params`
    dict; ``demand``: (amplitude, omega, offset) of q_d = A sin(w t) + offset [rad];
    ``umax``: the saturation [mA] (inf: none); ``ppc``: dict k_lo, k_hi, rho0, rho_inf, lam.
    """

    def __init__(self, law: dict, plant: dict, demand, umax, ppc: dict):
        self.law, self.p = law, plant
        self.kind = law["kind"]
        self.A, self.w, self.off = (_f64(x) for x in demand)
        self.umax = float(umax)
        self.ppc = ppc
        self.uses_ppc = self.kind != "pid"
        self.delayed = plant.get("delay", 0.0) > 0
        self.alpha = plant.get("alpha")  # chambers: y[4:6] holds p_a, the last two p_b
        # with chambers the law reads the force's p_a - alpha p_b, or the transducers'
        # difference p_a - p_b with Hydraulics(reading="difference")
        self.difference = self.alpha is not None and plant.get("reading") == "difference"

    # -- demand and envelope ----------------------------------------------------------
    def demand(self, t):
        """(q_d, q_d', q_d'') at t (t may be complex)."""
        st, ct = np.sin(self.w * t), np.cos(self.w * t)
        return self.A * st + self.off, self.A * self.w * ct, -self.A * self.w**2 * st

    def rho(self, t):
        """(rho, rho', rho'') of Definition 2."""
        c = self.ppc
        ex = (c["rho0"] - c["rho_inf"]) * np.exp(-c["lam"] * t)
        return ex + c["rho_inf"], -c["lam"] * ex, c["lam"] ** 2 * ex

    def margin(self, t, q):
        """Smallest distance of e to the envelope k rho(t), over its half-width."""
        rho = self.rho(t)[0]
        lo, hi = self.ppc["k_lo"] * rho, self.ppc["k_hi"] * rho
        e = q - self.demand(t)[0]
        return float(np.min(np.minimum(e - lo, hi - e) / (0.5 * (hi - lo))))

    # -- backstepping -----------------------------------------------------------------
    def alpha1(self, t, q, qd):
        """alpha1 of (18), its rate along qdot (the chain rule, closed form), z1 of (12)
        and r of (17); analytic in its arguments (complex-step safe)."""
        c1, klo, khi = self.law["c1"], self.ppc["k_lo"], self.ppc["k_hi"]
        x1d, x1d_dot, x1d_ddot = self.demand(t)
        rho, rho_dot, rho_ddot = self.rho(t)
        e, e_dot = q - x1d, qd - x1d_dot
        s = e / rho
        s_dot = (e_dot - s * rho_dot) / rho
        # Outside the envelope, where a run stops, (12) is evaluated at s clamped just
        # inside it (as ehaarm does), so that the right-hand side stays finite and the
        # solver steps across the boundary to the stop event instead of stalling before it.
        lo_s, hi_s = klo + 1e-9 * (khi - klo), khi - 1e-9 * (khi - klo)
        s = np.where((s.real < lo_s) | (s.real > hi_s), np.clip(s.real, lo_s, hi_s), s)
        z1 = np.log(1 - s / klo) - np.log(1 - s / khi)
        g = 1 / (s - klo) + 1 / (khi - s)  # dz1/ds
        g_s = -1 / (s - klo) ** 2 + 1 / (khi - s) ** 2
        r = g / rho
        r_dot = (g_s * s_dot - r * rho_dot) / rho
        a1 = x1d_dot + e * rho_dot / rho - c1 * z1 / r
        a1_dot = (
            x1d_ddot
            + (e_dot * rho_dot + e * rho_ddot) / rho
            - e * rho_dot**2 / rho**2
            - c1 * (g * s_dot / r - z1 * r_dot / r**2)
        )
        return a1, a1_dot, z1, r

    def model_term(self, q, qd, a1, a1_dot, W):
        """F of (21) (TBC: the nominal model) or (30) (ANNC: W' S(X)), and the ANNC's
        features S(X) (TBC: None)."""
        law = self.law
        if self.kind == "tbc":
            nom = law["model"]
            H, C, G = matrices(nom, q, qd)
            l = force_arm(nom, q)
            # the friction at the virtual velocity alpha1 (the default) or at qdot
            v = a1 if law["friction_at"] == "alpha1" else qd
            return H @ a1_dot + C @ a1 + G + friction(nom, v, l) * l, None
        X = np.concatenate([q, qd, a1, a1_dot])
        S1, S2 = (rbf_features(n, X) for n in law["nets"])
        return np.array([W[0] @ S1, W[1] @ S2]), (S1, S2)

    def alpha2(self, t, q, qd, W):
        """alpha2 of (21)/(30) and the quantities on the way."""
        act, c2 = self.law["actuator"], self.law["c2"]
        a1, a1_dot, z1, r = self.alpha1(t, q, qd)
        z2 = qd - a1
        F, S = self.model_term(q, qd, a1, a1_dot, W)
        l = force_arm(act, q)
        return (-r * z1 + F - c2 * z2) / (act["A_p"] * l), (z2, l, S)

    def split(self, y):
        """(q, qdot, p_L [Pa], controller state) of the ODE state (whose last two entries,
        with a transport delay, are the state of its Padé approximation)."""
        n_extra = 2 * self.delayed + 2 * (self.alpha is not None)
        q, qd, pL, c = y[0:2], y[2:4], y[4:6] * P_SCALE, y[6 : len(y) - n_extra]
        if self.alpha is not None:  # the force's load pressure of the two chambers
            pL = pL - self.alpha * y[-2:] * P_SCALE
        if self.kind == "annc":
            k1 = self.law["w1_0"].shape[0]
            c = (c[:k1], c[k1:-2], c[-2:])  # W1, W2, velocity filter
        return q, qd, pL, c

    def control(self, t, y):
        """(commanded current u [mA], d(controller state)/dt) at state y."""
        q, qd, pL, c = self.split(y)
        if self.difference:  # the law reads the transducers' p_a - p_b
            pL = (y[4:6] - y[-2:]) * P_SCALE
        law = self.law
        if self.kind == "pid":
            x1d, x1d_dot, _ = self.demand(t)
            err = x1d - q
            return law["kp"] * err + law["ki"] * c + law["kd"] * (x1d_dot - qd), err
        # alpha2dot: d alpha2 / dt along (1, qdot, qddot_hat, Wdot), by a complex step
        h = _STEP
        if self.kind == "tbc":
            # qddot_hat: the nominal model's (which knows no end stops); the complex step's
            # real part is alpha2 itself (its error is O(h^2), nothing in float64)
            qdd_hat = plant_rhs(law["model"], q, qd, pL, np.zeros(2), stops=None)[1]
            a2c, inner = self.alpha2(t + 1j * h, q + 1j * h * qd, qd + 1j * h * qdd_hat, None)
            a2, z2, l = a2c.real, inner[0].real, inner[1].real
            c_dot = np.zeros(0)
        else:
            W, filt, tau = c[:2], c[2], law["accel_tau"]
            qdd_hat = (qd - filt) / tau  # the dirty derivative
            a2, (z2, l, S) = self.alpha2(t, q, qd, W)
            prior = law["leak_to"] == "prior"
            leak = [W[i] - law[f"w{i + 1}_0"] if prior else W[i] for i in range(2)]
            gam, eta = law["gamma"], law["eta"]
            W_dot = [-gam * (S[i] * z2[i] + eta * leak[i]) for i in range(2)]  # (29)
            c_dot = np.concatenate([W_dot[0], W_dot[1], qdd_hat])
            Wc = [W[i] + 1j * h * W_dot[i] for i in range(2)]
            a2c, _ = self.alpha2(t + 1j * h, q + 1j * h * qd, qd + 1j * h * qdd_hat, Wc)
        a2_dot = a2c.imag / h
        act = law["actuator"]
        z3 = pL - a2
        v = -law["c3"] * z3 - act["A_p"] * l * z2 + act["b0"] * pL + a2_dot  # (24)
        return v / (act["K_sv"] * act["a0"]), c_dot  # (41)

    def applied(self, y, u):
        """(the current the valve gets, the Padé state's rate) for the saturated command u:
        u itself, or, with a delay T, e^(-sT) ~ (1 - sT/2) / (1 + sT/2) realised as
        u_a = 2 x - u (within the rails), x' = (u - x) / (T / 2)."""
        if not self.delayed:
            return u, np.zeros(0)
        end = len(y) - 2 * (self.alpha is not None)  # the Padé state sits before p_b
        x, half = y[end - 2 : end], self.p["delay"] / 2
        return np.clip(2 * x - u, -self.umax, self.umax), (u - x) / half

    def rhs(self, t, y):
        u_cmd, c_dot = self.control(t, y)
        u, x_dot = self.applied(y, np.clip(u_cmd, -self.umax, self.umax))
        q, qd, pL, _ = self.split(y)
        supply = self.p.get("supply")
        line = None if supply is None else line_pressure(self.p, t)  # the build-up, linear
        dq, dqd, dp = plant_rhs(
            self.p, q, qd, pL, u, stops=self.p["stops"], supply=supply, delta=1e-2, line=line
        )
        if self.alpha is None:
            return np.concatenate([dq, dqd, dp / P_SCALE, c_dot, x_dot])
        pa, pb = y[4:6] * P_SCALE, y[-2:] * P_SCALE
        dpa, dpb = chamber_rhs(self.p, q, qd, pa, pb, u, line)
        return np.concatenate([dq, dqd, dpa / P_SCALE, c_dot, x_dot, dpb / P_SCALE])

    def signals(self, ts, ys):
        """On saved states ys (T, n) at ts (T,): e [rad], u_cmd, u [mA], margin [-] and the
        contact torque tau_contact [N m], as ehaarm's Signals."""
        out = {k: [] for k in ("e", "u_cmd", "u", "margin", "tau_contact")}
        for t, y in zip(ts, ys):
            q, qd, _, _ = self.split(y)
            u_cmd = self.control(t, y)[0]
            out["e"].append(q - self.demand(t)[0])
            out["u_cmd"].append(u_cmd)
            out["u"].append(self.applied(y, np.clip(u_cmd, -self.umax, self.umax))[0])
            out["margin"].append(self.margin(t, q))
            out["tau_contact"].append(contact(self.p["stops"], q, qd))
        return {k: np.array(v) for k, v in out.items()}


def _net_dict(net) -> dict:
    return dict(
        centres=_f64(net.centres), sigma2=_f64(net.sigma2), lo=_f64(net.in_lo), hi=_f64(net.in_hi)
    )


def numpy_loop_for(ctrl, plant, demand, q0, umax):
    """(ClosedLoop, y0) of an ehaarm controller (``PID``, ``tbc()``, ``annc()``/``load_annc()``)
    on an ehaarm ``Plant`` with a ``SineDemand``, from rest at q0 [rad]; reads their fields."""
    c = ctrl.ppc
    ppc = dict(
        k_lo=_f64(c.k_lo),
        k_hi=_f64(c.k_hi),
        rho0=_f64(c.rho0),
        rho_inf=_f64(c.rho_inf),
        lam=float(c.lam),
    )
    y0 = [_f64(q0), np.zeros(4)]
    if hasattr(ctrl, "kp"):
        law = dict(kind="pid", kp=_f64(ctrl.kp), ki=_f64(ctrl.ki), kd=_f64(ctrl.kd))
        y0.append(np.zeros(2))
    else:
        law = dict(
            c1=_f64(ctrl.c1),
            c2=_f64(ctrl.c2),
            c3=_f64(ctrl.c3),
            actuator=_actuator_dict(ctrl.actuator),
        )
        m = ctrl.model
        if hasattr(m, "net1"):
            if getattr(m, "oracle", None) is not None:
                raise NotImplementedError("an ANNC with an oracle")
            law.update(
                kind="annc",
                nets=[_net_dict(m.net1), _net_dict(m.net2)],
                w1_0=_f64(m.w1_0),
                w2_0=_f64(m.w2_0),
                gamma=float(m.gamma),
                eta=float(m.eta),
                accel_tau=float(m.accel_tau),
                leak_to=m.leak_to,
            )
            y0 += [_f64(m.w1_0), _f64(m.w2_0), np.zeros(2)]  # the filter starts at qdot(0)
        else:
            law.update(
                kind="tbc",
                model={**_arm_dict(m.arm), **_actuator_dict(m.actuator)},
                friction_at=m.friction_at,
            )
    dem = (demand.amplitude, demand.omega, demand.offset)
    loop = ClosedLoop(law, numpy_params(plant), dem, umax, ppc)
    if loop.alpha is not None:  # from rest at the valve's null: p_a in y[4:6], p_b last
        pa, pb = chamber_null(line_pressure(loop.p, 0.0), loop.alpha, 0.0, loop.p["tank"])
        y0[1] = np.concatenate([np.zeros(2), np.broadcast_to(pa, (2,)) / P_SCALE])
    if loop.delayed:  # the Padé state starts where the applied current is 0: x = u(0) / 2
        y0.append(np.zeros(2))
    if loop.alpha is not None:
        y0.append(np.broadcast_to(pb, (2,)) / P_SCALE)
    if loop.delayed:
        u0 = loop.control(0.0, np.concatenate(y0))[0]
        y0[-1 - (loop.alpha is not None)] = np.clip(u0, -loop.umax, loop.umax) / 2
    return loop, np.concatenate(y0)


class RefRollout(NamedTuple):
    """A SciPy rollout on the save grid ts: states y (T, n) (NaN after a stop), valid (T,),
    status (ehaarm's codes), t_stop [s], the number of right-hand side calls, wall seconds
    and solve_ivp's own status."""

    ts: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    status: int
    t_stop: float
    nfev: int
    wall: float
    scipy_status: int


def scipy_rollout(loop, y0, t1, save_dt=0.01, rtol=1e-8, atol=1e-10, method="RK45"):
    """Serial solve_ivp of the closed loop to t1, saved every save_dt; a backstepping law
    stops (ENVELOPE) where the error meets its envelope, as ehaarm's loop does."""
    from scipy.integrate import solve_ivp

    ts = np.linspace(0, t1, int(round(t1 / save_dt)) + 1)
    events = None
    if loop.uses_ppc:

        def outside(t, y):
            return loop.margin(t, y[0:2])

        outside.terminal, outside.direction = True, -1
        events = [outside]
    t0 = time.perf_counter()
    sol = solve_ivp(
        loop.rhs, (0, t1), y0, method=method, t_eval=ts, rtol=rtol, atol=atol, events=events
    )
    wall = time.perf_counter() - t0
    n = sol.y.shape[1]
    y = np.full((ts.shape[0], len(y0)), np.nan)
    y[:n] = sol.y.T
    if sol.status == 0:
        status, t_stop = OK, float(t1)
    elif sol.status == 1:
        status, t_stop = ENVELOPE, float(sol.t_events[0][0])
    else:
        status = SOLVER if np.all(np.isfinite(sol.y)) else NONFINITE
        t_stop = float(sol.t[-1]) if n else 0.0
    valid = np.arange(ts.shape[0]) < n
    if status == OK:
        valid[:] = True
    return RefRollout(ts, y, valid, status, t_stop, int(sol.nfev), wall, int(sol.status))


def reference_metrics(loop, roll, steady_from=10.0) -> dict:
    """ehaarm's Metrics (deg, mA, s) from the reference's save grid, over its valid part."""
    v = roll.valid
    sig = loop.signals(roll.ts[v], roll.y[v])
    ts, dt = roll.ts[v], roll.ts[1] - roll.ts[0]
    e = np.abs(sig["e"]) / DEG
    steady = ts >= steady_from
    outside = sig["margin"] <= 0
    return dict(
        steady_max_e=np.max(e[steady], axis=0)
        if roll.status == OK and steady.any()
        else np.full(2, np.nan),
        rms_e=np.sqrt(np.mean(e**2, axis=0)),
        peak_u=np.max(np.abs(sig["u"]), axis=0),
        peak_u_cmd=np.max(np.abs(sig["u_cmd"]), axis=0),
        sat_frac=np.mean(np.any(np.abs(sig["u_cmd"]) > loop.umax * (1 + 1e-12), axis=1)),
        u2_int=np.sum(sig["u"] ** 2, axis=0) * dt,
        min_margin=np.min(sig["margin"]),
        # a run stopped where it left the envelope (even between two saved times), or by a
        # solver failure, did not hold it
        envelope_held=not outside.any() and roll.status == 0,
        t_violation=ts[outside][0]
        if outside.any()
        else (roll.t_stop if roll.status == ENVELOPE else np.inf),
        t_contact=np.sum(sig["tau_contact"] != 0, axis=0) * dt,
    )
