"""Cheetah-Velocity and Ant-Direction datasets: the committed PPO experts, batched in MJX.

Appendix B.2.3's SAC buffers are not obtainable, so :mod:`jaxthesis.control.experts`'s PPO experts
stand in (table B.7's sizes, 200 steps): ``expert`` (the goal through ``info["goal"]``),
``medium`` (Cheetah: the snapshot nearest a score of 50) and ``random``. Policies sample their
Gaussian, as SAC's buffer did, so episodes of a task differ. The generator version carries each
file's digest, so a resumed generation refuses another expert's tasks.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.control import ant, cheetah, expert_policy
from jaxthesis.control.experts import SUCCESS_DISTANCE, SUCCESS_VELOCITY_ERROR
from jaxthesis.control.registry import make_env
from jaxthesis.core.config import ConfigError
from jaxthesis.datasets.collect import (
    BatchedCollector,
    CollectRequest,
    Policy,
    make_batched_rollout,
    uniform_policy,
)
from jaxthesis.datasets.storage import DatasetError, Episodes
from jaxthesis.rl.env import State

GENERATOR_VERSION = "locomotion-1"
EXPERT_PARAMS_ENV = "JAXTHESIS_EXPERT_PARAMS"
SUITES = ("cheetah-velocity", "ant-direction")
QUALITIES = {"cheetah-velocity": ("expert", "medium", "random"), "ant-direction": ("expert",)}
TRAJECTORIES_PER_TASK = {"cheetah-velocity": 999, "ant-direction": 1000}  # table B.7
PROMPT_TRAJECTORIES = 5  # table B.7
OBSERVATION_SIZE = {"cheetah-velocity": cheetah.OBSERVATION_SIZE,
                    "ant-direction": ant.OBSERVATION_SIZE}
ACTION_SIZE = {"cheetah-velocity": cheetah.ACTION_SIZE, "ant-direction": ant.ACTION_SIZE}
TERMINATES = {"cheetah-velocity": False, "ant-direction": True}
# Episodes per jitted batch by default, evened out over the tasks.
EPISODES_PER_BATCH = {"cpu": 1024}
EPISODES_PER_BATCH_ACCELERATOR = 8192


@dataclasses.dataclass(frozen=True)
class Experts:
    """A suite's loaded policies from ``directory``: ``expert``, and ``medium`` (or None)."""

    suite: str
    directory: Path
    expert: expert_policy.ExpertPolicy
    medium: expert_policy.ExpertPolicy | None


def expert_params_dir() -> Path:
    """``$JAXTHESIS_EXPERT_PARAMS`` if set, else the package's ``control/expert_params``."""
    override = os.environ.get(EXPERT_PARAMS_ENV)
    if override:
        return Path(override)
    return expert_policy.package_path("cheetah-velocity", "expert").parent


def _how_to_get(suite: str, which: str) -> str:
    return (f"train one with `jaxthesis expert --suite {suite}` (a GPU job) and copy "
            f"<run>/expert_params/{suite}_{which}.npz into jaxthesis/control/expert_params/, "
            f"or set {EXPERT_PARAMS_ENV}=<run>/expert_params")


def _load(suite: str, which: str, directory: Path) -> expert_policy.ExpertPolicy:
    path = directory / f"{suite}_{which}.npz"
    if not path.is_file():
        raise DatasetError(f"{path}: no {which} policy for {suite} (the {suite} datasets need "
                           f"it); {_how_to_get(suite, which)}")
    try:
        policy = expert_policy.load_expert_file(path, suite=suite)
    except expert_policy.ExpertError as err:
        raise DatasetError(f"{err}; {_how_to_get(suite, which)}") from err
    quality = policy.meta.get("quality")
    if quality is not None and quality != which:
        raise DatasetError(f"{path}: holds the {quality!r} policy, not the {which!r} one")
    return policy


def load_experts(suite: str, directory: str | Path | None = None) -> Experts:
    """The expert (required) and, for Cheetah-Velocity, the medium policy if its file exists;
    DatasetError, saying which command makes the file, if missing or corrupt.
    """
    if suite not in SUITES:
        raise ConfigError(f"suite: {suite!r}; expected one of {SUITES}")
    directory = expert_params_dir() if directory is None else Path(directory)
    expert = _load(suite, "expert", directory)
    medium = None
    if "medium" in QUALITIES[suite] and (directory / f"{suite}_medium.npz").exists():
        medium = _load(suite, "medium", directory)
    return Experts(suite=suite, directory=directory, expert=expert, medium=medium)


def generator_version(experts: Experts) -> str:
    """``locomotion-1+expert.<12 hex>[.medium.<12 hex>]``: the files' digests name the data."""
    version = f"{GENERATOR_VERSION}+expert.{experts.expert.meta['sha256'][:12]}"
    if experts.medium is not None:
        version += f".medium.{experts.medium.meta['sha256'][:12]}"
    return version


def policy_of(expert: expert_policy.ExpertPolicy) -> Policy:
    """``expert`` as a rollout :class:`~jaxthesis.datasets.collect.Policy`: the goal as state,
    its Gaussian sampled each step.
    """
    params = expert.params  # closure constants: one program per file, as for the maze expert

    def act(goal, obs, key):
        return expert.apply(params, obs, goal, key=key), goal

    return Policy(init=lambda obs, goal, key: goal, act=act)


class HaltAfterDone:
    """``env`` frozen once ``done``, so a terminated ant's NaNs never reach the masked records."""

    def __init__(self, env):
        self.env = env

    def reset(self, key: jax.Array, *, params: jax.Array | None = None) -> State:
        return self.env.reset(key, params=params)

    def step(self, state: State, action: jax.Array) -> State:
        nxt = self.env.step(state, action)
        halted = state.done > 0
        return jax.tree.map(lambda old, new: jnp.where(halted, old, new), state, nxt)


