"""Cost of one closed-loop vector-field evaluation per sample (float32, batch 1024, vmapped),
split into the plant, the virtual controls and the whole law: what bounds the sweep speed.

    python scripts/profile_rhs.py
"""

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import ehaarm as ea
from ehaarm._scenarios import get_scenario

sc = get_scenario("sim-uncertain")
dem = sc.demand()
plant = sc.plant()
B = 1024
f32 = lambda t: jax.tree_util.tree_map(
    lambda a: (
        a.astype(jnp.float32) if eqx.is_array(a) and jnp.issubdtype(a.dtype, jnp.floating) else a
    ),
    t,
)
for name, ctrl in (("tbc", ea.tbc()), ("annc", ea.annc())):
    ctrl, dem32, plant32 = f32(ctrl), f32(dem), f32(plant)
    rng = np.random.default_rng(0)
    q = jnp.asarray(np.asarray(dem32(0.5))[None] + rng.normal(0, 0.02, (B, 2)), jnp.float32)
    qd = jnp.asarray(rng.normal(0, 0.5, (B, 2)), jnp.float32)
    p = jnp.asarray(rng.normal(0, 1, (B, 2)), jnp.float32)
    c = jax.vmap(lambda q, qd: ctrl.init_state(0.0, q, qd, None))(q, qd)
    t = jnp.float32(0.5)
    rhs = jax.jit(
        jax.vmap(
            lambda q, qd, p, c: ea.closed_loop_rhs(
                t, (q, qd, p, c), (plant32, ctrl, dem32, jnp.float32(20.0))
            )
        )
    )
    law = jax.jit(jax.vmap(lambda q, qd, p, c: ctrl(t, q, qd, p * 1e6, c, dem32).u))
    a2 = jax.jit(jax.vmap(lambda q, qd, c: ctrl.alpha2(t, q, qd, c, dem32)[0]))
    a1 = jax.jit(jax.vmap(lambda q, qd: ctrl.alpha1_and_rate(t, q, qd, dem32)[1]))
    vf = jax.jit(
        jax.vmap(
            lambda q, qd, p: ea.vector_field(plant32, q, qd, p * 1e6, jnp.ones(2, jnp.float32))[1]
        )
    )
    for lab, fn, args in (
        ("rhs", rhs, (q, qd, p, c)),
        ("law", law, (q, qd, p, c)),
        ("alpha2", a2, (q, qd, c)),
        ("alpha1+rate", a1, (q, qd)),
        ("plant vf", vf, (q, qd, p)),
    ):
        jax.block_until_ready(fn(*args))
        t0 = time.perf_counter()
        n = 200
        for _ in range(n):
            out = fn(*args)
        jax.block_until_ready(out)
        print(name, lab, f"{(time.perf_counter() - t0) / n * 1e6 / B * 1e3:.1f} ns/sample")
