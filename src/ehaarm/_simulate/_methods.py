"""The fast loop's fixed-step methods: explicit Runge-Kutta methods written as one stage per
iteration of its flat loop (:class:`AbstractStageMethod`), each an ``eqx.Module`` with its
rows of coefficients: :class:`ClassicalRK` (classical RK4, "rk4"), :class:`LowStorageRK`
(Carpenter & Kennedy's five-stage, fourth-order, low-storage method, "ck45") and
:class:`ChebyshevRK` (the second-order Runge-Kutta-Chebyshev methods, "rkcS", whose rows
:func:`rkc_rows` computes); :data:`METHODS` and :func:`stage_method` name them.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp

from .._errors import EhaarmError

# Fixed-step methods of the sweep, one row per stage s:
# (c_s, b_s, a_s, time of the state the stage produces), all in units of the step h.
# - rk4: classical RK4 written as k_s = f(t + c_s h, Y_s), sum += b_s k_s, and the next
#   stage state Y_{s+1} = y + a_s h k_s; after the last stage y + h sum is the new state.
# - ck45: Carpenter & Kennedy's RK4(3)5[2N] (NASA TM-109112, 1994), five stages in the
#   low-storage form dY = a_s dY + h k_s, Y = Y + b_s dY. Its stability interval on the
#   negative real axis is 4.66 (RK4: 2.79), so for the stiff friction and pressure modes it
#   allows a 1.67x larger step for 1.25x the evaluations per step.
_CK_A = (
    0.0,
    -567301805773 / 1357537059087,
    -2404267990393 / 2016746695238,
    -3550918686646 / 2091501179385,
    -1275806237668 / 842570457699,
)
_CK_B = (
    1432997174477 / 9575080441755,
    5161836677717 / 13612068292357,
    1720146321549 / 2090206949498,
    3134564353537 / 4481467310338,
    2277821191437 / 14882151754819,
)
_CK_C = (
    0.0,
    1432997174477 / 9575080441755,
    2526269341429 / 6820363962896,
    2006345519317 / 3224310063776,
    2802321613138 / 2924317926251,
)


def rkc_rows(stages: int, damping: float = 2 / 13) -> tuple[tuple[float, ...], ...]:
    """Stage rows of the second-order Runge-Kutta-Chebyshev method (Sommeijer, Shampine &
    Verwer 1998) with ``stages`` stages and damping eps.

    Row j (stage j = 0 .. s-1) is (c_j, cy, cp, cpp, ck, cf0, c_{j+1}): the stage evaluates
    k_j = f(t + c_j h, Y_j) and forms Y_{j+1} = cy y + cp Y_j + cpp Y_{j-1} + h (ck k_j +
    cf0 k_0); Y_s is the new state. Its stability interval on the negative real axis grows
    as about 0.65 s^2 (for eps = 2/13), against 4.66 for ck45's five stages."""
    s, w0 = stages, 1.0 + damping / stages**2
    t, dt, d2t = [1.0, w0], [0.0, 1.0], [0.0, 0.0]
    for j in range(2, s + 1):
        t.append(2 * w0 * t[j - 1] - t[j - 2])
        dt.append(2 * t[j - 1] + 2 * w0 * dt[j - 1] - dt[j - 2])
        d2t.append(4 * dt[j - 1] + 2 * w0 * d2t[j - 1] - d2t[j - 2])
    w1 = dt[s] / d2t[s]
    b = [d2t[j] / dt[j] ** 2 if j >= 2 else 0.0 for j in range(s + 1)]
    b[0] = b[1] = b[2]
    a = [1.0 - b[j] * t[j] for j in range(s + 1)]
    c = [w1 * d2t[j] / dt[j] if j >= 2 else 0.0 for j in range(s + 1)]
    c[1] = c[2] / dt[2]
    rows = [(0.0, 1.0, 0.0, 0.0, b[1] * w1, 0.0, c[1])]
    for j in range(2, s + 1):
        mu, nu = 2 * b[j] * w0 / b[j - 1], -b[j] / b[j - 2]
        mut = 2 * b[j] * w1 / b[j - 1]
        rows.append((c[j - 1], 1.0 - mu - nu, mu, nu, mut, -a[j - 1] * mut, c[j]))
    return tuple(rows)


