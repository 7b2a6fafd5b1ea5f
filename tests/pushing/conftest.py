"""Shared settings of the pushing tests: a persistent compilation cache (MJX compiles take
15-45 s per function on the 2-core CPU) and MJX's own harmless float32 overflow warning."""

import jax
import pytest

jax.config.update("jax_compilation_cache_dir", "/tmp/jax_cache")
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1)


def pytest_collection_modifyitems(items):
    # mjx box_box casts float64 max to float32 (collision_convex.py): not ours, not a bug here
    for item in items:
        item.add_marker(pytest.mark.filterwarnings("ignore:overflow encountered in cast"))
