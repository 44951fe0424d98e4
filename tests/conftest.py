"""Test configuration: 64-bit floats, strict rank promotion, Agg plots, a compilation cache."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# as the command sets it (src/ehaarm_cli.py): equinox's checks as values, not host callbacks,
# so that the adaptive path's programs are cached too
os.environ.setdefault("EQX_ON_ERROR", "nan")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# The compilation cache lives outside the checkout, so that a fresh clone on the same machine
# starts warm, and keeps every program (no minimum compile time): the suite's programs are small
# and many. The commands the tests run, in this process or in subprocesses, share it.
_cache = os.environ.get("EHAARM_TEST_JAX_CACHE") or os.path.join(
    os.path.expanduser("~"), ".cache", "ehaarm", "jax-tests"
)
os.environ["EHAARM_JAX_CACHE"] = _cache
jax.config.update("jax_compilation_cache_dir", _cache)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)

# Shapes in signatures (jaxtyping) are checked at run time in the tests (at trace time inside
# jit): the hook must be installed before anything imports ehaarm.
from jaxtyping import install_import_hook  # noqa: E402

install_import_hook("ehaarm", "beartype.beartype")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def suite_cache() -> str:
    """The suite's compilation cache, for the commands that tests run in subprocesses: with
    it they load the programs that other tests (or an earlier suite run) built."""
    return _cache
