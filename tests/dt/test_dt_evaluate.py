"""Algorithm 2 on Maze2D: the jitted batched scan equals a step-by-step loop reference, and the
host loop over a VectorEnv equals the scan; eq. (2.2) on hand-made numbers."""

import functools
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.control.registry import make_env
from jaxthesis.dt import evaluate as E
from jaxthesis.dt import model as M
from jaxthesis.dt.data import Episodes
from jaxthesis.dt.study import task_scores

K, HORIZON, EPISODES, N_LEARNED = 4, 10, 2, 2
GOALS = np.array([[1.0, 2.0], [6.0, 6.0]], np.float32)  # two Maze2D test goals


@pytest.fixture(scope="module")
def setup():
    env = make_env("maze2d")
    config = M.config_for(("task-learned", "trajectory"), learned=N_LEARNED, trajectory_steps=2,
                          state_dim=4, act_dim=2, task_dim=2, max_timestep=600, context=K,
                          layers=1, width=16, inner=32)
    params = jax.jit(functools.partial(M.init_params, config))(jax.random.PRNGKey(0))
    # everything on: the c tokens, the learned tokens and a trajectory prompt
    switch = M.PromptSwitch(task=jnp.float32(1), learned=jnp.int32(N_LEARNED),
                            trajectory=jnp.float32(1))
    rng = np.random.default_rng(0)
    prompts = Episodes(states=rng.normal(size=(2, 3, 8, 4)).astype(np.float32),
                       actions=rng.uniform(-1, 1, (2, 3, 8, 2)).astype(np.float32),
                       returns=rng.normal(size=(2, 3, 8)).astype(np.float32),
                       lengths=np.array([[8, 5, 6], [7, 8, 4]], np.int32))
    tasks = E.EvalTasks(task=jnp.asarray(GOALS), env_params=jnp.asarray(GOALS),
                        targets=jnp.array([0.8, 0.5]), prompts=jax.tree.map(jnp.asarray, prompts),
                        state_mean=jnp.array([3.0, 3.0, 0.0, 0.0]),
                        state_std=jnp.array([2.0, 2.0, 1.0, 1.0]))
    settings = E.EvalSettings(episodes=EPISODES, horizon=HORIZON, return_scale=10.0,
                              prompt_episodes=1, prompt_steps=2)
    evaluate = jax.jit(E.make_evaluate(env, config, settings, record_actions=True))
    key = jax.random.PRNGKey(3)
    result = jax.device_get(evaluate(params, switch, tasks, key))
    return SimpleNamespace(env=env, config=config, params=params, switch=switch, tasks=tasks,
                           settings=settings, key=key, result=result)


ROWS = np.repeat(np.arange(2), EPISODES)  # env n runs task row ROWS[n]


@pytest.fixture(scope="module")
def vector_env(setup):
    keys = jax.vmap(E.episode_key, (None, 0, 0))(setup.key, jnp.asarray(ROWS),
                                                  jnp.tile(jnp.arange(EPISODES), 2))
    env = E.MJXVectorEnv(setup.env, jnp.asarray(GOALS[ROWS]), keys)
    yield env, keys
    env.close()


def reference_rollout(s, env, keys):
    """The original DT's evaluation loop, env by env: a growing history whose last K steps are
    left-padded into the model (batch 1); the envs step together on the host."""
    model = jax.jit(M.DecisionTransformer(s.config).apply)
    mean, std = np.asarray(s.tasks.state_mean), np.asarray(s.tasks.state_std)
    obs = env.reset(E.RESET)
    n_env = len(ROWS)
    prompts = [E.prompt_for(s.config, s.settings,
                            jax.tree.map(lambda x, r=r: x[r], s.tasks.prompts), s.tasks.task[r],
                            jax.random.fold_in(keys[n], E.PROMPT)) for n, r in enumerate(ROWS)]
    states = [[(obs[n] - mean) / std] for n in range(n_env)]
    rtg = [[float(s.tasks.targets[r])] for r in ROWS]
    actions = [[] for _ in range(n_env)]
    returns = np.zeros(n_env)
    for t in range(HORIZON):
        step_actions = []
        for n in range(n_env):
            m = min(len(states[n]), K)
            pad = K - m
            hist = actions[n] + [np.zeros(2)]  # the current action is a zero placeholder
            times = list(range(t + 1))
            seg = M.Segment(
                states=jnp.asarray(np.concatenate([np.zeros((pad, 4)), states[n][-m:]]))[None],
                actions=jnp.asarray(np.concatenate([np.zeros((pad, 2)), hist[-m:]]))[None],
                returns=jnp.asarray(np.concatenate([np.zeros(pad), rtg[n][-m:]]))[None],
                timesteps=jnp.asarray(np.concatenate([np.zeros(pad, int), times[-m:]]))[None],
                mask=jnp.asarray(np.arange(K) >= pad)[None])
            step_actions.append(np.asarray(
                model({"params": s.params}, seg, prompts[n], s.switch)[0, -1]))
        obs, reward, _, _ = env.step(np.stack(step_actions))
        returns += reward
        for n in range(n_env):
            actions[n].append(step_actions[n])
            states[n].append((obs[n] - mean) / std)
            rtg[n].append(rtg[n][-1] - float(reward[n]) / s.settings.return_scale)
    return returns, np.stack([np.stack(a) for a in actions])


