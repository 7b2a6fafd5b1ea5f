"""One MJX physics step at full float32 matmul precision, for every MJX scene of the project.

On Ampere and later GPUs, JAX's default precision runs float32 products in TF32, and MJX's
solver is built from them: MuJoCo Playground's training failed until they were full float32
(google-deepmind/mujoco_playground#86), and our H100 pushing runs tipped boxes that CPU runs did
not (docs/chapter1.md, "Departures"). So :func:`step` traces ``mjx.step`` under
``jax.default_matmul_precision("highest")``; networks keep the default, and the pushing config's
``matmul_precision="default"`` brings XLA's choice back.

:func:`step` also silences NumPy's "overflow encountered in cast" while it traces (MJX's box-box
collision writes float64's max, its "no contact" distance, into float32), and this module
imports ``mjx`` without its "Failed to import warp" notice: every module takes ``mjx`` from here.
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
