"""Compiled programs kept across processes (``compile_kept``): a kept program is loaded instead
of traced and compiled, computes what a fresh compilation computes, and is kept only where its
description determines it; a damaged or foreign file is compiled again."""

import dataclasses
import os
import pickle
import subprocess
import sys
import uuid
import zlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ehaarm
from ehaarm import _compute
from ehaarm._compute import compile_kept, plain_description
from ehaarm._simulate import _run


class Gain(eqx.Module):  # a module of the tests' own, not of the package
    k: jax.Array
    label: str = eqx.field(static=True)


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setattr(_compute, "programs_folder", lambda: tmp_path / "programs")
    return tmp_path / "programs"


def _fn(plant, x):
    # an equinox module in and out (its static-field marker must survive the file)
    return dataclasses.replace(plant, delay=plant.delay), jnp.sin(x) * plant.arm.m1


def _foreign(plant, x):  # a function of this module's own, which is never kept
    return _fn(plant, x)


# _fn stands for one of the package's functions (only those are kept); each test's
# description is new (_new), so that no earlier source of this file is taken for it
_fn.__module__ = "ehaarm._tests"


ARGS = (ehaarm.Plant(), jnp.linspace(0.0, 1.0, 5))


def _new(text):
    """A description no earlier run of the suite has used: JAX's own cache (the suite's,
    which outlives it) cannot hold its program."""
    return f"{text} {uuid.uuid4()}"


def _files(folder):
    return sorted(folder.glob("*.bin"))


def test_a_kept_program_is_loaded_and_computes_the_same(folder):
    sin = _new("sin")
    first, traced, loaded = compile_kept(sin, _fn, ARGS)
    assert not loaded and traced > 0 and len(_files(folder)) == 1
    calls = []

    def counting(*a):  # _fn, as a second process would name it, counting its traces
        calls.append(1)
        return _fn(*a)

    for attr in ("__module__", "__qualname__", "__name__"):
        setattr(counting, attr, getattr(_fn, attr))
    second, traced2, loaded2 = compile_kept(sin, counting, ARGS)
    assert loaded2 and traced2 == 0.0 and calls == []  # nothing traced
    args = (ehaarm.Plant(), jnp.linspace(0.0, 1.0, 5))
    (p1, y1), (p2, y2) = first(*args), second(*args)
    np.testing.assert_array_equal(np.asarray(y1), np.asarray(y2))
    m1 = float(ehaarm.Plant().arm.m1)
    np.testing.assert_allclose(np.asarray(y1), np.sin(np.linspace(0, 1, 5)) * m1, rtol=1e-15)
    assert jax.tree_util.tree_structure(p1) == jax.tree_util.tree_structure(p2)


def test_another_description_or_source_is_another_program(folder, monkeypatch):
    a = _new("a")
    compile_kept(a, _fn, ARGS)
    compile_kept(_new("b"), _fn, ARGS)
    assert len(_files(folder)) == 2
    monkeypatch.setattr(_compute, "_source_digest", lambda: "edited")
    _, _, loaded = compile_kept(a, _fn, ARGS)
    assert not loaded and len(_files(folder)) == 3


def test_a_damaged_or_foreign_file_is_compiled_again(folder):
    x = _new("x")
    compile_kept(x, _fn, ARGS)
    (path,) = _files(folder)
    whole = path.read_bytes()
    path.write_bytes(whole[:1000])  # truncated
    compiled, _, loaded = compile_kept(x, _fn, ARGS)
    assert not loaded
    np.testing.assert_array_equal(np.asarray(compiled(*ARGS)[1]), np.asarray(_fn(*ARGS)[1]))
    key, executable, trees = pickle.loads(zlib.decompress(whole))
    path.write_bytes(zlib.compress(pickle.dumps(("another program", executable, trees))))
    _, _, loaded = compile_kept(x, _fn, ARGS)
    assert not loaded


