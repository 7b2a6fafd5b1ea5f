"""Generalised advantage estimation with separate termination and truncation (table A.5).

    delta_t = r_t + gamma * (1 - terminated_t) * V_next_t - V_t
    A_t     = delta_t + gamma * lambda * (1 - terminated_t) * (1 - truncated_t) * A_{t+1}
    G_t     = A_t + V_t

V_next_t is ``values[t + 1]``, ``bootstrap_value`` after the rollout's last step, and
``truncation_value[t]`` = V(s_final) where step t hit the time limit (the env has already reset;
a truncated episode is not terminal). Terminated wins over truncated.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class _StepInputs:
    """One time step of the reverse scan, each [B]."""

    reward: jax.Array
    value: jax.Array
    next_value: jax.Array
    terminated: jax.Array
    truncated: jax.Array


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    bootstrap_value: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    truncation_value: jax.Array,
    *,
    gamma: float | jax.Array = 0.99,
    lam: float | jax.Array = 0.98,
) -> tuple[jax.Array, jax.Array]:
    """GAE advantages and lambda-return value targets, as a reverse ``lax.scan`` over time.

    Args:
        rewards, values: [T, B] r_t and V(s_t).
        bootstrap_value: [B] V(s_T), after the last step.
        terminated, truncated: [T, B] 1.0 where step t ended the episode (terminal / time limit).
        truncation_value: [T, B] V(final observation of step t), read only where ``truncated``.
        gamma, lam: table A.5's 0.99 and 0.98.

    Returns:
        (advantages [T, B], value_targets [T, B]).
    """
    terminated = terminated.astype(values.dtype)
    truncated = truncated.astype(values.dtype) * (1.0 - terminated)
    following = jnp.concatenate([values[1:], bootstrap_value[None]], axis=0)  # [T, B] V(s_{t+1})
    next_value = jnp.where(truncated > 0, truncation_value, following)
    inputs = _StepInputs(reward=rewards, value=values, next_value=next_value,
                         terminated=terminated, truncated=truncated)

    def backward(next_advantage: jax.Array, x: _StepInputs) -> tuple[jax.Array, jax.Array]:
        delta = x.reward + gamma * (1.0 - x.terminated) * x.next_value - x.value
        # The trace stops at any episode end: A_{t+1} belongs to the next episode.
        advantage = delta + gamma * lam * (1.0 - x.terminated) * (1.0 - x.truncated) * (
            next_advantage)
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(bootstrap_value), inputs,
                                 reverse=True)
    return advantages, advantages + values
