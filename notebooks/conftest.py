"""Under the test suite, notebooks (run by nbmake in kernels that inherit this environment)
shrink to a tiny size."""

import os

os.environ["JAXTHESIS_NOTEBOOK_TINY"] = "1"
os.environ.setdefault("JAX_PLATFORMS", "cpu")
