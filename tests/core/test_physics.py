"""Every MJX scene steps with full float32 matrix products (``jaxthesis.core.physics``).

Traced, not run: each env's ``step`` is turned into a jaxpr and no ``dot_general`` in it,
nested scans and loops included, may be left at the default precision (``None``), which runs
in TF32 on an H100. Most carry ``Precision.HIGHEST``; MJX's box-box collision asks for
``Precision.HIGH`` itself (``collision_convex.py``), which the context cannot override.
"""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest
from jax import lax


def _equations(jaxpr):
    for eqn in jaxpr.eqns:
        yield eqn
        for value in eqn.params.values():
            for sub in value if isinstance(value, (tuple, list)) else (value,):
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    yield from _equations(inner)


def _dot_precisions(fn, *args):
    jaxpr = jax.make_jaxpr(fn)(*args).jaxpr
    return [e.params["precision"] for e in _equations(jaxpr) if e.primitive.name == "dot_general"]


def _assert_no_default_precision(precisions):
    assert len(precisions) > 10  # the solver's products are there to check
    highest = (lax.Precision.HIGHEST, lax.Precision.HIGHEST)
    assert None not in precisions
    assert sum(p == highest for p in precisions) > len(precisions) // 2
    explicit = {highest, (lax.Precision.HIGH, lax.Precision.HIGH)}
    assert set(precisions) <= explicit, sorted({str(p) for p in precisions})


def test_pushing_step_runs_its_physics_at_highest_precision():
    from jaxthesis.pushing import registry

    env = registry.make_env("friction")
    state = env.reset(jax.random.PRNGKey(0))
    _assert_no_default_precision(_dot_precisions(env.step, state, jnp.asarray(0)))


def test_pushing_step_traces_without_warnings():
    """MJX's box-box collision casts float64's max to float32 while tracing; the step hides
    that one warning, and no other appears."""
    import warnings

    from jaxthesis.pushing import registry

    env = registry.make_env("friction")
    state = env.reset(jax.random.PRNGKey(0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jax.make_jaxpr(env.step)(state, jnp.asarray(0))


@pytest.mark.parametrize("suite", ["maze2d", "cheetah-velocity"])
def test_control_steps_run_their_physics_at_highest_precision(suite):
    from jaxthesis.control.registry import make_env, task_suite

    env = make_env(suite)
    params = jnp.asarray(task_suite(suite).params[0])
    state = env.reset(jax.random.PRNGKey(0), params=params)
    _assert_no_default_precision(_dot_precisions(env.step, state, jnp.zeros(env.action_size)))


def test_pushing_precision_field_reaches_the_step_and_rejects_unknown_values():
    from jaxthesis.core.config import ConfigError
    from jaxthesis.pushing import registry

    env = registry.make_env("friction", matmul_precision="default")
    state = env.reset(jax.random.PRNGKey(0))
    precisions = _dot_precisions(env.step, state, jnp.asarray(0))
    assert (lax.Precision.DEFAULT, lax.Precision.DEFAULT) in precisions
    with pytest.raises(ConfigError, match="matmul_precision"):
        registry.make_env("friction", matmul_precision="tf32")


def test_importing_the_scenes_prints_nothing():
    # MJX prints a notice on import when NVIDIA Warp, its unused second backend, is missing
    code = "import jaxthesis.pushing.env, jaxthesis.control.ant, jaxthesis.control.maze2d"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "JAX_PLATFORMS": "cpu"}, check=True)
    assert out.stdout == ""