_ROLLOUTS: dict[tuple, tuple] = {}  # (suite, env config, digests) -> (rollout, index)


def _rollout(env, experts: Experts):
    """The shared jitted rollout over (expert, [medium,] random) and the policies' indices."""
    names = ("expert", "medium", "random") if experts.medium is not None else ("expert",
                                                                                 "random")
    key = (experts.suite, env.config, generator_version(experts))
    if key not in _ROLLOUTS:
        learned = {"expert": experts.expert, "medium": experts.medium}
        policies = [policy_of(learned[n]) if n in learned else uniform_policy(env.action_size)
                    for n in names]
        stepped = HaltAfterDone(env) if TERMINATES[experts.suite] else env
        rollout = make_batched_rollout(stepped, policies, env.config.episode_length)
        if len(_ROLLOUTS) >= 4:
            _ROLLOUTS.pop(next(iter(_ROLLOUTS)))
        _ROLLOUTS[key] = (rollout, {n: i for i, n in enumerate(names)})
    return _ROLLOUTS[key]


# --- the expert study's success rule, from stored episodes -------------------------------------
def _valid(episodes: Episodes) -> np.ndarray:
    return np.arange(episodes.rewards.shape[1])[None, :] < episodes.lengths[:, None]


def _control(episodes: Episodes) -> np.ndarray:
    """[N, T] ||clip(a, -1, 1)||^2, the control term as the env computes it."""
    return np.square(np.clip(episodes.actions.astype(np.float64), -1.0, 1.0)).sum(-1)


def velocity_errors(episodes: Episodes, config: cheetah.CheetahConfig) -> np.ndarray:
    """[N, T] |v_x - v_goal| per step, from r = -w_v |v_x - v_goal| - w_c ||a||^2."""
    control = config.ctrl_cost_weight * _control(episodes)
    err = -(episodes.rewards.astype(np.float64) + control) / config.velocity_weight
    return np.where(_valid(episodes), err, 0.0)


def cheetah_success(episodes: Episodes, config: cheetah.CheetahConfig) -> np.ndarray:
    """[N] bool: mean velocity error over the second half at most ``SUCCESS_VELOCITY_ERROR``."""
    late = _valid(episodes) & (np.arange(episodes.rewards.shape[1]) >= episodes.rewards.shape[1]
                               // 2)[None, :]
    mean = (velocity_errors(episodes, config) * late).sum(1) / np.maximum(late.sum(1), 1)
    return mean <= SUCCESS_VELOCITY_ERROR


def ant_progress(episodes: Episodes, config: ant.AntConfig) -> np.ndarray:
    """[N] metres along the goal direction: dt x sum(r - survive + w_c ||a||^2); the contact
    cost (at most 0.042 a step) is unknown from the data and left out.
    """
    dt = config.timestep * config.frame_skip
    forward = (episodes.rewards.astype(np.float64) - config.survive_reward
               + config.ctrl_cost_weight * _control(episodes))
    return dt * np.where(_valid(episodes), forward, 0.0).sum(1)


def ant_success(episodes: Episodes, config: ant.AntConfig) -> np.ndarray:
    """[N] bool: not terminated, and ``SUCCESS_DISTANCE`` along the goal direction."""
    return ~episodes.terminals.any(1) & (ant_progress(episodes, config) >= SUCCESS_DISTANCE)


def _stats_fn(suite: str, config):
    success = cheetah_success if suite == "cheetah-velocity" else ant_success

    def stats(data: Episodes, expert: Episodes, rand: Episodes, param: np.ndarray) -> dict:
        out = {}
        for prefix, episodes in (("", data), ("expert_", expert), ("random_", rand)):
            out[f"{prefix}success"] = float(np.mean(success(episodes, config)))
            out[f"{prefix}length"] = float(np.mean(episodes.lengths))
        span = expert.returns.mean() - rand.returns.mean()
        out["score"] = (float(100 * (data.returns.mean() - rand.returns.mean()) / span)
                        if span != 0 else float("nan"))  # eq. (2.2)
        return out

    return stats


def make_collector(suite: str, experts: Experts, request: CollectRequest,
                   num_tasks: int) -> BatchedCollector:
    """The batched collector for ``request`` over ``num_tasks`` tasks: the fewest batches
    within the episode budget. ConfigError for a quality the suite lacks; DatasetError for
    ``medium`` without a medium file.
    """
    if request.quality not in QUALITIES[suite]:
        raise ConfigError(f"quality: {request.quality!r} is not available for {suite!r}; "
                          f"expected one of {', '.join(repr(q) for q in QUALITIES[suite])}")
    if request.quality == "medium" and experts.medium is None:
        raise DatasetError(f"{experts.directory / f'{suite}_medium.npz'}: no medium policy for "
                           f"{suite}; {_how_to_get(suite, 'medium')}")
    env = make_env(suite, episode_length=request.episode_length)
    rollout, index = _rollout(env, experts)
    per_task = request.episodes + 2 * request.reference_episodes
    budget = EPISODES_PER_BATCH.get(jax.default_backend(), EPISODES_PER_BATCH_ACCELERATOR)
    batches = math.ceil(num_tasks / max(1, budget // per_task))
    return BatchedCollector(
        rollout,
        dataset_policy=index[request.quality],
        expert_policy=index["expert"],
        random_policy=index["random"],
        request=request,
        stats=_stats_fn(suite, env.config),
        default_tasks_per_batch=math.ceil(num_tasks / batches),
    )
