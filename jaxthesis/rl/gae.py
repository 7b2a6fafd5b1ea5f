"""Generalised advantage estimation with separate termination and truncation (table A.5).

For a rollout of T steps from B environments, step t starts in s_t (value V_t), takes a_t,
receives r_t and lands in s_{t+1}. With the defaults of table A.5 (gamma = 0.99, lambda = 0.98):

    delta_t = r_t + gamma * (1 - terminated_t) * V_next_t - V_t
    A_t     = delta_t + gamma * lambda * (1 - terminated_t) * (1 - truncated_t) * A_{t+1}
    G_t     = A_t + V_t                                   (the value target, RLlib's)

where V_next_t is

- ``values[t + 1]`` inside an episode, and ``bootstrap_value`` after the rollout's last step
  (the rollout was cut, not the episode: RLlib bootstraps its fragment ends the same way);
- ``truncation_value[t]`` = V(s_final) when step t hit the time limit (``truncated_t``): the
  env has already reset, so ``values[t + 1]`` belongs to the *next* episode, and the true final
  observation's value stands in for it. A truncated episode is not a terminal state (issue 3:
  "an episode cut off at 400 steps bootstraps its value");
- irrelevant when step t terminated the episode: the terminal state's value is 0.

A step flagged both terminated and truncated counts as terminated (the wrapper never emits
that: it sets ``truncation`` only on steps that did not terminate).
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
        rewards: [T, B] r_t.
        values: [T, B] V(s_t) from the rollout's value network.
        bootstrap_value: [B] V(s_T), the value of the observation after the last step.
        terminated: [T, B] 1.0 where step t ended the episode in a terminal state.
        truncated: [T, B] 1.0 where step t ended the episode at the time limit.
        truncation_value: [T, B] V(final observation of step t); read only where ``truncated``.
        gamma: discount factor (table A.5: 0.99).
        lam: GAE lambda (table A.5: 0.98).

    Returns:
        (advantages [T, B], value_targets [T, B]), with value_targets = advantages + values.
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
