"""Datasets of the Meta-World suites: ``collect_task`` for the CPU process pool, and the rule
that drops tasks whose expert fails.

A task's 500-step episodes: the dataset's by the noisy scripted expert (goal-zeroed
observations stored) and the expert and uniform references; stream s of task t draws from
``default_rng(SeedSequence([seed, t, s]))``. A task is kept when its expert succeeds on at least
:data:`KEEP_MIN_SUCCESS` of the references; all are stored (docs/chapter2.md lists the drops).
"""

from __future__ import annotations

import time

import numpy as np

from jaxthesis.core.config import ConfigError
from jaxthesis.datasets.collect import DATASET, EXPERT, RANDOM, CollectRequest, TaskRollouts
from jaxthesis.datasets.storage import Episodes
from jaxthesis.metaworld import experts, tasks

GENERATOR_VERSION = "metaworld-1"
QUALITIES = ("expert",)
KEEP_MIN_SUCCESS = 0.5  # a task is kept if its expert succeeds on at least this share


def _episodes(runs: list[experts.Episode], horizon: int) -> Episodes:
    n = len(runs)
    timeouts = np.zeros((n, horizon), bool)
    timeouts[:, -1] = True
    return Episodes(
        observations=np.stack([r.observations for r in runs]),
        actions=np.stack([r.actions for r in runs]),
        rewards=np.stack([r.rewards for r in runs]),
        terminals=np.zeros((n, horizon), bool),
        timeouts=timeouts,
        lengths=np.full(n, horizon, np.int32),
        final_observations=np.stack([r.final_observation for r in runs]),
    )


def collect_task(suite: str, task: int, param: np.ndarray,
                 request: CollectRequest) -> TaskRollouts:
    """One task's dataset and reference episodes (in a pool worker); ``param`` [3] is checked
    against the env's target. ConfigError for an unknown suite, task or quality; RuntimeError for
    a stale task table.
    """
    start = time.perf_counter()
    if request.quality not in QUALITIES:
        raise ConfigError(f"quality: {request.quality!r}; Meta-World suites have {QUALITIES}")
    env = tasks.make_env(suite, task, episode_length=request.episode_length)
    policy = experts.expert_policy(tasks.env_name(suite, task))
    env.reset()
    if not np.allclose(tasks.true_target(env), np.asarray(param, np.float64), atol=1e-5):
        raise RuntimeError(f"{suite} task {task}: parameter {np.asarray(param).tolist()} is not "
                           f"the env's target {tasks.true_target(env).tolist()}")

    def run(stream: int, n: int, act: experts.ActFn) -> list[experts.Episode]:
        rng = np.random.default_rng(np.random.SeedSequence([request.seed, task, stream]))
        return [experts.run_episode(env, act, rng, policy=policy) for _ in range(n)]

    expert = experts.noisy_expert()
    data = run(DATASET, request.episodes, expert)
    stats = {"success": float(np.mean([r.success for r in data])),
             "mean_return": float(np.mean([r.ret for r in data]))}
    expert_returns = random_returns = None
    if request.collect_references:
        ref_expert = run(EXPERT, request.reference_episodes, expert)
        ref_random = run(RANDOM, request.reference_episodes, experts.uniform_random)
        expert_returns = np.array([r.ret for r in ref_expert])
        random_returns = np.array([r.ret for r in ref_random])
        expert_success = float(np.mean([r.success for r in ref_expert]))
        stats.update(expert_success=expert_success,
                     random_success=float(np.mean([r.success for r in ref_random])),
                     kept=float(expert_success >= KEEP_MIN_SUCCESS))
    env.close()
    return TaskRollouts(episodes=_episodes(data, request.episode_length),
                        expert_returns=expert_returns, random_returns=random_returns,
                        stats=stats, seconds=time.perf_counter() - start)
