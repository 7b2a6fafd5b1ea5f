"""Under the test suite, notebooks (run by nbmake in kernels that inherit this environment)
shrink to a tiny size and keep their compiled programs in the suite's persistent compilation
cache (``JAX_COMPILATION_CACHE_DIR``, else tests/conftest.py's default)."""

import os

os.environ["JAXTHESIS_NOTEBOOK_TINY"] = "1"
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", "/tmp/jaxthesis-jax-cache")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
