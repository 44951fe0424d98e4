"""sin and cos, and the joints' stack, that XLA can vectorize on the CPU.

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


def stack_rows(*rows):
    """``jnp.stack(rows)`` along a new leading axis (a per-joint vector from the joints'
    expressions), written so that XLA's CPU backend vectorizes it on batch-last arrays.

    Per sample (0-d rows) it is ``jnp.stack``. With trailing batch axes (the sweep's
    batch-last loop, rows of shape (batch,)) a stack is a concatenation along the leading
    axis, and XLA's CPU fusion emitter compiled the fused loops around one (the arm's H, C
    and G, their products and the 2x2 solve) as scalar code that calls the rows'
    expressions out of line per element. A select on the row index instead, each element
    computing every row's expression and keeping its own, stays one vectorized loop; the
    values are the same. Measured with the sweep's batch runner (one pinned core,
    sim-uncertain, ck45 at 1/1200 s, float32), per sample and stage: PID 69 -> 20 ns in
    blocks of 128 and 59 -> 10.5 ns in blocks of 512, TBC 79 -> 70 and 56 -> 40-44 ns, ANNC
    (blocks of 256) 255-264 -> 229 ns.
    """
    rows = jnp.broadcast_arrays(*rows)
    if rows[0].ndim == 0:
        return jnp.stack(rows)
    index = jnp.arange(len(rows)).reshape((-1,) + (1,) * rows[0].ndim)
    out = rows[-1][None]
    for i in range(len(rows) - 2, -1, -1):
        out = jnp.where(index == i, rows[i][None], out)
    return out


def materialize(x):
    """``x``, computed once into memory on batch-last arrays.

    XLA's CPU backend fuses a cheap elementwise expression into every loop that reads it,
    also into a loop that reads each of its elements many times: the RBF features read
    each of the 8 normalised inputs once per node, and recomputed the inputs' arithmetic
    for each of the nodes. It expands optimization barriers before fusion, so they do not
    stop this. A conditional's operands are made in memory: ``x`` passes through one whose
    predicate is always true (its first entry equals itself, or does not: also for NaN),
    which XLA cannot prove, and whose other branch is never taken. Per sample (``x`` of one
    axis, or none) it is ``x``.
    """
    if x.ndim < 2:
        return x
    first = x.reshape(-1)[0]
    return jax.lax.cond(
        (first == first) | (first != first), lambda v: v, lambda v: jnp.full_like(v, jnp.nan), x
    )