def test_batched_scan_equals_the_step_by_step_reference(setup, vector_env):
    assert setup.result.returns.shape == (2, EPISODES)
    assert setup.result.actions.shape == (2, EPISODES, HORIZON, 2)
    returns, actions = reference_rollout(setup, *vector_env)
    np.testing.assert_allclose(setup.result.actions.reshape(-1, HORIZON, 2), actions,
                               rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(setup.result.returns.reshape(-1), returns, atol=1e-5)
    assert np.all(setup.result.lengths == HORIZON)  # Maze2D never terminates
    # the policy differs between tasks and episodes (it reads c, s and its prompt)
    assert np.abs(setup.result.actions[0, 0] - setup.result.actions[1, 0]).max() > 1e-3


def test_host_loop_over_a_vector_env_equals_the_scan(setup, vector_env):
    env, keys = vector_env
    out = E.evaluate_vector(env, setup.config, setup.settings, setup.params, setup.switch,
                            setup.tasks, ROWS, keys, seed=E.RESET, record_actions=True)
    np.testing.assert_allclose(out.actions.reshape(2, EPISODES, HORIZON, 2),
                               setup.result.actions, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(out.returns.reshape(2, EPISODES), setup.result.returns,
                               atol=1e-5)


def test_members_stepped_together_equal_each_alone(setup, vector_env):
    env, keys = vector_env
    other = jax.jit(functools.partial(M.init_params, setup.config))(jax.random.PRNGKey(1))
    task_only = M.PromptSwitch(task=jnp.float32(1), learned=jnp.int32(0),
                               trajectory=jnp.float32(0))
    members = [(setup.params, setup.switch), (other, task_only)]
    alone = [E.evaluate_vector(env, setup.config, setup.settings, p, s, setup.tasks, ROWS, keys,
                               seed=E.RESET, record_actions=True) for p, s in members]
    both = E.MJXVectorEnv(setup.env, jnp.asarray(np.tile(GOALS[ROWS], (2, 1))),
                          jnp.concatenate([keys, keys]))
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *members)
    out = E.evaluate_vector(both, setup.config, setup.settings, *stacked, setup.tasks,
                            np.tile(ROWS, 2), jnp.concatenate([keys, keys]), seed=E.RESET,
                            act=jax.jit(E.make_member_policy(setup.config)),
                            record_actions=True)
    want = np.concatenate([a.actions for a in alone])
    np.testing.assert_allclose(out.actions, want, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(out.returns, np.concatenate([a.returns for a in alone]),
                               atol=1e-5)
    assert np.abs(alone[0].actions - alone[1].actions).max() > 1e-3  # two different members


def test_normalised_score_by_hand():
    data = SimpleNamespace(random_returns=np.array([0.0, 10.0, 5.0]),
                           expert_returns=np.array([40.0, 20.0, 5.5]))
    returns = np.array([[10.0, 30.0], [0.0, 0.0]])  # tasks 0 and 1, two episodes each
    # task 0: mean 20 -> 100 (20 - 0) / 40 = 50; task 1: mean 0 -> 100 (0 - 10) / 10 = -100
    np.testing.assert_allclose(task_scores(returns, data, (0, 1)), [50.0, -100.0])
    np.testing.assert_allclose(task_scores(returns[None], data, (0, 1)), [[50.0, -100.0]])
