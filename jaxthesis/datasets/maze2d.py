"""The Maze2D-medium datasets: D4RL's waypoint expert or a uniform policy, batched in MJX.

Appendix B.2.3 and table B.7 (100 + 5 prompt trajectories a task); ``expert`` or ``random``. A
task's record holds the success rates (final position within 0.5) of its dataset and reference
episodes.
"""

from __future__ import annotations

import functools

import jax
import numpy as np

from jaxthesis.control.maze2d import ACTION_SIZE, Maze2D, Maze2DConfig
from jaxthesis.control.maze_expert import WaypointExpert
from jaxthesis.datasets.collect import (
    BatchedCollector,
    CollectRequest,
    Policy,
    episodes_from_rollout,
    make_batched_rollout,
    uniform_policy,
)
from jaxthesis.datasets.storage import Episodes

GENERATOR_VERSION = "maze2d-1"
QUALITIES = ("expert", "random")
_POLICY_INDEX = {"expert": 0, "random": 1}
# Episodes per jitted batch: all 26 tasks at once on an accelerator, 3 tasks on a CPU.
EPISODES_PER_BATCH = {"cpu": 1024}
EPISODES_PER_BATCH_ACCELERATOR = 8192


def expert_policy(expert: WaypointExpert | None = None) -> Policy:
    """The waypoint expert as a :class:`~jaxthesis.datasets.collect.Policy` (reads the goal)."""
    expert = expert if expert is not None else WaypointExpert()

    def act(pstate, obs, key):
        return expert.act(pstate, obs)

    return Policy(init=lambda obs, goal, key: expert.init(obs, goal, key), act=act)


@functools.lru_cache(maxsize=4)
def maze_rollout(episode_length: int):
    """The shared jitted rollout over (expert, random) for ``episode_length`` steps."""
    env = Maze2D(Maze2DConfig(episode_length=episode_length))
    return make_batched_rollout(env, (expert_policy(), uniform_policy(ACTION_SIZE)),
                                episode_length)


def final_success(episodes: Episodes, goal: np.ndarray, radius: float = 0.5) -> float:
    """Fraction of episodes whose final position is within ``radius`` of ``goal``."""
    if len(episodes.lengths) == 0:
        return float("nan")
    dist = np.linalg.norm(episodes.final_observations[:, :2] - goal, axis=-1)
    return float(np.mean(dist <= radius))


def _stats(data: Episodes, expert: Episodes, rand: Episodes, goal: np.ndarray):
    return {"success": final_success(data, goal), "expert_success": final_success(expert, goal),
            "random_success": final_success(rand, goal)}


def make_collector(request: CollectRequest, num_tasks: int) -> BatchedCollector:
    """The batched collector for ``request`` (quality ``expert`` or ``random``) over a suite of
    ``num_tasks`` tasks: by default as many tasks per batch as fit the episode budget."""
    per_task = request.episodes + 2 * request.reference_episodes
    budget = EPISODES_PER_BATCH.get(jax.default_backend(), EPISODES_PER_BATCH_ACCELERATOR)
    return BatchedCollector(
        maze_rollout(request.episode_length),
        dataset_policy=_POLICY_INDEX[request.quality],
        expert_policy=_POLICY_INDEX["expert"],
        random_policy=_POLICY_INDEX["random"],
        request=request,
        stats=_stats,
        default_tasks_per_batch=min(num_tasks, max(1, budget // per_task)),
    )


def rollout_expert(goals: np.ndarray, key: jax.Array, *, episode_length: int = 600):
    """B expert :class:`~jaxthesis.datasets.storage.Episodes` towards ``goals`` [B, 2] from
    random starts, for checks and tests.
    """
    goals = np.asarray(goals, np.float32)
    keys = jax.random.split(key, len(goals))
    which = np.full(len(goals), _POLICY_INDEX["expert"], np.int32)
    out = jax.device_get(maze_rollout(episode_length)(keys, goals, which))
    return episodes_from_rollout(out)
