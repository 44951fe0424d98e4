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
from ehaarm import get_scenario

BATCH = 1024
REPEAT = 200


def to_f32(tree):
    def cast(a):
        if eqx.is_array(a) and jnp.issubdtype(a.dtype, jnp.floating):
            return a.astype(jnp.float32)
        return a

    return jax.tree_util.tree_map(cast, tree)


def per_sample_ns(fn, args):
    jax.block_until_ready(fn(*args))
    t0 = time.perf_counter()
    for _ in range(REPEAT):
        out = fn(*args)
    jax.block_until_ready(out)
    return (time.perf_counter() - t0) / REPEAT / BATCH * 1e9


def profile(name, ctrl, plant, dem):
    rng = np.random.default_rng(0)
    q = jnp.asarray(np.asarray(dem(0.5))[None] + rng.normal(0, 0.02, (BATCH, 2)), jnp.float32)
    qd = jnp.asarray(rng.normal(0, 0.5, (BATCH, 2)), jnp.float32)
    p = jnp.asarray(rng.normal(0, 1, (BATCH, 2)), jnp.float32)  # MPa
    c = jax.vmap(lambda a, b: ctrl.init_state(0.0, a, b, None))(q, qd)
    t = jnp.float32(0.5)
    args = (plant, ctrl, dem, jnp.float32(20.0))
    fns = {
        "closed-loop rhs": (
            jax.vmap(lambda a, b, m, s: ea.closed_loop_rhs(t, (a, b, m, s), args)),
            (q, qd, p, c),
        ),
        "control law": (
            jax.vmap(lambda a, b, m, s: ctrl(t, a, b, m * 1e6, s, dem).u),
            (q, qd, p, c),
        ),
        "alpha2 (primal)": (jax.vmap(lambda a, b, s: ctrl.alpha2(t, a, b, s, dem)[0]), (q, qd, c)),
        "alpha1 + rate": (jax.vmap(lambda a, b: ctrl.alpha1_and_rate(t, a, b, dem)[1]), (q, qd)),
        "plant vector field": (
            jax.vmap(
                lambda a, b, m: ea.vector_field(plant, a, b, m * 1e6, jnp.ones(2, jnp.float32))[1]
            ),
            (q, qd, p),
        ),
    }
    for label, (fn, fargs) in fns.items():
        print(f"{name:5s} {label:20s} {per_sample_ns(jax.jit(fn), fargs):8.1f} ns/sample")


def main():
    sc = get_scenario("sim-uncertain")
    plant, dem = to_f32(sc.plant()), to_f32(sc.demand())
    for name, ctrl in (("tbc", ea.tbc()), ("annc", ea.annc())):
        profile(name, to_f32(ctrl), plant, dem)


if __name__ == "__main__":
    main()
