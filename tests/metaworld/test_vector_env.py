"""VectorEnv: shapes, the time limit, workers stepping exactly as in-process envs, the experts'
actions in the workers, a dead worker, and a scripted expert solving a reach task."""

import os
import signal

import numpy as np
import pytest

pytest.importorskip("metaworld")

from jaxthesis.core.config import ConfigError  # noqa: E402
from jaxthesis.metaworld import experts, tasks  # noqa: E402
from jaxthesis.metaworld.vector_env import VectorEnv, WorkerError  # noqa: E402

SPECS = [("ml1-reach", 0), ("ml1-push", 3), ("ml1-reach", 7)]  # 2 workers: envs {0, 1}, {2}
T = 12


@pytest.fixture(scope="module")
def venv():
    with VectorEnv(SPECS, num_workers=2, episode_length=T) as v:
        yield v


def _random_actions(seed):
    return np.random.default_rng(seed).uniform(-1, 1, (T, len(SPECS), 4)).astype(np.float32)


def test_shapes_and_time_limit(venv):
    assert (venv.num_envs, venv.num_workers) == (3, 2)
    assert venv.env_names == ("reach-v3", "push-v3", "reach-v3")
    obs = venv.reset(seed=0)
    assert obs.shape == (3, 39) and obs.dtype == np.float32
    np.testing.assert_array_equal(obs[:, -3:], 0.0)  # the agent never sees the goal
    want = np.stack([tasks.target(s, i) for s, i in SPECS])
    np.testing.assert_allclose(venv.targets, want, atol=1e-6)
    for t, actions in enumerate(_random_actions(0)):
        obs, reward, done, success = venv.step(actions)
        assert (obs.shape, reward.shape, done.shape, success.shape) == ((3, 39), (3,), (3,), (3,))
        assert (obs.dtype, reward.dtype, done.dtype, success.dtype) == (
            np.float32, np.float32, np.bool_, np.bool_)
        assert done.all() == (t == T - 1) and done.any() == done.all()
    with pytest.raises(RuntimeError, match="ended after 12 steps"):
        venv.step(np.zeros((3, 4)))
    venv.reset(seed=0)
    with pytest.raises(ConfigError, match=r"actions: expected shape \(3, 4\)"):
        venv.step(np.zeros((2, 4)))
    with pytest.raises(ConfigError, match="seed: expected an int or 3 ints"):
        venv.reset(seed=[1, 2])


def test_workers_step_as_in_process_envs(venv):
    actions = _random_actions(1)
    got_obs = [venv.reset(seed=7)]
    got = []
    for a in actions:
        obs, reward, done, success = venv.step(a)
        got_obs.append(obs)
        got.append((reward, success))
    np.testing.assert_array_equal(venv.reset(seed=7), got_obs[0])  # same seed => same obs
    for i, (suite, index) in enumerate(SPECS):  # the same envs one by one, in this process
        env = tasks.make_env(suite, index, episode_length=T)
        obs, _ = env.reset(seed=7)
        np.testing.assert_array_equal(got_obs[0][i], obs.astype(np.float32))
        for t in range(T):
            obs, reward, _, truncated, info = env.step(actions[t, i])
            np.testing.assert_array_equal(got_obs[t + 1][i], obs.astype(np.float32))
            assert got[t][0][i] == np.float32(reward)
            assert got[t][1][i] == bool(info["success"])
        assert truncated


def test_expert_actions_use_the_true_target(venv):
    venv.reset(seed=3)
    actions = venv.expert_actions()
    for i, (suite, index) in enumerate(SPECS):
        env = tasks.make_env(suite, index)
        obs, _ = env.reset()
        policy = experts.expert_policy(tasks.env_name(suite, index))
        want = experts.expert_action(policy, obs, tasks.true_target(env))
        np.testing.assert_allclose(actions[i], want, atol=1e-6)
        if suite == "ml1-reach":  # fed the zeroed goal, the reach script heads for the origin
            assert not np.allclose(want, experts.expert_action(policy, obs, np.zeros(3)))
    noisy = venv.expert_actions(noise=0.1)
    assert not np.allclose(noisy, actions)
    venv.reset(seed=3)
    np.testing.assert_array_equal(venv.expert_actions(noise=0.1), noisy)  # seeded noise


