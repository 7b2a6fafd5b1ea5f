"""The training wrapper (time limit, auto-reset, final observation, episode stats) on the toy
task, and the toy task itself."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.rl.toy_envs import PointGoal
from jaxthesis.rl.wrappers import wrap_for_training

EPISODE_LENGTH = 5
NUM_ENVS = 4
STAY = 1  # the discrete action with velocity 0


def _rollout(env, policy, steps):
    """Runs ``policy(state) -> action`` for ``steps`` steps; returns the stacked states."""

    def step(state, _):
        state = env.step(state, policy(state))
        return state, state

    @jax.jit
    def run(key):
        first = env.reset(key)
        _, states = jax.lax.scan(step, first, None, length=steps)
        return first, states

    return run


@pytest.fixture(scope="module")
def staying():
    """Discrete envs that never move: every episode is truncated at the time limit."""
    env = wrap_for_training(PointGoal(discrete=True), episode_length=EPISODE_LENGTH,
                            num_envs=NUM_ENVS)
    run = _rollout(env, lambda s: jnp.full(NUM_ENVS, STAY, jnp.int32), 3 * EPISODE_LENGTH)
    return run(jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def seeking():
    """Continuous envs that walk straight to the goal: episodes terminate before the limit."""
    env = wrap_for_training(PointGoal(discrete=False), episode_length=40, num_envs=NUM_ENVS)

    def toward_goal(state):  # obs = (x, g - x); one step covers 0.1 at |u| = 1
        return jnp.clip(state.obs[:, 1:] / 0.1, -1.0, 1.0)

    run = _rollout(env, toward_goal, 40)
    return run(jax.random.PRNGKey(1))


def test_truncation_at_the_time_limit(staying):
    first, states = staying
    truncation = np.asarray(states.info["truncation"])  # [T, B]
    done = np.asarray(states.done)
    ends = np.zeros_like(truncation)
    ends[EPISODE_LENGTH - 1 :: EPISODE_LENGTH] = 1.0  # steps 5, 10, 15 end each episode
    np.testing.assert_array_equal(truncation, ends)
    np.testing.assert_array_equal(done, ends)
    np.testing.assert_array_equal(states.info["steps"][:EPISODE_LENGTH, 0], [1, 2, 3, 4, 0])
    np.testing.assert_array_equal(states.metrics["episode_length"][:EPISODE_LENGTH, 0],
                                  [1, 2, 3, 4, 5])


def test_final_obs_is_pre_reset_and_reset_is_fresh(staying):
    first, states = staying
    t = EPISODE_LENGTH - 1
    # The point never moved, so the final observation is the episode's first one...
    np.testing.assert_allclose(states.info["final_obs"][t], first.obs)
    # ...while obs is already the next episode's, drawn afresh (not a replayed first state).
    assert np.all(np.abs(np.asarray(states.obs[t] - first.obs)) > 1e-4)
    assert not np.allclose(states.obs[2 * EPISODE_LENGTH - 1], states.obs[t])
    # Inside an episode final_obs is just the observation after the step.
    np.testing.assert_allclose(states.info["final_obs"][:t], states.obs[:t])
    # Every env draws its own episodes.
    assert len(np.unique(np.round(np.asarray(states.obs[t, :, 0]), 6))) == NUM_ENVS


def test_episode_return_accumulates(staying):
    first, states = staying
    # Standing still at distance d earns -d per step: -5 d after 5 steps, then a fresh episode.
    distance = np.abs(np.asarray(first.obs[:, 1]))
    returns = np.asarray(states.metrics["episode_return"])
    np.testing.assert_allclose(returns[EPISODE_LENGTH - 1], -EPISODE_LENGTH * distance,
                               rtol=1e-5)
    np.testing.assert_allclose(returns[0], -distance, rtol=1e-5)
    np.testing.assert_allclose(states.info["episode_return"][EPISODE_LENGTH - 1], 0.0)


def test_termination_is_not_truncation(seeking):
    first, states = seeking
    done = np.asarray(states.done)
    assert np.all(done.sum(0) >= 2)  # each env reached the goal at least twice in 40 steps
    np.testing.assert_array_equal(states.info["truncation"], 0.0)
    np.testing.assert_array_equal(states.metrics["success"], done)
    # Reaching earns the +1 bonus on the done step; the env's reward equals the metric terms.
    reward = states.metrics["reward/distance"] + states.metrics["reward/goal"]
    np.testing.assert_allclose(states.reward, reward, rtol=1e-6)
    t, b = np.argwhere(done)[0]
    assert states.metrics["reward/goal"][t, b] == 1.0
    # The final observation is at the goal; the new one is not.
    assert abs(float(states.info["final_obs"][t, b, 1])) < 0.05
    assert abs(float(states.obs[t, b, 1])) >= 0.2 - 1e-6
    # The optimal walk to distance d takes ceil((d - 0.05) / 0.1) steps.
    d0 = abs(float(first.obs[b, 1]))
    first_done = int(np.argmax(done[:, b]))
    assert first_done + 1 == int(np.ceil((d0 - 0.05) / 0.1 - 1e-6))
    assert int(states.metrics["episode_length"][first_done, b]) == first_done + 1


def test_toy_reset_keeps_goal_on_track():
    env = PointGoal(discrete=True)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(3), 512))
    pos, goal = np.asarray(states.data.pos), np.asarray(states.data.goal)
    assert np.all(np.abs(goal) <= 1.0) and np.all(np.abs(pos) <= 1.0)
    assert np.all(np.abs(goal - pos) >= 0.2 - 1e-6)
    np.testing.assert_allclose(states.obs[:, 1], goal - pos, rtol=1e-6)
