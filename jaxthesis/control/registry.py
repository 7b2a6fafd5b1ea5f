"""The contextual control suites of chapter 2 by name: their envs, configs and task splits.

``maze2d``, ``cheetah-velocity`` and ``ant-direction``; each env keeps its task parameter in
``state.info["goal"]``. A suite is one ``_SUITES`` entry (config factory, env class, task-suite
factory). Meta-World joins the dataset registry as CPU suites instead.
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
    """The default config of suite ``name``; ConfigError listing the valid names."""
    return _entry(name)[0]()


def make_env(name: str, **overrides: Any) -> Any:
    """Suite ``name``'s env with config ``overrides``; ConfigError names a bad suite or field."""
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
