"""One MJX physics step at full float32 matmul precision, for every MJX scene of the project.

On NVIDIA GPUs from Ampere on (the H100 included), JAX's default precision lets XLA run float32
matrix products in TF32 (10 mantissa bits). MJX's constraint solver is built from such products,
and MuJoCo Playground reports training failing on Ampere cards until they are done in full
float32 (google-deepmind/mujoco_playground#86). Our pushing runs on an H100 tipped boxes in up
to 3 % of training steps where CPU runs of the same scene (always full float32) tipped none in
51,000 random steps, so :func:`step` traces ``mjx.step`` under
``jax.default_matmul_precision("highest")`` (MJX's box-box collision asks for
``Precision.HIGH`` itself, which this leaves alone). Networks and the rest of a program keep
the default. TF32 is not shown to be the cause: rounding the same products' inputs to TF32's
10 mantissa bits on the CPU tipped no box either (51,000 steps). The pushing config's
``matmul_precision`` field ("default") brings XLA's choice back for the comparison on a GPU.
On the CPU the results are bit-identical (a pushed box's final position) and the friction
scene steps 6-10 % slower (``benchmarks/pushing_profile.py --variants default "matmul
default"``, benchmarks/RESULTS.md).
"""

from __future__ import annotations

import jax
from mujoco import mjx

PHYSICS_MATMUL_PRECISION = "highest"
PRECISIONS = ("highest", "default")  # "default": XLA's choice (TF32 on Ampere and later)


def step(model: mjx.Model, data: mjx.Data, *,
         precision: str = PHYSICS_MATMUL_PRECISION) -> mjx.Data:
    """``mjx.step(model, data)`` with its matrix products at ``precision`` (one of
    :data:`PRECISIONS`; the default, full float32, is what every scene uses)."""
    with jax.default_matmul_precision(precision):
        return mjx.step(model, data)
