"""sin and cos that XLA can vectorize on the CPU.

XLA's CPU backend lowers ``jnp.sin`` and ``jnp.cos`` to scalar calls into the C library
(``sinf``, ``cosf``, ``sincosf``), one call per element, while it inlines vectorized
polynomials for ``exp``, ``log`` and ``tanh``. The arm's dynamics take about ten sines and
cosines per vector-field evaluation (force arms, H, C, G; plant and nominal model), and
those calls were most of the cost of a batched evaluation.

:func:`sincos` is the classical float32 algorithm, written in array operations: reduce
x = k pi/2 + r with |r| <= pi/4 in three parts (Cody-Waite), evaluate the minimax
polynomials of Cephes' ``sinf``/``cosf`` on r, and pick the quadrant from k mod 4. For
|x| < 1e4 its error is within 2 ulp of float32 (a test compares it with NumPy's float64 sin
and cos). Float64 arrays keep ``jnp.sin``/``jnp.cos``: the adaptive solvers and the
accuracy references run in float64 and keep the library's full precision.

The derivative is defined as the exact one, d sin = cos dx and d cos = -sin dx, evaluated
by the same polynomials, so forward-mode derivatives (alpha1dot, alpha2dot) are as accurate
as the values.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# pi/2 split into three float32 parts whose products with small integers are exact
# (Cephes' DP1, DP2, DP3, doubled).
_PIO2_1 = 1.5703125
_PIO2_2 = 4.837512969970703125e-4
_PIO2_3 = 7.54978995489188216e-8
_TWO_OVER_PI = 0.636619772367581343
# Cephes sinf / cosf minimax coefficients on [-pi/4, pi/4].
_S = (-1.6666654611e-1, 8.3321608736e-3, -1.9515295891e-4)
_C = (4.166664568298827e-2, -1.388731625493765e-3, 2.443315711809948e-5)


def _sincos_poly(x):
    k = jnp.round(x * _TWO_OVER_PI)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    r2 = r * r
    s = r + r * r2 * (_S[0] + r2 * (_S[1] + r2 * _S[2]))
    c = 1.0 - 0.5 * r2 + r2 * r2 * (_C[0] + r2 * (_C[1] + r2 * _C[2]))
    # quadrant n = k mod 4: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s)
    n = jnp.bitwise_and(k.astype(jnp.int32), 3)
    swap = jnp.bitwise_and(n, 1) == 1
    sin = jnp.where(swap, c, s)
    cos = jnp.where(swap, s, c)
    sin = jnp.where(n >= 2, -sin, sin)
    cos = jnp.where((n == 1) | (n == 2), -cos, cos)
    return sin, cos


@jax.custom_jvp
def sincos(x):
    """(sin x, cos x), vectorizable for float32; ``jnp.sin``/``jnp.cos`` otherwise."""
    x = jnp.asarray(x)
    if x.dtype == jnp.float32:
        return _sincos_poly(x)
    return jnp.sin(x), jnp.cos(x)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)


def sin(x):
    return sincos(x)[0]


def cos(x):
    return sincos(x)[1]
