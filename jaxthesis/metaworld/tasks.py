"""Meta-World ML1 (reach, push, pick-place) and ML10 as contextual task suites (section 2.5).

Task i of ML1 is ``metaworld.ML1("<problem>-v3", seed=0).train_tasks[i]``; of ``ml10``, task i % 50
of meta-task i // 50. v3 stands in for table B.8's v2. Test tasks: ``sorted(default_rng(
[SPLIT_SEED, k]).choice(50, 5, replace=False))``. The task parameter is the target position,
which the observation zeroes; only the scripted experts see it.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from jaxthesis.control.suite import TaskSuite
from jaxthesis.core.config import ConfigError

TASK_SEED = 0  # the Meta-World benchmark seed: which 50 goals each environment gets
SPLIT_SEED = 2024  # which 5 of them are test tasks
TASKS_PER_PROBLEM = 50
TEST_TASKS_PER_PROBLEM = 5
EPISODE_LENGTH = 500  # Meta-World's max_path_length
OBSERVATION_SIZE = 39
ACTION_SIZE = 4
GOAL_SLICE = slice(36, 39)  # obs[-3:]: the goal, zero under ML1/ML10
PARAM_NAMES = ("target_x", "target_y", "target_z")

ML1_PROBLEMS = {"ml1-reach": "reach-v3", "ml1-push": "push-v3",
                "ml1-pick-place": "pick-place-v3"}
# table B.8 in its order, v3 names (Meta-World's ML10 train classes, in this order)
ML10_META_TASKS = ("reach-v3", "push-v3", "pick-place-v3", "door-open-v3", "drawer-close-v3",
                   "button-press-topdown-v3", "peg-insert-side-v3", "window-open-v3",
                   "sweep-v3", "basketball-v3")
SUITES = (*ML1_PROBLEMS, "ml10")
# the split's RNG stream per problem: ML1 problems 0..2, ML10 meta-task m at 10 + m
SPLIT_STREAMS = {**{name: k for k, name in enumerate(ML1_PROBLEMS)},
                 **{f"ml10/{name}": 10 + m for m, name in enumerate(ML10_META_TASKS)}}


def import_metaworld() -> Any:
    """The ``metaworld`` module, or an ImportError saying how to install it."""
    try:
        import metaworld
    except ImportError as err:
        raise ImportError(
            "jaxthesis.metaworld needs Meta-World 3.0 on mujoco 3.3.x: "
            "pip install 'jaxthesis[metaworld]'"
        ) from err
    return metaworld


def num_tasks(suite: str) -> int:
    """Tasks in ``suite`` (50, or 500 for ``ml10``); ConfigError listing the valid suites."""
    check_suite(suite)
    return TASKS_PER_PROBLEM * (len(ML10_META_TASKS) if suite == "ml10" else 1)


def check_suite(suite: str) -> None:
    if suite not in SUITES:
        raise ConfigError(f"suite: {suite!r} is not a Meta-World suite; expected one of "
                          f"{', '.join(repr(s) for s in SUITES)}")


def check_task(suite: str, index: int) -> int:
    """``index`` as an int if it names a task of ``suite``, else ConfigError."""
    n = num_tasks(suite)
    integer = isinstance(index, int | np.integer) and not isinstance(index, bool)
    if not integer or not 0 <= int(index) < n:
        raise ConfigError(f"task: {index!r} is out of range for {suite!r}; expected an "
                          f"integer in 0..{n - 1}")
    return int(index)


def env_name(suite: str, index: int) -> str:
    """The Meta-World environment of a task (``"reach-v3"``, ...)."""
    index = check_task(suite, index)
    if suite == "ml10":
        return ML10_META_TASKS[index // TASKS_PER_PROBLEM]
    return ML1_PROBLEMS[suite]


def meta_task(suite: str, index: int) -> int:
    """The ML10 meta-task of a task (its row of table B.8); 0 for ML1 suites."""
    index = check_task(suite, index)
    return index // TASKS_PER_PROBLEM if suite == "ml10" else 0


def _test_of_problem(stream: int) -> list[int]:
    rng = np.random.default_rng([SPLIT_SEED, stream])
    return sorted(int(i) for i in rng.choice(TASKS_PER_PROBLEM, TEST_TASKS_PER_PROBLEM,
                                             replace=False))


def split(suite: str) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(train, test) task indices of ``suite`` (module docstring); needs no Meta-World."""
    if suite == "ml10":
        test = [TASKS_PER_PROBLEM * m + i for m, name in enumerate(ML10_META_TASKS)
                for i in _test_of_problem(SPLIT_STREAMS[f"ml10/{name}"])]
    else:
        check_suite(suite)
        test = _test_of_problem(SPLIT_STREAMS[suite])
    train = [i for i in range(num_tasks(suite)) if i not in set(test)]
    return tuple(train), tuple(test)


