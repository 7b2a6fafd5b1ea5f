"""``toy-reach``: the smallest CPU suite, a NumPy 1-D reach task.

It is the template (and the test) for suites that step on the CPU, one task per worker process,
as Meta-World will: :func:`collect_task` is a module-level function of (task, parameter,
request), so a spawned process pool can run it; it seeds NumPy from (seed, task, stream) alone.

The task: a point at x in [-2, 2] moves by 0.1 a per step (a in [-1, 1]) towards the goal g
(the task parameter, one of 8 in [-1, 1]); the reward is -|x' - g|, and the episode terminates
once |x' - g| < 0.05 (so episodes have different lengths, exercising the padding and the
``terminals`` flag), else ends at the 30-step limit. The expert steps straight at the goal.
"""

from __future__ import annotations

import time

import numpy as np

from jaxthesis.control.suite import TaskSuite
from jaxthesis.datasets.collect import DATASET, EXPERT, RANDOM, CollectRequest, TaskRollouts
from jaxthesis.datasets.storage import Episodes

GENERATOR_VERSION = "toy-reach-1"
QUALITIES = ("expert", "random")
EPISODE_LENGTH = 30
STEP = 0.1
TOLERANCE = 0.05


def task_suite() -> TaskSuite:
    goals = np.linspace(-1.0, 1.0, 8, dtype=np.float32)[:, None]
    return TaskSuite(name="toy-reach", params=goals, train=(0, 1, 3, 4, 6, 7), test=(2, 5),
                     param_names=("goal",))


def _episodes(goal: float, n: int, horizon: int, expert: bool,
              rng: np.random.Generator) -> Episodes:
    obs = np.zeros((n, horizon, 1), np.float32)
    act = np.zeros((n, horizon, 1), np.float32)
    rew = np.zeros((n, horizon), np.float32)
    term = np.zeros((n, horizon), bool)
    tout = np.zeros((n, horizon), bool)
    lengths = np.zeros(n, np.int32)
    final = np.zeros((n, 1), np.float32)
    for i in range(n):
        x = rng.uniform(-1.5, 1.5)
        for t in range(horizon):
            a = np.clip(10.0 * (goal - x), -1, 1) if expert else rng.uniform(-1, 1)
            obs[i, t, 0], act[i, t, 0] = x, a
            x = float(np.clip(x + STEP * a, -2.0, 2.0))
            rew[i, t] = -abs(x - goal)
            if abs(x - goal) < TOLERANCE:
                term[i, t] = True
                break
        lengths[i] = t + 1
        tout[i, t] = not term[i, t]
        final[i, 0] = x
    return Episodes(observations=obs, actions=act, rewards=rew, terminals=term, timeouts=tout,
                    lengths=lengths, final_observations=final)


def collect_task(task: int, param: np.ndarray, request: CollectRequest) -> TaskRollouts:
    """One task's dataset and reference episodes (runs in a worker process)."""
    start = time.perf_counter()
    goal = float(np.asarray(param).reshape(-1)[0])

    def rng(stream: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([request.seed, task, stream]))

    horizon = request.episode_length
    data = _episodes(goal, request.episodes, horizon, request.quality == "expert", rng(DATASET))
    stats = {"terminated": float(np.mean(data.terminals.any(axis=1)))}
    expert_returns = random_returns = None
    if request.collect_references:
        expert = _episodes(goal, request.reference_episodes, horizon, True, rng(EXPERT))
        rand = _episodes(goal, request.reference_episodes, horizon, False, rng(RANDOM))
        expert_returns, random_returns = expert.returns, rand.returns
        stats["expert_terminated"] = float(np.mean(expert.terminals.any(axis=1)))
    return TaskRollouts(episodes=data, expert_returns=expert_returns,
                        random_returns=random_returns, stats=stats,
                        seconds=time.perf_counter() - start)
