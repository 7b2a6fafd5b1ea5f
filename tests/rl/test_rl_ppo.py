"""PPO end to end on the toy task: it learns (discrete and continuous), a broken update does
not, the adaptive KL rule runs inside training, and a seeds x kl_coeff sweep is one program."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.core.config import ConfigError, validate
from jaxthesis.core.trainer import stack
from jaxthesis.rl import losses
from jaxthesis.rl.networks import make_networks
from jaxthesis.rl.ppo import (
    Hyper,
    PPOConfig,
    Transition,
    compute_advantages,
    make_train,
)
from jaxthesis.rl.toy_envs import PointGoal

# 16 envs x 32 steps = 512 per train batch, 4 minibatches of 128, 4 epochs; 30 iterations in
# chunks of 2. Small networks and a larger learning rate than table A.5's, for a CPU test.
TINY = PPOConfig(num_envs=16, unroll_length=32, episode_length=30, minibatch_size=128,
                 num_epochs=4, learning_rate=1e-3, hidden_size=64, num_iterations=30,
                 iterations_per_chunk=2)
# At a 30-step limit the toy task's random policy scores about -18 and the optimum about -1.
LEARNED = -3.0
RANDOM_LEVEL = -10.0


def _run(fns, key, hyper):
    init, chunk, num_chunks = fns
    state = init(key, hyper)
    chunks = []
    for _ in range(num_chunks):
        state, metrics = chunk(state)
        chunks.append(metrics)
    return state, jax.tree.map(lambda *m: np.concatenate(m), *chunks)  # [iterations]


def _compiled(discrete: bool, config: PPOConfig = TINY):
    trainer = make_train(config, PointGoal(discrete=discrete))
    return jax.jit(trainer.init), jax.jit(trainer.chunk), trainer.num_chunks


@pytest.fixture(scope="module")
def discrete_fns():
    return _compiled(True)


@pytest.fixture(scope="module")
def continuous_fns():
    return _compiled(False)


def _final_return(metrics) -> float:
    return float(np.nanmean(metrics["episode_return"][-5:]))


@pytest.mark.parametrize("kind", ["discrete", "continuous"])
def test_ppo_learns_and_broken_ppo_does_not(kind, request):
    fns = request.getfixturevalue(f"{kind}_fns")
    key = jax.random.PRNGKey(0)
    _, learned = _run(fns, key, Hyper.from_config(TINY))
    # The same compiled program with the update's sign flipped (gradient ascent on the loss),
    # and with no update at all (the initial, near-random policy throughout).
    _, broken = _run(fns, key, Hyper.from_config(TINY, learning_rate=-TINY.learning_rate))
    _, frozen = _run(fns, key, Hyper.from_config(TINY, learning_rate=0.0))
    assert float(learned["episode_return"][0]) < RANDOM_LEVEL  # it starts at random play
    assert _final_return(frozen) < RANDOM_LEVEL
    assert _final_return(learned) > LEARNED, learned["episode_return"]
    assert _final_return(broken) < RANDOM_LEVEL
    assert _final_return(learned) - _final_return(frozen) > 8.0
    assert learned["env_steps"][-1] == TINY.num_iterations * TINY.train_batch_size
    assert learned["vf_explained_var"][-1] > 0.5


def test_adaptive_kl_inside_training(discrete_fns):
    _, metrics = _run(discrete_fns, jax.random.PRNGKey(1), Hyper.from_config(TINY))
    beta, kl, next_beta = metrics["kl_coeff"], metrics["kl"], metrics["next_kl_coeff"]
    assert beta[0] == np.float32(0.2)
    np.testing.assert_allclose(beta[1:], next_beta[:-1])  # beta carries over in the state
    np.testing.assert_allclose(next_beta, losses.update_kl_coeff(beta, kl, TINY.kl_target),
                               rtol=1e-6)
    assert len(np.unique(np.round(beta, 8))) > 1  # it did adapt


def test_earlier_rllib_semantics_learn_and_adapt_beta_on_the_last_epoch(discrete_fns):
    config = dataclasses.replace(TINY, value_clip="around-old", kl_from="last-epoch")
    _, metrics = _run(_compiled(True, config), jax.random.PRNGKey(0), Hyper.from_config(config))
    assert _final_return(metrics) > LEARNED, metrics["episode_return"]
    beta, rule_kl = metrics["kl_coeff"], metrics["rule_kl"]
    np.testing.assert_allclose(metrics["next_kl_coeff"],
                               losses.update_kl_coeff(beta, rule_kl, config.kl_target), rtol=1e-6)
    # the rule sees the last epoch's KL, which the updates of the earlier epochs have grown
    # past the mean over all epochs (the default)
    assert np.all(rule_kl > metrics["kl"])
    _, current = _run(discrete_fns, jax.random.PRNGKey(0), Hyper.from_config(TINY))
    np.testing.assert_array_equal(current["rule_kl"], current["kl"])
    # the value loss reaches the update: the default clamps each squared error at vf_clip = 10,
    # so its mean cannot pass 10; clipped around V_old, the early errors (returns near -18
    # against values near 0) count in full (80 on this seed)
    assert current["vf_loss"][0] <= TINY.vf_clip_param
    assert metrics["vf_loss"][0] > 3 * TINY.vf_clip_param


def test_vmap_two_seeds_by_two_kl_coeffs(discrete_fns):
    init, chunk, _ = discrete_fns
    trainer = make_train(TINY, PointGoal(discrete=True))

    def one_chunk(key, hyper):
        return trainer.chunk(trainer.init(key, hyper))

    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    hypers = stack([Hyper.from_config(TINY, kl_coeff=0.2),
                    Hyper.from_config(TINY, kl_coeff=0.3)])
    # Outer axis: kl_coeff; inner axis: seed. One jitted call trains all four members.
    sweep = jax.jit(jax.vmap(jax.vmap(one_chunk, in_axes=(0, None)), in_axes=(None, 0)))
    states, metrics = sweep(keys, hypers)
    assert metrics["kl_coeff"].shape == (2, 2, TINY.iterations_per_chunk)
    np.testing.assert_allclose(metrics["kl_coeff"][:, :, 0], [[0.2, 0.2], [0.3, 0.3]])
    returns = np.asarray(metrics["episode_return"][:, :, 0])
    # The first rollout depends on the seed alone: equal across beta, different across seeds.
    np.testing.assert_allclose(returns[0], returns[1], rtol=1e-6)
    assert returns[0, 0] != returns[0, 1]
    # beta changes the update: same seed, different parameters.
    w = states.params["policy"]["params"]["mlp"]["Dense_2"]["kernel"]
    assert not np.allclose(w[0, 0], w[1, 0])
    # A member of the sweep is the same run as training it alone.
    alone_state, alone = chunk(init(keys[1], Hyper.from_config(TINY, kl_coeff=0.3)))
    for name in ("total_loss", "kl", "episode_return", "next_kl_coeff"):
        np.testing.assert_allclose(metrics[name][1, 1], alone[name], rtol=2e-3, atol=1e-5)


def test_config_defaults_are_table_a5():
    cfg = validate(PPOConfig())
    assert cfg.train_batch_size == 4000 and cfg.minibatch_size == 512
    assert (cfg.learning_rate, cfg.gamma, cfg.gae_lambda) == (1e-4, 0.99, 0.98)
    assert (cfg.kl_coeff, cfg.kl_target, cfg.clip_param) == (0.2, 0.01, 0.3)
    assert (cfg.vf_clip_param, cfg.entropy_coeff, cfg.num_epochs) == (10.0, 0.0, 30)
    assert cfg.num_minibatches == 7  # 4000 // 512; the remaining 416 are left out per epoch


@pytest.mark.parametrize("change, field", [
    (dict(minibatch_size=10_000), "minibatch_size"),
    (dict(num_iterations=7, iterations_per_chunk=2), "num_iterations"),
    (dict(clip_param=-0.1), "clip_param"),
    (dict(kl_target=0.0), "kl_target"),
    (dict(gae_lambda=1.5), "gae_lambda"),
    (dict(grad_clip=-1.0), "grad_clip"),
])
def test_bad_config_names_the_field(change, field):
    with pytest.raises(ConfigError, match=field):
        validate(dataclasses.replace(PPOConfig(), **change))


def test_hyper_overrides():
    hyper = Hyper.from_config(TINY, kl_coeff=0.3, clip_param=0.35)
    assert float(hyper.kl_coeff) == pytest.approx(0.3) and float(hyper.clip_param) == (
        pytest.approx(0.35))
    with pytest.raises(ConfigError, match="gamma"):
        Hyper.from_config(TINY, gamma=0.5)


def test_trainer_bootstraps_truncation_from_final_obs():
    # T = 2, B = 1. Step 0 is truncated: obs[1] is the next episode's first observation, and the
    # pre-reset final_obs[0] = X must supply the bootstrap; step 1 terminates.
    #   A_1 = r_1 - V(o_1)                      (terminal: no bootstrap, no trace)
    #   A_0 = r_0 + gamma V(X) - V(o_0)         (truncated: V(X), trace cut)
    nets = make_networks(3, discrete=True, hidden_sizes=(8,))
    params = nets.init(jax.random.PRNGKey(0), 2)
    # A larger output scale, so that values differ visibly between observations.
    params = jax.tree.map(lambda x: 50.0 * x, params)
    obs = jnp.array([[[0.1, 0.2]], [[-0.5, 0.9]]])  # [T, B, 2]
    final_obs = jnp.array([[[0.7, -0.3]], [[0.0, 0.0]]])
    traj = Transition(obs=obs, action=jnp.zeros((2, 1), jnp.int32),
                      dist_params=jnp.zeros((2, 1, 3)), log_prob=jnp.zeros((2, 1)),
                      reward=jnp.array([[1.0], [2.0]]), terminated=jnp.array([[0.0], [1.0]]),
                      truncated=jnp.array([[1.0], [0.0]]), final_obs=final_obs,
                      done=jnp.ones((2, 1)), metrics={})
    values, adv, targets = jax.jit(lambda p, t, o: compute_advantages(
        nets, p, t, o, gamma=0.9, lam=0.5))(params, traj, jnp.array([[3.0, 3.0]]))
    value_fn = jax.jit(nets.values)

    def v(o):
        return float(value_fn(params, jnp.asarray(o)))

    assert abs(v(final_obs[0, 0]) - v(obs[1, 0])) > 1e-3  # the test can tell them apart
    np.testing.assert_allclose(adv[1, 0], 2.0 - v(obs[1, 0]), rtol=1e-5)
    np.testing.assert_allclose(adv[0, 0], 1.0 + 0.9 * v(final_obs[0, 0]) - v(obs[0, 0]),
                               rtol=1e-5)
    np.testing.assert_allclose(targets, adv + values, rtol=1e-6)
