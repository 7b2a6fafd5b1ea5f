"""A tiny ``jaxthesis dt`` run on a tiny ml1-reach dataset: the decision transformer trains on
Meta-World data and is evaluated batched over the worker-process VectorEnv (issue 5)."""

import json

import numpy as np
import pytest

pytest.importorskip("metaworld")

from jaxthesis.core.config import validate  # noqa: E402
from jaxthesis.datasets.generate import generate  # noqa: E402
from jaxthesis.dt.config import DTConfig  # noqa: E402
from jaxthesis.dt.study import run_study  # noqa: E402
from jaxthesis.metaworld import tasks  # noqa: E402


def test_tiny_dt_run_on_metaworld(tmp_path):
    # 60 steps: the noisy expert reaches most targets by then; the tasks it missed are dropped
    generate("ml1-reach", "expert", 1, tmp_path / "data", 0, prompt_trajectories=1,
             reference_episodes=1, episode_length=60, workers=2, progress=False)
    config = validate(DTConfig(
        suite="ml1-reach", methods=("dt", "task"), seeds=(1,), data_dir=str(tmp_path / "data"),
        iterations=2, steps_per_iteration=2, eval_every=2, batch_per_task=1, context=4,
        layers=1, width=16, warmup_steps=1, eval_episodes=2, eval_horizon=12,
        eval_train_tasks=False))
    run = run_study(config, out=str(tmp_path / "run"))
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
