"""PPO's optional observation normalisation and reward scaling: the running statistics by
hand, the normalisation map, and a normalised, reward-scaled PPO that still learns the toy
task while the default trainer keeps no statistics."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.rl.normalize import STD_MIN, RunningStats, normalize
from jaxthesis.rl.ppo import Hyper, PPOConfig, make_train
from jaxthesis.rl.toy_envs import PointGoal

TINY = PPOConfig(num_envs=16, unroll_length=32, episode_length=30, minibatch_size=128,
                 num_epochs=4, learning_rate=1e-3, hidden_size=64, num_iterations=30,
                 iterations_per_chunk=30)
LEARNED = -3.0  # tests/rl/test_rl_ppo.py: random play about -18, the optimum about -1


def test_running_stats_merge_batches_exactly():
    stats = RunningStats.zeros(2)
    np.testing.assert_array_equal(stats.std, [1.0, 1.0])  # identity before any data
    stats = jax.jit(RunningStats.update)(stats, jnp.array([[1.0, 0.0], [3.0, 0.0]]))
    stats = jax.jit(RunningStats.update)(stats, jnp.array([[[5.0, 0.0], [7.0, 0.0]],
                                                           [[9.0, 0.0], [9.0, 0.0]]]))
    # column 0: 1, 3, 5, 7, 9, 9 -> mean 34 / 6; column 1 constant 0 -> std floored
    x = np.array([1, 3, 5, 7, 9, 9], np.float64)
    assert float(stats.count) == 6
    np.testing.assert_allclose(stats.mean, [x.mean(), 0.0], rtol=1e-6)
    np.testing.assert_allclose(stats.std, [x.std(), STD_MIN], rtol=1e-6)


def test_normalize_standardises_clips_and_passes_through_without_stats():
    stats = RunningStats(count=jnp.float32(4), mean=jnp.array([1.0, -2.0]),
                         m2=jnp.array([16.0, 0.0]))  # std (2, floored 0.01)
    out = normalize(stats, jnp.array([5.0, -2.0]))
    np.testing.assert_allclose(out, [2.0, 0.0])  # (5 - 1) / 2; constant input -> 0
    np.testing.assert_allclose(normalize(stats, jnp.array([41.0, -1.0])), [10.0, 10.0])
    raw = jnp.array([3.0, 4.0])
    assert normalize(None, raw) is raw


def _train(config):
    trainer = make_train(config, PointGoal(discrete=False))
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0), Hyper.from_config(config))
    return jax.jit(trainer.chunk)(state)


def test_normalised_reward_scaled_ppo_learns_and_logs_true_returns():
    plain_state, plain = _train(TINY)
    config = dataclasses.replace(TINY, normalize_observations=True, reward_scaling=0.5)
    state, metrics = _train(config)
    assert plain_state.obs_stats is None  # the default trainer keeps no statistics
    # every rollout observation went into the statistics
    assert float(state.obs_stats.count) == TINY.num_iterations * TINY.train_batch_size
    # the first rollout sees the identity map and the same samples, and the logged return
    # is the env's, not the scaled one
    np.testing.assert_allclose(metrics["episode_return"][0], plain["episode_return"][0],
                               rtol=1e-6)
    final = float(np.nanmean(metrics["episode_return"][-5:]))
    assert final > LEARNED, metrics["episode_return"]
