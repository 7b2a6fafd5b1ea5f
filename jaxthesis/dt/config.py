"""``DTConfig``: one suite, one or more prompt methods, several seeds (tables B.9-B.11).

Members are methods x seeds and train as one vmapped program: the model holds the union of the
methods' prompt parts and each member masks the parts its method lacks (exactly that method;
:mod:`jaxthesis.dt.model`). Unset fields take the dissertation's per-suite values.
"""

from __future__ import annotations

import dataclasses

from jaxthesis.core.config import ConfigError, param
from jaxthesis.datasets.registry import QUALITIES
from jaxthesis.dt.data import TARGETS
from jaxthesis.dt.model import COMPUTE_DTYPES, METHODS, TASK_EMBEDDINGS

METAWORLD_SUITES = ("ml1-reach", "ml1-push", "ml1-pick-place", "ml10")
MJX_SUITES = ("maze2d", "cheetah-velocity", "ant-direction")
SUITES = MJX_SUITES + METAWORLD_SUITES
# Table B.10: learned prompt length n (Task-Learned-DT, Pure-Learned-DT).
LEARNED_TOKENS = {"cheetah-velocity": 15, "ant-direction": 15, "ml1-pick-place": 15,
                  "ml1-reach": 30, "ml1-push": 30, "ml10": 30, "maze2d": 30}
# Table B.11: Trajectory-DT's (J episodes, H steps).
TRAJECTORY_PROMPT = {"cheetah-velocity": (1, 5), "ant-direction": (1, 5)}
DEFAULT_TRAJECTORY_PROMPT = (1, 2)
LEARNED_METHODS = ("pure-learned", "task-learned")


