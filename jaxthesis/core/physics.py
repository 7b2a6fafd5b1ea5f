"""One MJX physics step at full float32 matmul precision, for every MJX scene of the project.

On NVIDIA GPUs from Ampere on (the H100 included), JAX's default precision lets XLA run float32
matrix products in TF32 (10 mantissa bits). MJX's constraint solver is built from such products,
and MuJoCo Playground reports training failing on Ampere cards until they are done in full
float32 (google-deepmind/mujoco_playground#86). Our pushing runs on an H100 tipped boxes in up
to 3 % of training steps where CPU runs of the same scene (always full float32) tipped none, so
:func:`step` traces ``mjx.step`` under ``jax.default_matmul_precision("highest")`` (MJX's
box-box collision asks for ``Precision.HIGH`` itself, which this leaves alone). Networks and
the rest of a program keep the default. On the H100 it helps but is not the whole cause:
random pushes tip 20 of 2,048 boxes at full precision against 50 at the default (none of 512
on the CPU), and emulating TF32 on the CPU, in the default-precision products or in the
box-box ``Precision.HIGH`` ones, tipped none (benchmarks/RESULTS.md). The rest was the solver's
line search: with 8 line-search iterations instead of 4 (the pushing scenes' default since)
none of 2,048 tips on an H200 (``jaxthesis.pushing.scene``). The pushing config's
``matmul_precision`` field ("default") brings XLA's choice back for the comparison. Full
precision costs 4 % of the friction scene's stepping on an H100 and 6-10 % on the CPU, where
the results are bit-identical.

MJX's box-box collision writes ``jp.finfo(float).max``, a float64, into a float32 array, which
NumPy reports while tracing as "overflow encountered in cast" (it becomes float32's inf, the
"no contact" distance it stands for); :func:`step` silences that one warning while it traces.

MJX also prints "Failed to import warp" on import when NVIDIA Warp (its optional second
backend, which the project does not use) is missing; this module imports it without that notice,
and every module of the project takes ``mjx`` from here.
"""

from __future__ import annotations

import contextlib
import io
import warnings

import jax

with contextlib.redirect_stdout(io.StringIO()):  # only mujoco.mjx.warp's missing-Warp notice
    from mujoco import mjx

PHYSICS_MATMUL_PRECISION = "highest"
PRECISIONS = ("highest", "default")  # "default": XLA's choice (TF32 on Ampere and later)


def step(model: mjx.Model, data: mjx.Data, *,
         precision: str = PHYSICS_MATMUL_PRECISION) -> mjx.Data:
    """``mjx.step(model, data)`` with its matrix products at ``precision`` (one of
    :data:`PRECISIONS`; the default, full float32, is what every scene uses)."""
    with jax.default_matmul_precision(precision), warnings.catch_warnings():
        warnings.filterwarnings("ignore", "overflow encountered in cast", RuntimeWarning)
        return mjx.step(model, data)
