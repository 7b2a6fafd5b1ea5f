"""The dataset suites by name: what each generates and how (``jaxthesis data make SUITE``).

A :class:`DatasetSuite`'s collector is ``batched`` (MJX: one jitted rollout over tasks x
episodes: ``maze2d``, ``cheetah-velocity``, ``ant-direction``) or ``process`` (CPU: a module-level
``collect_task`` over a spawned pool: ``toy-reach`` and the Meta-World suites). Listing names
needs neither Meta-World nor the expert files.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

from jaxthesis.control.suite import TaskSuite
from jaxthesis.core.config import ConfigError

BACKENDS = ("batched", "process")


@dataclasses.dataclass(frozen=True)
class DatasetSuite:
    """How to generate one suite's datasets.

    Attributes:
        trajectories_per_task, prompt_trajectories: table B.7's sizes.
        episode_length: the time limit T.
        generator_version: bumped whenever the same settings would produce other data.
        backend: ``"batched"`` or ``"process"`` (module docstring).
        make_collector: batched: ``(request, num_tasks) -> BatchedCollector``.
        collect_task: process: ``(task, param, request) -> TaskRollouts``.
    """

    name: str
    task_suite: Callable[[], TaskSuite]
    qualities: tuple[str, ...]
    trajectories_per_task: int
    prompt_trajectories: int
    episode_length: int
    observation_size: int
    action_size: int
    generator_version: str
    backend: str
    make_collector: Callable[[Any, int], Any] | None = None
    collect_task: Callable[..., Any] | None = None

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"backend: {self.backend!r}; expected one of {BACKENDS}")
        need = "make_collector" if self.backend == "batched" else "collect_task"
        if getattr(self, need) is None:
            raise ConfigError(f"{need}: a {self.backend} suite needs one")


def _maze2d() -> DatasetSuite:
    from jaxthesis.control import maze2d as env_lib
    from jaxthesis.control.registry import task_suite
    from jaxthesis.datasets import maze2d

    return DatasetSuite(
        name="maze2d", task_suite=lambda: task_suite("maze2d"), qualities=maze2d.QUALITIES,
        trajectories_per_task=100, prompt_trajectories=5, episode_length=600,
        observation_size=env_lib.OBSERVATION_SIZE, action_size=env_lib.ACTION_SIZE,
        generator_version=maze2d.GENERATOR_VERSION, backend="batched",
        make_collector=maze2d.make_collector)


def _toy_reach() -> DatasetSuite:
    from jaxthesis.datasets import toy

    return DatasetSuite(
        name="toy-reach", task_suite=toy.task_suite, qualities=toy.QUALITIES,
        trajectories_per_task=20, prompt_trajectories=2, episode_length=toy.EPISODE_LENGTH,
        observation_size=1, action_size=1, generator_version=toy.GENERATOR_VERSION,
        backend="process", collect_task=toy.collect_task)


def _locomotion(name: str) -> DatasetSuite:
    from jaxthesis.control.registry import get_default_config, task_suite
    from jaxthesis.datasets import locomotion

    experts = locomotion.load_experts(name)
    return DatasetSuite(
        name=name, task_suite=functools.partial(task_suite, name),
        qualities=locomotion.QUALITIES[name],
        trajectories_per_task=locomotion.TRAJECTORIES_PER_TASK[name],
        prompt_trajectories=locomotion.PROMPT_TRAJECTORIES,
        episode_length=get_default_config(name).episode_length,
        observation_size=locomotion.OBSERVATION_SIZE[name],
        action_size=locomotion.ACTION_SIZE[name],
        generator_version=locomotion.generator_version(experts), backend="batched",
        make_collector=functools.partial(locomotion.make_collector, name, experts))


def _metaworld(name: str) -> DatasetSuite:
    from jaxthesis.metaworld import collect, tasks

    return DatasetSuite(
        name=name, task_suite=functools.partial(tasks.task_suite, name),
        qualities=collect.QUALITIES, trajectories_per_task=100, prompt_trajectories=5,
        episode_length=tasks.EPISODE_LENGTH, observation_size=tasks.OBSERVATION_SIZE,
        action_size=tasks.ACTION_SIZE, generator_version=collect.GENERATOR_VERSION,
        backend="process", collect_task=functools.partial(collect.collect_task, name))


# name -> factory (imports happen on use, so listing names needs neither MuJoCo nor JAX)
_SUITES: dict[str, Callable[[], DatasetSuite]] = {
    "maze2d": _maze2d,
    "toy-reach": _toy_reach,
    **{name: functools.partial(_locomotion, name)
       for name in ("cheetah-velocity", "ant-direction")},
    **{name: functools.partial(_metaworld, name)
       for name in ("ml1-reach", "ml1-push", "ml1-pick-place", "ml10")},
}
SUITE_NAMES = tuple(_SUITES)
QUALITIES = ("expert", "medium", "random")


def get_suite(name: str) -> DatasetSuite:
    """The dataset suite ``name``; ConfigError listing the valid ones."""
    if name not in _SUITES:
        raise ConfigError(f"suite: {name!r} is not a dataset suite; expected one of "
                          f"{', '.join(repr(n) for n in SUITE_NAMES)}")
    return _SUITES[name]()
