"""jaxthesis: the three studies of the dissertation in JAX (README.md)."""

import os
from importlib.metadata import version

# jaxlib 0.10's XLA:CPU deadlocks on a jitted scan carrying ~10 MB under its
# concurrency-optimised scheduler (benchmarks/HISTORY.md, "A deadlock and its flag"); XLA reads
# XLA_FLAGS when its backend starts. tests/control/test_cpu_scheduler.py.
CPU_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"

_flags = os.environ.get("XLA_FLAGS", "")
if version("jaxlib").startswith("0.10.") and CPU_SCHEDULER_FLAG.split("=")[0] not in _flags:
    os.environ["XLA_FLAGS"] = f"{_flags} {CPU_SCHEDULER_FLAG}".strip()
