"""A contextual task suite (section 2.3): task parameters c_i and the fixed train/test split.

Every chapter 2 problem is a family of MDPs M(c) indexed by a task parameter. A
:class:`TaskSuite` names the family and holds, for tasks 0..n-1, their parameters as one
[n, d] array and the indices of the training and test tasks (table B.6). The parameter is what
the minimalist prompt feeds the decision transformer; the environment carries it in its state
and never in the observation.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxthesis.core.config import ConfigError


@dataclasses.dataclass(frozen=True)
class TaskSuite:
    """Tasks of one family and their split.

    Attributes:
        name: the suite's registry name (``"maze2d"``).
        params: [n_tasks, d] float32 task parameters (maze2d: goal cell (row, col)).
        train: training-task indices, ascending.
        test: test-task indices, ascending.
        param_names: what each of the d numbers means.
    """

    name: str
    params: np.ndarray
    train: tuple[int, ...]
    test: tuple[int, ...]
    param_names: tuple[str, ...]

    def __post_init__(self) -> None:
        params = np.asarray(self.params, np.float32)
        if params.ndim != 2 or params.shape[1] != len(self.param_names):
            raise ConfigError(f"params: expected [n_tasks, {len(self.param_names)}], got "
                              f"{params.shape}")
        n = params.shape[0]
        both = set(self.train) & set(self.test)
        if both:
            raise ConfigError(f"split: task {min(both)} is both a training and a test task")
        if sorted(set(self.train) | set(self.test)) != list(range(n)):
            raise ConfigError(f"split: train and test must cover tasks 0..{n - 1} exactly")
        object.__setattr__(self, "params", params)
        object.__setattr__(self, "train", tuple(sorted(self.train)))
        object.__setattr__(self, "test", tuple(sorted(self.test)))

    @property
    def num_tasks(self) -> int:
        return int(self.params.shape[0])

    def split_of(self, task: int) -> str:
        """``"train"`` or ``"test"``."""
        return "test" if task in self.test else "train"

    def split_array(self) -> np.ndarray:
        """[n_tasks] bool, True for test tasks."""
        mask = np.zeros(self.num_tasks, bool)
        mask[list(self.test)] = True
        return mask