def test_an_executable_read_from_jaxs_cache_is_not_kept(folder, tmp_path, monkeypatch):
    """Read back from JAX's persistent cache, an executable serialized again lacks its code;
    compile_kept keeps only its own compilations (here the second folder stays empty, and
    what it returns runs)."""
    y = _new("y")
    compile_kept(y, _fn, ARGS)
    assert len(_files(folder)) == 1
    other = tmp_path / "other"
    monkeypatch.setattr(_compute, "programs_folder", lambda: other)
    compiled, _, loaded = compile_kept(y, _fn, ARGS)  # JAX's cache answers
    assert not loaded and _files(other) == []
    np.testing.assert_array_equal(np.asarray(compiled(*ARGS)[1]), np.asarray(_fn(*ARGS)[1]))


def test_a_program_with_a_host_callback_is_not_kept(folder):
    def f(x):
        return jax.pure_callback(np.cos, jax.ShapeDtypeStruct(x.shape, x.dtype), x)

    f.__module__ = "ehaarm._tests"

    compiled, _, loaded = compile_kept(_new("cb"), f, (jnp.zeros(3),))
    assert not loaded and _files(folder) == []
    np.testing.assert_array_equal(np.asarray(compiled(jnp.zeros(3))), np.ones(3))


def test_no_description_is_not_kept(folder):
    compile_kept(None, _fn, ARGS)
    assert _files(folder) == []


def test_the_function_is_part_of_the_key_and_only_the_packages_are_kept(folder):
    """Two functions of one description are two programs; a function from outside the
    package (whose source the key does not hold) is not kept."""
    description = _new("shared")
    compile_kept(description, _foreign, ARGS)
    assert _files(folder) == []
    compile_kept(description, _fn, ARGS)
    assert len(_files(folder)) == 1

    def _cos(plant, x):
        return plant, jnp.cos(x)

    _cos.__module__ = "ehaarm._tests"
    compiled, _, loaded = compile_kept(description, _cos, ARGS)
    assert not loaded and len(_files(folder)) == 2
    np.testing.assert_array_equal(np.asarray(compiled(*ARGS)[1]), np.cos(np.asarray(ARGS[1])))


def test_plain_description_determines_the_program_or_is_none():
    plant = ehaarm.Plant()
    text = plain_description((plant, 0.5, None, "tsit5"))
    assert text is not None and "0.5" in text and "tsit5" in text
    assert plain_description((plant, 0.25, None, "tsit5")) != text  # a static value
    # arrays: their shapes, and their values only where asked (constants of the program)
    a, b = jnp.zeros(3), jnp.ones(3)
    assert plain_description(a) == plain_description(b)
    assert plain_description(a) != plain_description(jnp.zeros(4))
    assert plain_description(a, values=True) != plain_description(b, values=True)
    # a user's class, or a function among the static values: no description
    assert plain_description(Gain(jnp.ones(2), "mine")) is None
    assert plain_description((plant, np.sin)) is None
    assert plain_description((plant, lambda t: t)) is None