@functools.cache
def _benchmark_tasks(suite: str) -> tuple[Any, ...]:
    """Every Meta-World ``Task`` of ``suite`` in index order, built once per process."""
    metaworld = import_metaworld()
    if suite == "ml10":
        tasks = metaworld.ML10(seed=TASK_SEED).train_tasks
        names = [t.env_name for t in tasks]
        expected = [n for n in ML10_META_TASKS for _ in range(TASKS_PER_PROBLEM)]
        if names != expected:  # a Meta-World release that orders its tasks otherwise
            raise RuntimeError("metaworld.ML10's train tasks are not 50 per meta-task in "
                               "table B.8's order; the task indices would change")
        return tuple(tasks)
    return tuple(metaworld.ML1(ML1_PROBLEMS[suite], seed=TASK_SEED).train_tasks)


def metaworld_task(suite: str, index: int) -> Any:
    """The Meta-World ``Task`` (env name, pickled rand_vec, partially observable) of a task."""
    index = check_task(suite, index)
    return _benchmark_tasks(suite)[index]


def env_from_task(task: Any, *, episode_length: int = EPISODE_LENGTH) -> Any:
    """A fresh CPU env with ``task`` set, its time limit ``episode_length`` (<= 500)."""
    if not 1 <= episode_length <= EPISODE_LENGTH:
        raise ConfigError(f"episode_length: {episode_length} is out of range; expected "
                          f"1..{EPISODE_LENGTH}")
    metaworld = import_metaworld()
    env = metaworld.env_dict.ALL_V3_ENVIRONMENTS[task.env_name]()
    env.set_task(task)
    env.max_path_length = episode_length
    return env


def make_env(suite: str, index: int, *, episode_length: int = EPISODE_LENGTH) -> Any:
    """A fresh CPU env of task ``index`` of ``suite`` (goal hidden in its observation)."""
    return env_from_task(metaworld_task(suite, index), episode_length=episode_length)


def true_target(env: Any) -> np.ndarray:
    """[3] float64: the env's target position now (what ``obs[-3:]`` would hold unmasked)."""
    return np.array(env._get_pos_goal(), np.float64)


@functools.cache
def _targets(suite: str) -> np.ndarray:
    out = np.zeros((num_tasks(suite), 3), np.float32)
    envs: dict[str, Any] = {}
    for index, task in enumerate(_benchmark_tasks(suite)):
        if task.env_name not in envs:  # one env per environment class, re-tasked
            envs[task.env_name] = env_from_task(task)
        env = envs[task.env_name]
        env.set_task(task)
        env.reset()
        out[index] = true_target(env)
    for env in envs.values():
        env.close()
    out.setflags(write=False)
    return out


def target(suite: str, index: int) -> np.ndarray:
    """[3] float32 target position of a task: its task parameter."""
    index = check_task(suite, index)
    return _targets(suite)[index].copy()


def task_suite(suite: str) -> TaskSuite:
    """The :class:`TaskSuite` of ``suite``: params [n, 3] target positions, the fixed split."""
    train, test = split(suite)
    return TaskSuite(name=suite, params=np.array(_targets(suite)), train=train, test=test,
                     param_names=PARAM_NAMES)
