"""The contextual control suites of chapter 2 by name: their envs, configs and task splits.

    env = make_env("maze2d")                  # a Maze2D with default_config()
    suite = task_suite("maze2d")              # params [26, 2], train (21) / test (5) indices

Registered: ``maze2d`` (:mod:`jaxthesis.control.maze2d`), ``cheetah-velocity``
(:mod:`jaxthesis.control.cheetah`: gym's half-cheetah in MJX, 40 goal velocities
``linspace(0.075, 3, 40)``, test tasks 2, 7, 15, 23, 26) and ``ant-direction``
(:mod:`jaxthesis.control.ant`: gym's ant in MJX, 50 directions of which 0.245, 1.778, 0.904,
3.569 and 4.142 rad are the test tasks). Each env keeps its task parameter in
``state.info["goal"]``. Another suite slots in by adding one entry to ``_SUITES`` (a config
factory, an env class taking the config, and a task-suite factory).

Meta-World ML1/ML10 are not MJX tasks: they live in ``jaxthesis.metaworld`` with their own
  :class:`~jaxthesis.control.suite.TaskSuite` and join the dataset registry
  (:mod:`jaxthesis.datasets.registry`) as CPU suites.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from jaxthesis.control import ant, cheetah, maze2d
from jaxthesis.control.suite import TaskSuite
from jaxthesis.core.config import ConfigError, validate


def _maze2d_suite() -> TaskSuite:
    return TaskSuite(name="maze2d", params=maze2d.free_cells().astype(np.float32),
                     train=maze2d.TRAIN_TASKS, test=maze2d.TEST_TASKS,
                     param_names=("goal_row", "goal_col"))


def _cheetah_suite() -> TaskSuite:
    return TaskSuite(name="cheetah-velocity", params=cheetah.goals(), train=cheetah.TRAIN_TASKS,
                     test=cheetah.TEST_TASKS, param_names=("goal_velocity",))


def _ant_suite() -> TaskSuite:
    return TaskSuite(name="ant-direction", params=ant.goals(), train=ant.TRAIN_TASKS,
                     test=ant.TEST_TASKS, param_names=("goal_direction",))


_SUITES: dict[str, tuple[Callable[[], Any], Callable[..., Any], Callable[[], TaskSuite]]] = {
    "maze2d": (maze2d.default_config, maze2d.Maze2D, _maze2d_suite),
    "cheetah-velocity": (cheetah.default_config, cheetah.CheetahVelocity, _cheetah_suite),
    "ant-direction": (ant.default_config, ant.AntDirection, _ant_suite),
}
SUITE_NAMES = tuple(_SUITES)


def _entry(name: str):
    if name not in _SUITES:
        raise ConfigError(f"suite: {name!r} is not a control suite; expected one of "
                          f"{', '.join(repr(n) for n in SUITE_NAMES)}")
    return _SUITES[name]


def get_default_config(name: str) -> Any:
    """The default config of suite ``name``.

    Raises:
        ConfigError: for an unknown name, listing the valid ones.
    """
    return _entry(name)[0]()


def make_env(name: str, **overrides: Any) -> Any:
    """Builds suite ``name``'s env with config fields replaced by ``overrides``.

    Raises:
        ConfigError: naming the unknown suite, the unknown field or the bad value.
    """
    config = get_default_config(name)
    fields = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ConfigError(f"{unknown[0]}: not a field of the {name!r} suite; expected one of "
                          f"{', '.join(sorted(fields))}")
    return _entry(name)[1](validate(dataclasses.replace(config, **overrides)))


def task_suite(name: str) -> TaskSuite:
    """Suite ``name``'s task parameters and train/test split."""
    return _entry(name)[2]()