def test_scripted_expert_succeeds_on_reach():
    success, ret = experts.expert_success_rate("ml1-reach", 10, 2, episode_length=150)
    assert success == 1.0 and ret > 500
    env = tasks.make_env("ml1-reach", 10, episode_length=150)
    rng = np.random.default_rng(0)
    blind = experts.run_episode(env, lambda e, p, o, r: experts.expert_action(p, o, o[-3:]), rng,
                                policy=experts.expert_policy("reach-v3"))  # the zeroed goal
    rand = experts.run_episode(env, experts.uniform_random, rng)
    assert not blind.success and not rand.success and blind.ret < ret and rand.ret < ret


def _rollout(v, actions):
    out = [(v.reset(seed=5),)]
    for a in actions:
        out.append(v.step(a))
    return out


def test_set_tasks_equals_a_fresh_vector_env():
    new = [("ml1-push", 3), ("ml10", 260), ("ml1-reach", 9), ("ml1-reach", 0)]
    actions = np.random.default_rng(2).uniform(-1, 1, (T, len(new), 4)).astype(np.float32)
    with VectorEnv(new, num_workers=2, episode_length=T) as fresh:
        want = _rollout(fresh, actions)
    with VectorEnv(SPECS, num_workers=2, episode_length=T) as v:
        _rollout(v, _random_actions(0))  # the envs have run a whole episode first
        v.set_tasks(new)
        assert (v.num_envs, v.num_workers) == (4, 2)
        assert v.env_names == ("push-v3", "button-press-topdown-v3", "reach-v3", "reach-v3")
        with pytest.raises(RuntimeError, match="call reset first"):
            v.step(actions[0])
        got = _rollout(v, actions)
        for g, w in zip(got, want):
            for a, b in zip(g, w):
                np.testing.assert_array_equal(a, b)
        v.set_tasks([("ml1-reach", 4)])  # fewer envs than workers: one holds none
        obs = v.reset()
        assert obs.shape == (1, 39) and v.step(np.zeros((1, 4)))[0].shape == (1, 39)
        with pytest.raises(ConfigError, match=r"task: 50 is out of range"):
            v.set_tasks([("ml1-reach", 50)])


def test_set_tasks_re_tasks_envs_of_the_same_class():
    from jaxthesis.metaworld.vector_env import _Envs

    envs = _Envs([tasks.metaworld_task("ml1-reach", 0), tasks.metaworld_task("ml1-push", 1)], T)
    reach, push = envs.envs
    envs.set_tasks([tasks.metaworld_task("ml1-reach", 5), tasks.metaworld_task("ml1-reach", 6)])
    assert envs.envs[0] is reach and envs.envs[1] is not push  # push closed, a reach built
    envs.reset([0, 1])
    np.testing.assert_allclose(tasks.true_target(envs.envs[0]), tasks.target("ml1-reach", 5),
                               atol=1e-6)
    envs.close()


def test_dead_worker_raises():
    with VectorEnv([("ml1-reach", 1), ("ml1-reach", 2)], num_workers=2, episode_length=5) as v:
        v.reset()
        os.kill(v._procs[1].pid, signal.SIGKILL)
        with pytest.raises(WorkerError, match=r"worker 1 \(envs 1..1\) died with exit code -9"):
            v.step(np.zeros((2, 4)))
        with pytest.raises(RuntimeError, match="closed"):
            v.reset()


def test_bad_tasks_refused_before_any_worker_starts():
    with pytest.raises(ConfigError, match=r"task: 50 is out of range for 'ml1-reach'"):
        VectorEnv([("ml1-reach", 0), ("ml1-reach", 50)])
    with pytest.raises(ConfigError, match="is not a Meta-World suite"):
        VectorEnv([("reach", 0)])
    with pytest.raises(ConfigError, match="at least one"):
        VectorEnv([])


def test_worker_exception_comes_back_with_its_traceback():
    with VectorEnv([("ml1-reach", 1)], num_workers=1, episode_length=5) as v:
        with pytest.raises(WorkerError, match=r"(?s)worker 0 \(envs 0..0\) raised:.*Attribute"):
            v._send("no_such_command", [None])
        with pytest.raises(RuntimeError, match="closed"):
            v.reset()
