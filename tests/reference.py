"""An independent NumPy implementation of the plant, written from the paper's equations
(4)-(8) with the errata of docs/model.md, for the tests. It deliberately uses the paper's arccos form of
the force arm (4) and numpy.linalg.solve, not the package's law-of-sines form and Cramer."""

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


def plant_rhs(p, q, qd, pL, u, stops=STOPS):
    """(qdot, qddot, pLdot) of (8) with v = K_sv a0 u, and the end stops' contact."""
    q, qd, pL, u = map(np.asarray, (q, qd, pL, u))
    H, C, G = matrices(p, q, qd)
    l = force_arm(p, q)
    tau = pL * l * p["A_p"] + contact(stops, q, qd)
    qdd = np.linalg.solve(H, tau - friction(p, qd, l) * l - C @ qd - G)
    pdot = p["K_sv"] * p["a0"] * u - p["b0"] * pL
    return qd, qdd, pdot
