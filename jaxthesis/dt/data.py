"""A suite's offline data as padded device arrays, and the segment sampling of Algorithm 1.

:func:`suite_data` builds host :class:`SuiteData`; training reads one :class:`Episodes` pytree
[tasks, episodes, T, ...] on the device, sampled inside ``jit``. The choices the dissertation
leaves open (normalisation, return scale, crops, target return) are docs/chapter2.md's
"Departures". Delayed rewards (table B.3): every return-to-go is the episode's total.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxthesis.datasets.dataset import Dataset
from jaxthesis.dt.model import Segment

# Prompt-DT's reward scales (prompt_utils.gen_env); Maze2D: its episode length (max return).
RETURN_SCALES = {"cheetah-velocity": 500.0, "ant-direction": 500.0, "ml1-reach": 650.0,
                 "ml1-push": 650.0, "ml1-pick-place": 650.0, "ml10": 650.0, "maze2d": 600.0}
TARGETS = ("auto", "dataset-max", "expert-mean")


@struct.dataclass
class Episodes:
    """Padded episodes of several tasks: ``states`` [n, N, T, state_dim] (normalised, zero
    after the end), ``actions``, ``returns`` [n, N, T] (scaled returns-to-go), ``lengths`` [n, N].
    """

    states: jax.Array
    actions: jax.Array
    returns: jax.Array
    lengths: jax.Array

    def take(self, tasks) -> Episodes:
        """The rows of ``tasks`` (host or device arrays alike)."""
        return jax.tree.map(lambda x: x[np.asarray(tasks)], self)


@dataclasses.dataclass(frozen=True)
class SuiteData:
    """Everything training and evaluation need from one dataset (host arrays).

    Attributes:
        train_tasks, test_tasks: task indices (table B.6), less ``dropped_tasks``.
        params: [n_tasks, d] task parameters c.
        train: [n_train, N, T, ...] the training tasks' episodes.
        prompts: [n_tasks, N_prompt, T, ...] every task's prompt episodes.
        state_mean, state_std: [state_dim] from the training tasks only.
        targets: [n_tasks] target return G_i (unscaled) of Algorithm 2.
        expert_returns, random_returns: [n_tasks] the 100 and 0 of eq. (2.2).
    """

    suite: str
    quality: str
    train_tasks: tuple[int, ...]
    test_tasks: tuple[int, ...]
    dropped_tasks: tuple[int, ...]
    params: np.ndarray
    train: Episodes
    prompts: Episodes
    state_mean: np.ndarray
    state_std: np.ndarray
    return_scale: float
    targets: np.ndarray
    expert_returns: np.ndarray
    random_returns: np.ndarray
    episode_length: int
    delayed: bool

    @property
    def state_dim(self) -> int:
        return int(self.train.states.shape[-1])

    @property
    def act_dim(self) -> int:
        return int(self.train.actions.shape[-1])

    @property
    def task_dim(self) -> int:
        return int(self.params.shape[-1])

    @property
    def prompt_episodes(self) -> int:
        return int(self.prompts.lengths.shape[1])


def returns_to_go(rewards: np.ndarray) -> np.ndarray:
    """[..., T] rewards (zero-padded) -> [..., T] float32 R_t = sum_{i >= t} r_i."""
    rewards = np.asarray(rewards, np.float64)
    return np.flip(np.cumsum(np.flip(rewards, -1), -1), -1).astype(np.float32)


def _stack(tasks, select, mean, std, scale, delayed) -> Episodes:
    eps = [select(t) for t in tasks]
    n_max = max(len(e.lengths) for e in eps)
    if any(len(e.lengths) != n_max for e in eps):
        raise ValueError("every task must hold the same number of episodes")
    lengths = np.stack([e.lengths for e in eps]).astype(np.int32)
    steps = np.arange(eps[0].rewards.shape[-1])
    valid = steps[None, None, :] < lengths[..., None]
    states = np.stack([e.observations for e in eps])
    states = np.where(valid[..., None], (states - mean) / std, 0.0).astype(np.float32)
    rewards = np.stack([e.rewards for e in eps])
    if delayed:
        rtg = np.where(valid, rewards.sum(-1, keepdims=True), 0.0).astype(np.float32)
    else:
        rtg = returns_to_go(rewards)
    return Episodes(states=states, actions=np.stack([e.actions for e in eps]),
                    returns=rtg / np.float32(scale), lengths=lengths)


def resolve_target(target: str, quality: str) -> str:
    """``dataset-max`` or ``expert-mean``: what ``auto`` means for data of ``quality``."""
    if target != "auto":
        return target
    return "dataset-max" if quality == "expert" else "expert-mean"


def suite_data(dataset: Dataset, *, return_scale: float | None = None, target: str = "auto",
               delayed: bool = False, train_episodes: int | None = None) -> SuiteData:
    """Builds :class:`SuiteData` from a fully loaded dataset.

    Args:
        return_scale: default :data:`RETURN_SCALES`, else the training episodes' largest |return|.
        target: ``auto`` (``dataset-max`` for expert data, else ``expert-mean``), ``dataset-max`` or
            ``expert-mean`` (docs/chapter2.md).
        delayed: returns-to-go from delayed rewards (table B.3).
        train_episodes: keep only each training task's first this many episodes.
    """
    if target not in TARGETS:
        raise ValueError(f"target: {target!r}; expected one of {TARGETS}")
    by_index = {t.index: t for t in dataset.tasks}
    all_tasks = [by_index[i] for i in range(len(by_index))]
    dropped = dataset.dropped_indices
    train_tasks = tuple(i for i in dataset.train_indices if i not in dropped)
    test_tasks = tuple(i for i in dataset.test_indices if i not in dropped)
    if not train_tasks or not test_tasks:
        raise ValueError(f"{dataset.path}: its expert failed on every "
                         f"{'training' if not train_tasks else 'test'} task (dropped tasks "
                         f"{list(dropped)}); regenerate it or use another suite")
    train = [by_index[i] for i in train_tasks]
    def training(task):
        eps = task.train_episodes()
        if train_episodes is None:
            return eps
        return type(eps)(**{f.name: getattr(eps, f.name)[:train_episodes]
                            for f in dataclasses.fields(eps)})

    seen = [training(t) for t in train]
    valid = np.concatenate([np.arange(e.rewards.shape[1])[None] < e.lengths[:, None]
                            for e in seen])
    obs = np.concatenate([e.observations for e in seen])[valid]  # [steps, state_dim]
    mean = obs.mean(0).astype(np.float32)
    std = (obs.std(0) + 1e-6).astype(np.float32)
    if return_scale is None:
        return_scale = RETURN_SCALES.get(dataset.suite)
    if return_scale is None:
        return_scale = float(max(np.abs(e.returns).max() for e in seen)) or 1.0
    if resolve_target(target, dataset.quality) == "dataset-max":
        targets = np.array([t.episodes.returns.max() for t in all_tasks], np.float32)
    else:
        targets = np.array([t.expert_return for t in all_tasks], np.float32)
    args = (mean, std, return_scale, delayed)
    return SuiteData(
        suite=dataset.suite, quality=dataset.quality, train_tasks=train_tasks,
        test_tasks=test_tasks, dropped_tasks=dropped, params=dataset.params,
        train=_stack(train, training, *args),
        prompts=_stack(all_tasks, lambda t: t.prompt_episodes(), *args),
        state_mean=mean, state_std=std, return_scale=float(return_scale), targets=targets,
        expert_returns=np.array([t.expert_return for t in all_tasks], np.float32),
        random_returns=np.array([t.random_return for t in all_tasks], np.float32),
        episode_length=int(dataset.manifest["episode_length"]), delayed=delayed)


def _window(episodes: Episodes, task: jax.Array, episode: jax.Array, start: jax.Array,
            steps: int) -> Segment:
    """Left-padded ``steps``-step windows from ``start``, cut at each episode's end; the
    int arrays ``task``, ``episode``, ``start`` share a shape [...].
    """
    horizon = episodes.states.shape[2]
    length = episodes.lengths[task, episode]
    count = jnp.minimum(steps, length - start)  # valid steps in the window (>= 1)
    j = jnp.arange(steps)
    time = start[..., None] - (steps - count)[..., None] + j  # right-aligned
    valid = j >= (steps - count)[..., None]
    index = (task[..., None], episode[..., None], jnp.clip(time, 0, horizon - 1))
    on = valid.astype(jnp.float32)
    return Segment(states=episodes.states[index] * on[..., None],
                   actions=episodes.actions[index] * on[..., None],
                   returns=episodes.returns[index] * on, timesteps=jnp.where(valid, time, 0),
                   mask=valid)


def sample_segments(episodes: Episodes, key: jax.Array, per_task: int,
                    context: int) -> tuple[Segment, jax.Array]:
    """Algorithm 1's batch: (Segment [n * per_task, K, ...], task row [n * per_task])."""
    n, n_episodes = episodes.lengths.shape
    key_episode, key_start = jax.random.split(key)
    logits = jnp.log(episodes.lengths.astype(jnp.float32))  # p ~ episode length
    episode = jax.random.categorical(key_episode, logits, axis=-1, shape=(per_task, n)).T
    task = jnp.broadcast_to(jnp.arange(n)[:, None], (n, per_task))
    length = episodes.lengths[task, episode]
    start = jnp.floor(jax.random.uniform(key_start, (n, per_task)) * length).astype(jnp.int32)
    start = jnp.minimum(start, length - 1)
    seg = _window(episodes, task.reshape(-1), episode.reshape(-1), start.reshape(-1), context)
    return seg, task.reshape(-1).astype(jnp.int32)


def sample_prompts(prompts: Episodes, key: jax.Array, task: jax.Array, *, episodes: int,
                   steps: int, crop: str = "last") -> Segment:
    """Trajectory-DT prompts: for each row of ``task`` [B], J = ``episodes`` segments of
    H = ``steps`` steps from that task's prompt episodes, concatenated: Segment [B, J H]."""
    b = task.shape[0]
    key_episode, key_start = jax.random.split(key)
    episode = jax.random.randint(key_episode, (b, episodes), 0, prompts.lengths.shape[1])
    rows = jnp.broadcast_to(task[:, None], (b, episodes))
    length = prompts.lengths[rows, episode]
    if crop == "last":
        start = jnp.maximum(length - steps - 1, 0)  # Prompt-DT's ``last_few``
    else:
        start = jnp.floor(jax.random.uniform(key_start, (b, episodes)) * length)
        start = jnp.minimum(start.astype(jnp.int32), length - 1)
    seg = _window(prompts, rows, episode, start, steps)  # [B, J, H, ...]
    return jax.tree.map(lambda x: x.reshape(b, episodes * steps, *x.shape[3:]), seg)
