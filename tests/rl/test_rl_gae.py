"""GAE with termination and truncation: a hand-computed case and a plain-loop reference."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.rl.gae import compute_gae


def gae_loop(rewards, values, bootstrap, terminated, truncated, truncation_value, gamma, lam):
    """The textbook recursion, one env and one step at a time, with the episode cases spelt out."""
    T, B = rewards.shape
    advantages = np.zeros((T, B))
    for b in range(B):
        next_advantage = 0.0
        for t in reversed(range(T)):
            if terminated[t, b]:
                next_value, carry = 0.0, False  # a terminal state is worth nothing
            elif truncated[t, b]:
                next_value, carry = truncation_value[t, b], False  # bootstrap from s_final
            else:
                next_value = values[t + 1, b] if t + 1 < T else bootstrap[b]
                carry = True
            delta = rewards[t, b] + gamma * next_value - values[t, b]
            advantages[t, b] = delta + (gamma * lam * next_advantage if carry else 0.0)
            next_advantage = advantages[t, b]
    return advantages, advantages + values


@pytest.fixture(scope="module")
def gae_jit():
    return jax.jit(compute_gae)


def test_hand_computed_truncation_and_termination(gae_jit):
    # One env, T = 4, gamma = 0.5, lambda = 0.5, all rewards 1:
    #   t=0 ordinary, t=1 truncated (V(s_final) = 4), t=2 ordinary, t=3 terminated.
    # values V = [2, 2, 2, 2]; bootstrap V(s_4) = 8 (unused: t=3 terminated).
    # t=3: delta = 1 + 0 - 2 = -1;                      A3 = -1
    # t=2: delta = 1 + 0.5 * V3 - V2 = 1 + 1 - 2 = 0;   A2 = 0 + 0.25 * A3 = -0.25
    # t=1: delta = 1 + 0.5 * 4 - 2 = 1;                 A1 = 1 (trace cut at truncation)
    # t=0: delta = 1 + 0.5 * V1 - V0 = 0;               A0 = 0 + 0.25 * A1 = 0.25
    rewards = jnp.ones((4, 1))
    values = jnp.full((4, 1), 2.0)
    terminated = jnp.array([[0.0], [0.0], [0.0], [1.0]])
    truncated = jnp.array([[0.0], [1.0], [0.0], [0.0]])
    truncation_value = jnp.array([[99.0], [4.0], [99.0], [99.0]])  # read only where truncated
    adv, targets = gae_jit(rewards, values, jnp.array([8.0]), terminated, truncated,
                           truncation_value, gamma=0.5, lam=0.5)
    np.testing.assert_allclose(adv[:, 0], [0.25, 1.0, -0.25, -1.0], rtol=1e-6)
    np.testing.assert_allclose(targets[:, 0], [2.25, 3.0, 1.75, 1.0], rtol=1e-6)


def test_truncated_differs_from_terminated(gae_jit):
    # The same step as a truncation bootstraps gamma * V(s_final) = 0.99 * 10; as a termination
    # it does not: A = 1 + 9.9 - 0 = 10.9 versus A = 1 - 0 = 1.
    rewards, values = jnp.ones((1, 1)), jnp.zeros((1, 1))
    flag, no = jnp.ones((1, 1)), jnp.zeros((1, 1))
    final = jnp.full((1, 1), 10.0)
    adv_trunc, _ = gae_jit(rewards, values, jnp.zeros(1), no, flag, final)
    adv_term, _ = gae_jit(rewards, values, jnp.zeros(1), flag, no, final)
    np.testing.assert_allclose(adv_trunc[0, 0], 10.9, rtol=1e-6)
    np.testing.assert_allclose(adv_term[0, 0], 1.0, rtol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_loop_reference(gae_jit, seed):
    rng = np.random.default_rng(seed)
    T, B = 23, 5
    rewards = rng.normal(size=(T, B))
    values = rng.normal(size=(T, B))
    bootstrap = rng.normal(size=B)
    ends = rng.random((T, B)) < 0.2
    is_trunc = rng.random((T, B)) < 0.5
    terminated = (ends & ~is_trunc).astype(np.float64)
    truncated = (ends & is_trunc).astype(np.float64)
    truncation_value = rng.normal(size=(T, B))
    want_adv, want_targets = gae_loop(rewards, values, bootstrap, terminated, truncated,
                                      truncation_value, 0.99, 0.98)
    inputs = [jnp.asarray(x, jnp.float32) for x in
              (rewards, values, bootstrap, terminated, truncated, truncation_value)]
    adv, targets = gae_jit(*inputs)
    np.testing.assert_allclose(adv, want_adv, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(targets, want_targets, rtol=1e-4, atol=1e-4)


def test_no_episode_end_is_discounted_lambda_return(gae_jit):
    # Without episode ends and lambda = 1, A_t + V_t is the discounted return bootstrapped by
    # V(s_T): with r = 1, gamma = 0.5, T = 3, bootstrap 8: G_0 = 1 + 0.5 + 0.25 + 0.125 * 8 = 2.75.
    zeros = jnp.zeros((3, 1))
    _, targets = gae_jit(jnp.ones((3, 1)), zeros, jnp.array([8.0]), zeros, zeros, zeros,
                         gamma=0.5, lam=1.0)
    np.testing.assert_allclose(targets[:, 0], [2.75, 3.5, 5.0], rtol=1e-6)
