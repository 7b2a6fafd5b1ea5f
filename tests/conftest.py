"""Test-wide settings: CPU only, and a persistent compilation cache outside the clone."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_compilation_cache_dir",
                  os.environ.get("JAX_COMPILATION_CACHE_DIR", "/tmp/jaxthesis-jax-cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


@pytest.fixture(scope="session")
def fresh_lowering():
    """Call it before a run whose compiled programs another test, module or subprocess shares
    through the persistent cache.

    How jax lowers a program depends on what the process traced before: its trace caches hand
    later programs shared sub-functions (``_where``, ``remainder``), so the same tiny run,
    lowered after other work, is a different module text and misses the cache entry of the
    same run lowered first in a process (a 30-50 s MJX compile each time, cold).
    ``jax.clear_caches()`` empties those caches: the next run lowers as in a fresh process.
    """
    return jax.clear_caches