class AbstractStageMethod(eqx.Module):
    """An explicit Runge-Kutta method written as one stage per iteration of the flat loop
    of :func:`fast_rollout`: stage s evaluates k_s = f(t + c_s h, Y_s) and updates the
    method's registers (the committed state y, the stage state Y_s, an accumulator, and
    k_0 for methods that reuse it). ``rows`` holds one row of coefficients per stage."""

    name: str = eqx.field(static=True)
    rows: tuple = eqx.field(static=True)
    # whether the accumulator is zeroed at the end of each step
    resets: bool = eqx.field(static=True, default=False)

    @property
    def stages(self) -> int:
        """The number of stages per step (one row each)."""
        return len(self.rows)

    def times(self, coef_s):
        """(c_s, the time of the stage state the stage produces), in units of h."""
        return coef_s[0], coef_s[-1]

    def init_k0(self, y0):
        """The register for k_0 (None: the method does not keep it)."""
        return None

    @abc.abstractmethod
    def stage(self, s, coef_s, last, h, y, ys, acc, f0, k):
        """One stage: returns (y_new: the step's result after the last stage, Y_{s+1},
        the accumulator, k_0)."""


class ClassicalRK(AbstractStageMethod):
    """Rows (c_s, b_s, a_s, t_next): sum += b_s k_s, Y_{s+1} = y + a_s h k_s (each stage
    state from the previous stage only); after the last stage y + h sum is the new state.
    Classical RK4 has this form."""

    resets: bool = eqx.field(static=True, default=True)

    def stage(self, s, coef_s, last, h, y, ys, acc, f0, k):
        _, b_s, a_s, _ = coef_s
        acc = _axpy(b_s, k, acc)
        y_new = jax.tree_util.tree_map(lambda a, b: jnp.where(last, a + h * b, a), y, acc)
        return y_new, _axpy(a_s * h, k, y_new), acc, f0


class LowStorageRK(AbstractStageMethod):
    """Williamson's 2N form, rows (c_s, b_s, a_s, t_next): dY = a_s dY + h k_s,
    Y = Y + b_s dY; a_0 = 0 restarts dY at every step (Carpenter & Kennedy's ck45)."""

    def stage(self, s, coef_s, last, h, y, ys, acc, f0, k):
        _, b_s, a_s, _ = coef_s
        acc = jax.tree_util.tree_map(lambda d, kk: a_s * d + h * kk, acc, k)
        ys = _axpy(b_s, acc, ys)
        return ys, ys, acc, f0


class ChebyshevRK(AbstractStageMethod):
    """Second-order Runge-Kutta-Chebyshev (:func:`rkc_rows`): rows (c_j, cy, cp, cpp, ck,
    cf0, c_{j+1}); Y_{j+1} = cy y + cp Y_j + cpp Y_{j-1} + h (ck k_j + cf0 k_0). The
    accumulator holds Y_{j-1}."""

    def init_k0(self, y0):
        """A zero register for k_0 = f(y_n), which the stages of RKC use."""
        return jax.tree_util.tree_map(jnp.zeros_like, y0)

    def stage(self, s, coef_s, last, h, y, ys, acc, f0, k):
        f0 = jax.tree_util.tree_map(lambda a, b: jnp.where(s == 0, b, a), f0, k)
        cy, cp, cpp, ck, cf0 = (coef_s[i] for i in range(1, 6))
        y_new = jax.tree_util.tree_map(
            lambda y0, yj, yp, kj, k0: cy * y0 + cp * yj + cpp * yp + h * (ck * kj + cf0 * k0),
            y,
            ys,
            acc,
            k,
            f0,
        )
        return y_new, y_new, ys, f0


_ROWS = {
    "rk4": (
        (0.0, 1 / 6, 0.5, 0.5),
        (0.5, 1 / 3, 0.5, 0.5),
        (0.5, 1 / 3, 1.0, 1.0),
        (1.0, 1 / 6, 0.0, 1.0),
    ),
    "ck45": tuple((_CK_C[i], _CK_B[i], _CK_A[i], (_CK_C + (1.0,))[i + 1]) for i in range(5)),
}
METHODS = {
    "rk4": ClassicalRK("rk4", _ROWS["rk4"]),
    "ck45": LowStorageRK("ck45", _ROWS["ck45"]),
}
"""The fixed-step methods by name: "rk4" (classical fourth-order Runge-Kutta) and "ck45"
(Carpenter & Kennedy's five-stage, fourth-order low-storage method); :func:`stage_method` also
takes "rkcS", the S-stage Runge-Kutta-Chebyshev method."""


def stage_method(method: str) -> AbstractStageMethod:
    """The method named ``method``: one of :data:`METHODS` or "rkcS" (S = 2..64 stages)."""
    if method in METHODS:
        return METHODS[method]
    if method.startswith("rkc") and method[3:].isdigit() and 2 <= int(method[3:]) <= 64:
        return ChebyshevRK(method, rkc_rows(int(method[3:])))
    raise EhaarmError(
        f"method must be one of {', '.join(METHODS)} or rkcS (S = 2..64 stages), got {method!r}"
    )


def _axpy(a, x, y):
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)
