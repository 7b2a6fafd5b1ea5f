"""The Meta-World suites: fixed splits, reproducible target parameters, the hidden goal, and
the errors for bad suites and task indices."""

import numpy as np
import pytest

pytest.importorskip("metaworld")

from jaxthesis.core.config import ConfigError  # noqa: E402
from jaxthesis.datasets import registry  # noqa: E402
from jaxthesis.datasets.generate import generate  # noqa: E402
from jaxthesis.metaworld import tasks  # noqa: E402

# drawn once from default_rng([2024, k]).choice(50, 5, replace=False); pinned so that a change
# of seed or of NumPy's generator cannot move tasks between the splits unnoticed
ML1_TEST = {"ml1-reach": (4, 10, 11, 15, 31), "ml1-push": (4, 22, 23, 42, 48),
            "ml1-pick-place": (1, 19, 20, 27, 47)}
# targets of metaworld.ML1(..., seed=0).train_tasks, read once from the envs
PINNED_TARGETS = {("ml1-reach", 0): [-0.0233117, 0.8791725, 0.18222374],
                  ("ml1-reach", 7): [0.01523147, 0.8592042, 0.19306298],
                  ("ml1-push", 3): [-0.04934168, 0.84663105, 0.0194171]}


@pytest.mark.parametrize("suite", tasks.SUITES)
def test_splits_fixed_and_disjoint(suite):
    train, test = tasks.split(suite)
    n = tasks.num_tasks(suite)
    assert not set(train) & set(test)
    assert sorted(train + test) == list(range(n))
    assert (len(train), len(test)) == ((450, 50) if suite == "ml10" else (45, 5))
    assert tasks.split(suite) == (train, test)
    if suite == "ml10":  # 5 test tasks in each meta-task's block of 50
        per_meta = np.bincount(np.asarray(test) // 50, minlength=10)
        np.testing.assert_array_equal(per_meta, np.full(10, 5))
    else:
        assert test == ML1_TEST[suite]


def test_ml10_meta_tasks_are_table_b8():
    from metaworld.env_dict import ML10_V3

    assert tasks.ML10_META_TASKS == tuple(ML10_V3["train"])
    assert [tasks.env_name("ml10", i) for i in (0, 49, 50, 250, 499)] == [
        "reach-v3", "reach-v3", "push-v3", "button-press-topdown-v3", "basketball-v3"]
    assert [tasks.meta_task("ml10", i) for i in (0, 49, 50, 499)] == [0, 0, 1, 9]


def test_task_params_reproducible():
    suite = tasks.task_suite("ml1-reach")
    assert suite.params.shape == (50, 3) and suite.params.dtype == np.float32
    assert suite.param_names == ("target_x", "target_y", "target_z")
    assert suite.test == ML1_TEST["ml1-reach"]
    assert len(np.unique(suite.params, axis=0)) == 50  # 50 distinct goals
    for (name, index), want in PINNED_TARGETS.items():
        np.testing.assert_allclose(tasks.target(name, index), want, atol=1e-6)
    for index in (0, 31):  # a fresh env of the task has the same target
        env = tasks.make_env("ml1-reach", index)
        env.reset()
        np.testing.assert_allclose(tasks.true_target(env), suite.params[index], atol=1e-6)


def test_observation_hides_the_goal():
    env = tasks.make_env("ml1-push", 3, episode_length=20)
    obs, _ = env.reset()
    assert obs.shape == (tasks.OBSERVATION_SIZE,)
    target = tasks.true_target(env)
    np.testing.assert_allclose(target, PINNED_TARGETS[("ml1-push", 3)], atol=1e-6)
    assert np.linalg.norm(target) > 0.5
    np.testing.assert_array_equal(obs[tasks.GOAL_SLICE], 0.0)
    for _ in range(3):
        obs, *_ = env.step(np.array([0.5, -0.5, 0.2, 1.0], np.float32))
        np.testing.assert_array_equal(obs[-3:], 0.0)
    assert np.any(obs[:36] != 0)  # the rest of the state is there


@pytest.mark.parametrize("suite, index", [("ml1-reach", 50), ("ml1-reach", -1), ("ml10", 500),
                                          ("ml10", 1.5), ("ml1-push", True)])
def test_bad_task_index(suite, index):
    with pytest.raises(ConfigError, match=r"task: .* out of range .* expected an integer in"):
        tasks.env_name(suite, index)


def test_bad_suite():
    with pytest.raises(ConfigError, match=r"'ml2-reach' is not a Meta-World suite; .*'ml10'"):
        tasks.split("ml2-reach")
    with pytest.raises(ConfigError, match=r"'ml1-reech' is not a dataset suite; .*'ml1-reach'"):
        registry.get_suite("ml1-reech")


def test_registry_entries():
    for name in ("ml1-reach", "ml1-push", "ml1-pick-place", "ml10"):
        spec = registry.get_suite(name)
        assert (spec.backend, spec.qualities, spec.trajectories_per_task,
                spec.prompt_trajectories, spec.episode_length, spec.observation_size,
                spec.action_size) == ("process", ("expert",), 100, 5, 500, 39, 4)
    with pytest.raises(ConfigError, match=r"quality: 'random' is not available for 'ml10'"):
        generate("ml10", "random", progress=False)
