"""jaxthesis: the three studies of the dissertation in JAX (README.md)."""

import os
from importlib.metadata import version

# jaxlib 0.10's XLA:CPU deadlocks running a jitted scan whose carried state passes about 10 MB
# (an MJX rollout of 840 Cheetah or 512 Ant envs on 2 cores: every thread waits, none
# computes) under its concurrency-optimised scheduler; the default scheduler runs it. XLA
# reads XLA_FLAGS when the first computation starts its backend, so this holds for any
# program that imports jaxthesis before computing. jaxlib 0.11.2 runs the same rollout on 2
# cores with the scheduler on or off (benchmarks/RESULTS.md), so only 0.10 gets the flag.
# tests/control/test_cpu_scheduler.py.
CPU_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"

_flags = os.environ.get("XLA_FLAGS", "")
if version("jaxlib").startswith("0.10.") and CPU_SCHEDULER_FLAG.split("=")[0] not in _flags:
    os.environ["XLA_FLAGS"] = f"{_flags} {CPU_SCHEDULER_FLAG}".strip()
