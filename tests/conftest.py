"""Test-wide settings: CPU only, and a persistent compilation cache outside the clone."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir",
                  os.environ.get("JAX_COMPILATION_CACHE_DIR", "/tmp/jaxthesis-jax-cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
