"""The config of ``jaxthesis reachability`` (chapter 3). Symbols follow the dissertation."""

from __future__ import annotations

import dataclasses

from jaxthesis.core.config import ConfigError, param
from jaxthesis.reachability.exact import NEGATIVE_DISTRIBUTIONS
from jaxthesis.reachability.gridworld import LAYOUT_NAMES, get_layout

INPUT_FEATURES = ("coords", "fourier", "onehot")


@dataclasses.dataclass(frozen=True)
class ReachabilityConfig:
    """Training and analysis of the reachability embeddings. List fields are sweep axes: the
    run trains their full product (times ``seeds``) as one vmapped program; the first value of
    each list is the headline member reported at the top of ``metrics.json``."""

    layout: str = param("four_rooms", "gridworld layout (figure 3.1)", choices=LAYOUT_NAMES)
    start: tuple[int, ...] | None = param(
        None, "start state s_0 as ROW COL; default: the layout's 'S'")
    T: int = param(153_600, "steps per random walk (figure 3.4 uses one walk of 153,600)",
                   low=2)
    N: int = param(1, "number of random walks, all from s_0", low=1)
    C: tuple[int, ...] = param((64, 16, 1), "look-ahead steps of C-step reachability", low=1,
                               unique=True)
    negatives: tuple[str, ...] = param(
        ("px", "py", "uniform"), "negative distributions P_n: P_X, P_Y or uniform U",
        choices=NEGATIVE_DISTRIBUTIONS, unique=True)
    K: tuple[float, ...] = param((1.0,), "ratio of negative to positive samples", low=0,
                                 low_inclusive=False, unique=True)
    temperature: tuple[float, ...] = param(
        (1.0,), "tau: logits are cosine / tau; 1 is the dissertation's plain cosine", low=0,
        low_inclusive=False, unique=True)
    learn_temperature: bool = param(False, "learn tau, starting from the value given")
    symmetric: bool = param(False, "one encoder for X and Y, the undirected variant (eq. 3.13)")
    seeds: tuple[int, ...] = param((0,), "random seeds; each gets its own walks", low=0,
                                   unique=True)
    inputs: str = param(
        "coords", "the encoders' input: (row, col) scaled to [-1, 1] (the seed's 2-D locations), "
        "those plus Fourier features of them, or a one-hot cell", choices=INPUT_FEATURES)
    fourier_bands: int = param(4, "Fourier bands L of --inputs fourier: sin and cos of "
                               "2^l pi x for l < L", low=1)
    hidden: int = param(256, "width of each encoder's hidden layers", low=1)
    layers: int = param(2, "hidden layers per encoder", low=1)
    features: int = param(64, "embedding size (R^64 in section 3.8)", low=1)
    batch_size: int = param(1024, "positive pairs per gradient step", low=1)
    num_negatives: int = param(1, "negatives drawn per positive pair (K weights them)", low=1)
    learning_rate: float = param(1e-3, "Adam learning rate", low=0, low_inclusive=False)
    steps: int = param(6000, "gradient steps", low=1)
    steps_per_chunk: int = param(500, "gradient steps per jitted chunk (progress, checkpoints)",
                                 low=1)
    references: int = param(4, "reference states r for d_r, subgoals and their averages", low=1)
    min_samples: int | None = param(
        None, "DBSCAN min_samples; unset: min(2C(C+1), 12), the cells within C moves of a room "
        "cell (itself aside) up to 12, more than a passage with what hangs off it (Nail's shaft, "
        "5 cells; Flask's neck and mouth, 8), fewer than half the smallest room (25)", low=2)
    eps_mads: float | None = param(
        None, "DBSCAN eps = median + this many robust std devs of the cells' k-NN distance; "
        "unset: 1.5 with min_samples 12 or more, else 2", low=0)
    plan_goals: int = param(8, "goal cells for the planning evaluation", low=1)

    def check(self) -> None:
        layout = get_layout(self.layout)
        if self.start is not None:
            if len(self.start) != 2:
                raise ConfigError(f"start: expected ROW COL, got {self.start!r}")
            layout.with_start((self.start[0], self.start[1]))
        for value in self.C:
            if value >= self.T:
                raise ConfigError(f"C: {value} must be smaller than T = {self.T}")
        if self.steps % self.steps_per_chunk:
            raise ConfigError(f"steps: {self.steps} must be a multiple of steps_per_chunk = "
                              f"{self.steps_per_chunk}")
        free = len(layout.cells)
        if self.min_samples is not None and self.min_samples > free:
            raise ConfigError(f"min_samples: {self.min_samples} is more than the {free} free "
                              f"cells of {self.layout}")
        if self.references > free or self.plan_goals > free:
            raise ConfigError(f"references/plan_goals: at most {free}, the free cells of "
                              f"{self.layout}")