@dataclasses.dataclass(frozen=True)
class DTConfig:
    """Options of ``jaxthesis dt``: train and evaluate prompt methods on one suite."""

    suite: str = param("maze2d", "the task suite (table B.6)", choices=SUITES)
    methods: tuple[str, ...] = param(
        ("task-learned",), "prompt methods, trained together as one vmapped program",
        choices=METHODS, unique=True)
    prompt_length: int | None = param(
        None, "learned prompt tokens per token type n (unset: table B.10's for the suite)",
        low=0)
    seeds: tuple[int, ...] = param((1, 6, 8), "random seeds (table B.9: 1 6 8)", low=0,
                                   unique=True)
    quality: str = param("expert", "dataset quality (table B.2)", choices=QUALITIES)
    data_dir: str = param("data", "where datasets live: DATA_DIR/<suite>/<quality>/")
    train_episodes: int | None = param(
        None, "use each training task's first this many episodes (unset: all)", low=1)
    iterations: int | None = param(
        None, "training iterations (unset: table B.9's 6000, 15500 for ml10)", low=1)
    steps_per_iteration: int = param(10, "gradient steps per iteration (table B.9)", low=1)
    batch_per_task: int = param(16, "segments per training task per step (table B.9)", low=1)
    context: int = param(20, "context length K (table B.9)", low=1)
    layers: int = param(3, "transformer blocks (table B.9)", low=1)
    heads: int = param(1, "attention heads (table B.9)", low=1)
    width: int = param(128, "embedding size; the MLP is 4x wider (table B.9)", low=1)
    dropout: float = param(0.1, "dropout (table B.9)", low=0, high=1, high_inclusive=False)
    learning_rate: float | None = param(
        None, "peak AdamW learning rate (unset: 1e-3 for a 30-token learned prompt, else 1e-4)",
        low=0, low_inclusive=False)
    weight_decay: float = param(1e-4, "AdamW weight decay (table B.9)", low=0)
    warmup_steps: int = param(10_000, "linear learning-rate warmup steps (table B.9)", low=0)
    grad_clip: float = param(0.25, "global gradient-norm clip (Prompt-DT's code; the "
                             "dissertation gives none)", low=0, low_inclusive=False)
    prompt_episodes: int | None = param(
        None, "Trajectory-DT: prompt episodes J (unset: table B.11's)", low=1)
    prompt_steps: int | None = param(
        None, "Trajectory-DT: steps per prompt segment H (unset: table B.11's)", low=1)
    prompt_crop: str = param(
        "last", "Trajectory-DT: the H steps before an episode's end, or a random window",
        choices=("last", "random"))
    task_embedding: str = param(
        "mlp", "how c becomes a token: the author's Task-DT MLP, or one linear layer (which "
        "saturates on Cheetah-Velocity's fast goals: docs/chapter2.md)", choices=TASK_EMBEDDINGS)
    return_scale: float | None = param(
        None, "divide returns-to-go by this (unset: Prompt-DT's per suite)", low=0,
        low_inclusive=False)
    target_return: str = param(
        "auto", "target return G_i: highest dataset return, or the expert reference mean "
        "(auto: the first for expert data, else the second)", choices=TARGETS)
    delayed_rewards: bool = param(False, "delayed (sparse) returns, table B.3")
    eval_every: int = param(
        500, "evaluate (and checkpoint) every this many iterations: the curves' spacing", low=1)
    eval_episodes: int = param(20, "evaluation episodes per task (table B.9)", low=1)
    eval_horizon: int | None = param(
        None, "steps per evaluation episode (unset: the dataset's episode length)", low=1)
    eval_train_tasks: bool = param(True, "also evaluate the seen training tasks (table B.4)")
    train_eval_every: int | None = param(
        None, "evaluate the seen training tasks only every this many iterations, a multiple of "
        "eval_every that divides iterations (unset: at every evaluation); Meta-World's CPU "
        "episodes make them most of a run's time", low=1)
    data_parallel: bool = param(False, "split each step's segments over every visible device "
                                "(members then run on every device together); the batch, "
                                "batch_per_task x training tasks, must divide the device count")
    compute_dtype: str = param(
        "float32", "activations' dtype: the paper's float32, or bfloat16 mixed precision "
        "(parameters, AdamW moments, softmax, LayerNorm statistics and the head stay float32)",
        choices=COMPUTE_DTYPES)
    microbatches: int = param(
        1, "compute each step's gradient in this many sequential pieces of the batch (the same "
        "gradient, ~1/m of the activation memory); the batch must divide by it", low=1)

    # --- derived values ---------------------------------------------------------------------
    @property
    def num_iterations(self) -> int:
        if self.iterations is not None:
            return self.iterations
        return 15_500 if self.suite == "ml10" else 6_000

    @property
    def learned_tokens(self) -> int:
        """n: the learned prompt length of the learned methods."""
        return LEARNED_TOKENS[self.suite] if self.prompt_length is None else self.prompt_length

    @property
    def trajectory_prompt(self) -> tuple[int, int]:
        """(J, H) of Trajectory-DT."""
        j, h = TRAJECTORY_PROMPT.get(self.suite, DEFAULT_TRAJECTORY_PROMPT)
        return (self.prompt_episodes or j, self.prompt_steps or h)

    def learning_rate_of(self, method: str) -> float:
        """Table B.9: 1e-3 when the learned prompt has 30 tokens, else 1e-4.

        Only the methods with a learned prompt have one, so only they get 1e-3; the author's
        ML10 configs agree (``goal_learned_prompt`` at 1e-3, ``goal_prompt`` at 1e-4).
        """
        if self.learning_rate is not None:
            return self.learning_rate
        return 1e-3 if method in LEARNED_METHODS and self.learned_tokens == 30 else 1e-4

    def check(self) -> None:
        if self.width % self.heads:
            raise ConfigError(f"width: {self.width} is not a multiple of heads = {self.heads}")
        if self.num_iterations % self.eval_every:
            raise ConfigError(f"eval_every: {self.eval_every} does not divide iterations = "
                              f"{self.num_iterations}")
        if self.train_eval_every is not None:
            if not self.eval_train_tasks:
                raise ConfigError(f"train_eval_every: {self.train_eval_every} with "
                                  "eval_train_tasks off; expected unset (no seen tasks are "
                                  "evaluated)")
            if self.train_eval_every % self.eval_every or (
                    self.num_iterations % self.train_eval_every):
                raise ConfigError(
                    f"train_eval_every: {self.train_eval_every}; expected a multiple of "
                    f"eval_every = {self.eval_every} that divides iterations = "
                    f"{self.num_iterations}")
        if self.learned_tokens == 0 and "pure-learned" in self.methods:
            raise ConfigError("prompt_length: 0 leaves pure-learned with no prompt at all; "
                              "expected >= 1 (or drop pure-learned)")
