"""Shared pytest setup.

Session-wide JAX persistent compilation cache, so repeated test runs (and the several
test modules that compile the same MJX functions) do not pay XLA compile time twice.
The cache lives in ``$NEUROEVO_JAX_CACHE`` if set, else ``<repo>/.jax_cache``
(git-ignored). Others may append fixtures below.
"""
import os
from pathlib import Path

import jax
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
