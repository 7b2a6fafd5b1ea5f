"""The reward functions of section 1.5 as named terms (MuJoCo Playground style).

Terms are exclusive indicators in the dissertation's order ("succeed, else collides, else
pushes, else otherwise"); reward ``sum(scales[k] * terms[k])``. Variant weights (figures 1.3,
1.5) of r_p (friction) / of R (1 - c(tau)) (mass): basic 1 / 0 (eqs. 1.15, 1.17); physics running
bounds (1.10-1.14); physics-fixed-bound E / E_max (1.22); robot-energy the robot's energy (1.21).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

REWARD_VARIANTS = ("basic", "physics", "physics-fixed-bound", "robot-energy")


def uses_cost(variant: str) -> bool:
    """Whether the variant weights a reward term with a normalised cost."""
    return variant != "basic"


def friction_terms(success: jax.Array, collides: jax.Array, pushes: jax.Array,
                   step_cost: jax.Array) -> dict[str, jax.Array]:
    """{success, collision, push, elapsed} (scaled by R, r_n, r_p, r_e) of eq. (1.15)
    (``step_cost`` 1) or (1.16) (c(t)), from [...] booleans (collides: robot-wall contact;
    pushes: robot-box contact)."""
    s = success.astype(jnp.float32)
    col = (1 - s) * collides.astype(jnp.float32)
    push = (1 - s) * (1 - col) * pushes.astype(jnp.float32)
    elapsed = (1 - s) * (1 - col) * (1 - push)
    return {"success": s, "collision": col, "push": push * step_cost, "elapsed": elapsed}


def mass_terms(success: jax.Array, collides: jax.Array,
               episode_cost: jax.Array) -> dict[str, jax.Array]:
    """{success, collision} (scaled by R, r_n) of eq. (1.17) (``episode_cost`` 0) or (1.18)
    (c(tau) of the episode that succeeds now), from [...] booleans."""
    s = success.astype(jnp.float32)
    col = (1 - s) * collides.astype(jnp.float32)
    return {"success": s * (1 - episode_cost), "collision": col}


def total(terms: dict[str, jax.Array], scales: dict[str, float]) -> jax.Array:
    """sum_k scales[k] * terms[k]; every term must have a scale."""
    return sum(scales[k] * v for k, v in terms.items())


def scaled(terms: dict[str, jax.Array], scales: dict[str, float]) -> dict[str, jax.Array]:
    """The scaled terms, as logged in the env metrics (``reward/<name>``)."""
    return {f"reward/{k}": scales[k] * v for k, v in terms.items()}
