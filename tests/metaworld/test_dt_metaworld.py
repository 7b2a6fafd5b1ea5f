"""A tiny ``jaxthesis dt`` run on a tiny ml1-reach dataset: the decision transformer trains on
Meta-World data and is evaluated batched over the worker-process VectorEnv (issue 5); the
evaluation in waves of a few envs equals it in one."""

import json
import os
import signal

import jax
import numpy as np
import pytest

pytest.importorskip("metaworld")

from jaxthesis.core.config import validate  # noqa: E402
from jaxthesis.datasets.dataset import load_dataset  # noqa: E402
from jaxthesis.datasets.generate import generate  # noqa: E402
from jaxthesis.dt import study  # noqa: E402
from jaxthesis.dt.config import DTConfig  # noqa: E402
from jaxthesis.dt.data import suite_data  # noqa: E402
from jaxthesis.dt.train import make_init  # noqa: E402
from jaxthesis.metaworld import tasks  # noqa: E402
from jaxthesis.metaworld.vector_env import WorkerError  # noqa: E402


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    data_dir = tmp_path_factory.mktemp("data")
    # 60 steps: the noisy expert reaches most targets by then; the tasks it missed are dropped
    generate("ml1-reach", "expert", 1, data_dir, 0, prompt_trajectories=1,
             reference_episodes=1, episode_length=60, workers=2, progress=False)
    return validate(DTConfig(
        suite="ml1-reach", methods=("dt", "task"), seeds=(1,), data_dir=str(data_dir),
        iterations=2, steps_per_iteration=2, eval_every=2, batch_per_task=1, context=4,
        layers=1, width=16, warmup_steps=1, eval_episodes=2, eval_horizon=12,
        eval_train_tasks=False))


def test_tiny_dt_run_on_metaworld(config, tmp_path):
    run = study.run_study(config, out=str(tmp_path / "run"))
    metrics = json.loads(run.metrics.read_text())
    suite = tasks.task_suite("ml1-reach")
    dropped = metrics["dropped_tasks"]
    assert 0 < len(dropped) < 40
    assert metrics["test_tasks"] == [t for t in suite.test if t not in dropped]
    assert metrics["train_tasks"] == [t for t in suite.train if t not in dropped]
    for label in ("dt,seed=1", "task,seed=1"):
        scores = metrics["task_scores"]["test"][label]
        assert len(scores) == len(metrics["test_tasks"]) and np.all(np.isfinite(scores))
    for method in ("dt", "task"):
        assert np.isfinite(metrics["aggregate"][method]["test"]["mean"])


def test_evaluation_in_waves_equals_one_vector_env(config):
    data = suite_data(load_dataset(study.dataset_path(config)), return_scale=config.return_scale,
                      target=config.target_return, delayed=False, train_episodes=None)
    mcfg = study.model_config(config, data)
    keys, hypers = study.stack_members(config, study.members_of(config))
    state = jax.vmap(make_init(mcfg, study.train_settings(config)))(keys, hypers)
    # untrained members act alike: scale the second one's weights so that they differ
    params = jax.tree.map(lambda x: x.at[1].multiply(3.0), state.params)
    episodes = len(data.test_tasks) * config.eval_episodes
    assert episodes > 3  # so that max_envs=3 cuts each member's episodes into pieces
    scores = {}
    for max_envs in (2 * episodes, 3):
        evaluator = study.Evaluator(config, data, mcfg, max_envs=max_envs)
        scores[max_envs] = evaluator(params, state.hypers.switch)["test"]
        pids = [p.pid for p in evaluator._env._procs]
        again = evaluator(params, state.hypers.switch)["test"]
        assert [p.pid for p in evaluator._env._procs] == pids  # the same workers, re-tasked
        np.testing.assert_array_equal(again, scores[max_envs])
        if max_envs == 3:  # a worker dies: that round fails, the next starts new workers
            os.kill(pids[0], signal.SIGKILL)
            with pytest.raises(WorkerError, match="died"):
                evaluator(params, state.hypers.switch)
            assert evaluator._env is None
            np.testing.assert_array_equal(evaluator(params, state.hypers.switch)["test"],
                                          scores[3])
        evaluator.close()
        assert evaluator._env is None
    assert scores[3].shape == (2, len(data.test_tasks))
    np.testing.assert_allclose(scores[3], scores[2 * episodes], rtol=1e-5, atol=1e-4)
    assert np.abs(scores[3][0] - scores[3][1]).max() > 0.1  # two members, two policies
