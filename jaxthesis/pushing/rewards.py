"""The reward functions of section 1.5 as named terms (MuJoCo Playground style).

Each task's ``terms`` function returns a dict of raw terms; the reward is
``sum(scales[k] * terms[k])`` with the scales from the task config. The dissertation's case
structure ("succeed, else collides, else pushes, else otherwise") becomes mutually exclusive
indicator terms, earlier cases taking precedence, so exactly one term is non-zero per step.

Reward variants (the four curves of figures 1.3 and 1.5):

- ``basic``: eq. (1.15) / (1.17); no physical cost.
- ``physics``: eq. (1.16) / (1.18); the pushing cost normalised by running bounds.
- ``physics-fixed-bound``: the same with the fixed bounds of eq. (1.22).
- ``robot-energy``: the robot's output energy (eq. 1.21) in place of the pushing cost,
  normalised by running bounds.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

REWARD_VARIANTS = ("basic", "physics", "physics-fixed-bound", "robot-energy")


def uses_cost(variant: str) -> bool:
    """Whether the variant weights a reward term with a normalised cost."""
    return variant != "basic"


def friction_terms(
    success: jax.Array, collides: jax.Array, pushes: jax.Array, step_cost: jax.Array
) -> dict[str, jax.Array]:
    """Terms of eq. (1.15) (``step_cost`` = 1) and eq. (1.16) (``step_cost`` = c(t)).

    Args:
        success, collides, pushes: [...] booleans of this step (collides: robot-wall
            contact; pushes: robot-box contact).
        step_cost: [...] the weight of the pushing term: 1 for the basic reward, c(t) in
            [0, 1] for the physics-aware ones.

    Returns:
        {success, collision, push, elapsed}: to be scaled by R, r_n, r_p, r_e.
    """
    s = success.astype(jnp.float32)
    col = (1 - s) * collides.astype(jnp.float32)
    push = (1 - s) * (1 - col) * pushes.astype(jnp.float32)
    elapsed = (1 - s) * (1 - col) * (1 - push)
    return {"success": s, "collision": col, "push": push * step_cost, "elapsed": elapsed}


def mass_terms(
    success: jax.Array, collides: jax.Array, episode_cost: jax.Array
) -> dict[str, jax.Array]:
    """Terms of eq. (1.17) (``episode_cost`` = 0) and eq. (1.18) (``episode_cost`` = c(tau)).

    Args:
        success, collides: [...] booleans of this step.
        episode_cost: [...] c(tau) in [0, 1] of the episode that succeeds now (0 for the
            basic reward).

    Returns:
        {success, collision}: to be scaled by R and r_n.
    """
    s = success.astype(jnp.float32)
    col = (1 - s) * collides.astype(jnp.float32)
    return {"success": s * (1 - episode_cost), "collision": col}


def total(terms: dict[str, jax.Array], scales: dict[str, float]) -> jax.Array:
    """sum_k scales[k] * terms[k]; every term must have a scale."""
    return sum(scales[k] * v for k, v in terms.items())


def scaled(terms: dict[str, jax.Array], scales: dict[str, float]) -> dict[str, jax.Array]:
    """The scaled terms, as logged in the env metrics (``reward/<name>``)."""
    return {f"reward/{k}": scales[k] * v for k, v in terms.items()}
