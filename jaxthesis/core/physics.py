"""One MJX physics step at full float32 matmul precision, for every MJX scene of the project.

TF32 products broke MJX's solver (google-deepmind/mujoco_playground#86; our H100 runs tipped
boxes: docs/chapter1.md), so :func:`step` traces under ``"highest"``. It also silences NumPy's
cast overflow (MJX's no-contact distance), and ``mjx`` imports here without its warp notice.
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
