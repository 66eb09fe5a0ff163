"""Shared pytest setup.

Session-wide JAX persistent compilation cache, so repeated test runs (and the several
test modules that compile the same MJX functions) do not pay XLA compile time twice.
The cache lives in ``$NEUROEVO_JAX_CACHE`` if set, else ``<repo>/.jax_cache``
(git-ignored). Others may append fixtures below.
"""
import os
from pathlib import Path

# XLA's CPU code generation at optimisation level 0 (LLVM -O0), for this process and the
# subprocesses the tests start (they inherit os.environ): most of the suite's time on a
# fresh clone is XLA compiling small test programs, which -O0 compiles 1.3-2.3x faster,
# and they run on batches too small for optimised code to pay (benchmarks/RESULTS.md, "Test
# suite time"). The numbers each test compares come from the same flags on both sides;
# set XLA_FLAGS yourself (with any xla_backend_optimization_level) to override.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_backend_optimization_level=0").strip()

import jax  # noqa: E402  (after XLA_FLAGS: read when the first backend starts)
import pytest


@pytest.fixture(scope="session", autouse=True)
def jax_compilation_cache():
    """Enable JAX's persistent compilation cache for the whole test session."""
    path = os.environ.get("NEUROEVO_JAX_CACHE",
                          str(Path(__file__).resolve().parents[1] / ".jax_cache"))
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    yield path


@pytest.fixture(scope="session")
def cache_env(jax_compilation_cache):
    """os.environ plus the session's persistent compilation cache, for a subprocess that
    runs programs this session compiles too (so a fresh clone compiles them once)."""
    return dict(os.environ, JAX_COMPILATION_CACHE_DIR=jax_compilation_cache,
                JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5",
                JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