def test_a_scenario_run_loads_its_kept_program(folder, monkeypatch):
    """A second process's run, as a cleared cache of this process stands for it: loaded,
    nothing traced, and the same rollout to the bit (a source of its own: a program that
    JAX's cache does not hold)."""
    source = _new("source")
    monkeypatch.setattr(_compute, "_source_digest", lambda: source)
    sc = ehaarm.get_scenario("sim-pid")
    spec = ehaarm.RunSpec(scenario=sc, controller="pid", t1=0.1)
    _run._run_jit.clear()
    a = _run.run(spec)
    assert len(_files(folder)) == 1
    _run._run_jit.clear()
    b = _run.run(spec)
    assert b.trace_s == 0.0 and len(_files(folder)) == 1
    for x, y in zip(jax.tree_util.tree_leaves(a.rollout), jax.tree_util.tree_leaves(b.rollout)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_a_sweep_block_program_is_kept_and_loaded(folder, monkeypatch):
    """The sweep's block program (its controller and plant held as constants, so described by
    value): a second runner of the same settings loads it, traces nothing and gives the same
    metrics to the bit; another controller's gains are another program."""
    from ehaarm._studies._robustness import BatchRunner, SweepConfig, _runner, sample_factors

    source = _new("source")
    monkeypatch.setattr(_compute, "_source_digest", lambda: source)
    traced = []
    rollout = _runner.fast_rollout
    monkeypatch.setattr(
        _runner, "fast_rollout", lambda *a, **k: traced.append(1) or rollout(*a, **k)
    )
    cfg = SweepConfig(controllers=("pid",), samples=2, t1=0.3, block=2)
    fac = sample_factors(cfg.vary, 2, [1, 2])
    first = BatchRunner(cfg, "pid")(fac)
    assert traced and len(_files(folder)) == 1
    traced.clear()
    second = BatchRunner(cfg, "pid")(fac)
    assert traced == [] and len(_files(folder)) == 1
    for k in first:
        np.testing.assert_array_equal(first[k], second[k])
    other = SweepConfig(controllers=("pid",), samples=2, t1=0.3, block=2, gains={"kp": 200.0})
    BatchRunner(other, "pid").compile()
    assert traced and len(_files(folder)) == 2


def test_the_least_recently_used_programs_go_past_the_bound(folder, monkeypatch):
    """Past PROGRAMS_MAX_BYTES the least recently used kept programs are removed; loading one
    counts as a use."""
    a, b, c = _new("a"), _new("b"), _new("c")
    compile_kept(a, _fn, ARGS)
    (fa,) = _files(folder)
    size = fa.stat().st_size
    monkeypatch.setattr(_compute, "PROGRAMS_MAX_BYTES", int(2.5 * size))
    compile_kept(b, _fn, ARGS)
    (fb,) = set(_files(folder)) - {fa}
    os.utime(fa, (1.0, 1.0))
    os.utime(fb, (2.0, 2.0))
    assert compile_kept(a, _fn, ARGS)[2]  # loaded: a is now the most recently used
    compile_kept(c, _fn, ARGS)  # a third one: b, the least recently used, goes
    assert fa in _files(folder) and fb not in _files(folder) and len(_files(folder)) == 2


_TWO_DEVICES = """
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from ehaarm._compute import kept_jit
f = kept_jit(lambda x: jnp.sin(x) * 2.0)
d0, d1 = jax.devices()[:2]
x = np.linspace(0.0, 1.0, 4)
a = f(jax.device_put(x, d0))
b = f(jax.device_put(x, d1))  # another device: another program, not the first one's
assert a.sharding.device_set == {d0} and b.sharding.device_set == {d1}
np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
print("ok")
"""


def test_kept_jit_builds_a_program_per_device(tmp_path):
    """As jax.jit does: arrays committed to another device get a program of their own (the
    tuner deals its blocks to every local device)."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    env["EHAARM_JAX_CACHE"] = str(tmp_path / "cache")
    p = subprocess.run(
        [sys.executable, "-c", _TWO_DEVICES], env=env, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr[-2000:]


@dataclasses.dataclass(frozen=True)
class _Hidden:  # (stands for a dataclass of the package's, whose fields are plain)
    a: float
    b: float = dataclasses.field(default=0.0, repr=False)


_Hidden.__module__ = "ehaarm._tests"


def test_plain_description_writes_types_and_every_field():
    """A float32 and a float64 of the same printed value, under NumPy's legacy printing
    too, and a dataclass field that its repr leaves out, give different descriptions."""
    with np.printoptions(legacy="1.25"):
        assert plain_description(np.float32(2.5e-4)) != plain_description(2.5e-4)
        assert plain_description((np.float32(2.5e-4),)) != plain_description((2.5e-4,))
    assert plain_description(_Hidden(1.0, 2.0)) != plain_description(_Hidden(1.0, 3.0))
    assert plain_description(True) != plain_description(1)
    assert plain_description(-0.0) != plain_description(0.0)


def test_an_edit_after_the_import_keeps_and_loads_nothing(folder, monkeypatch):
    """A source file changed since the package was imported: the code this process runs is
    not the one on disk, so nothing is kept or loaded under the disk's digest."""
    a = _new("a")
    compile_kept(a, _fn, ARGS)
    assert len(_files(folder)) == 1
    monkeypatch.setattr(_compute, "_SOURCE_STAMP", ())
    _, _, loaded = compile_kept(a, _fn, ARGS)
    assert not loaded
    compile_kept(_new("b"), _fn, ARGS)
    assert len(_files(folder)) == 1
