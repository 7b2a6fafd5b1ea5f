"""Meta-World's scripted experts fed the true target, and in-process episodes of one env.

The scripts read the goal from ``obs[-3:]``, which ML1/ML10 zero, so :func:`expert_action` patches
a copy with the true target. Expert actions get N(0, :data:`EXPERT_ACTION_NOISE`^2) noise, else
a task's 100 episodes would be one (v3 resets are deterministic). An episode succeeds when
``info["success"]`` is ever set; episodes always run to the time limit.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from jaxthesis.metaworld import tasks

EXPERT_ACTION_NOISE = 0.1  # std of the Gaussian added to the scripted action


def expert_policy(env_name: str) -> Any:
    """A fresh scripted policy of a Meta-World env (``"reach-v3"``, ...)."""
    tasks.import_metaworld()
    from metaworld.policies import ENV_POLICY_MAP

    return ENV_POLICY_MAP[env_name]()


def expert_action(policy: Any, obs: np.ndarray, target: np.ndarray) -> np.ndarray:
    """[4] float32: the script's action on ``obs`` [39] (not modified) with its goal set to
    ``target`` [3] (:func:`jaxthesis.metaworld.tasks.true_target`).
    """
    patched = np.array(obs, np.float64)
    patched[tasks.GOAL_SLICE] = target
    with warnings.catch_warnings():
        # the scripts' gains trip Meta-World's "Constant(s) may be too high" on every call
        warnings.simplefilter("ignore", UserWarning)
        action = policy.get_action(patched)
    return np.clip(action, -1.0, 1.0).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class Episode:
    """One episode of one env: ``observations`` [T, 39] (goal zeroed), ``actions`` [T, 4],
    ``rewards`` [T], ``successes`` [T] bool, ``final_observation`` [39].
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    successes: np.ndarray
    final_observation: np.ndarray

    @property
    def success(self) -> bool:
        return bool(self.successes.any())

    @property
    def ret(self) -> float:
        return float(self.rewards.astype(np.float64).sum())


# (env, policy, obs [39] float64, rng) -> action [4]
ActFn = Callable[[Any, Any, np.ndarray, np.random.Generator], np.ndarray]


def noisy_expert(noise: float = EXPERT_ACTION_NOISE) -> ActFn:
    """The scripted expert plus N(0, noise^2) on each action dimension, clipped to [-1, 1]."""
    def act(env, policy, obs, rng):
        action = expert_action(policy, obs, tasks.true_target(env))
        if noise > 0:
            action = action + rng.normal(0.0, noise, action.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    return act


def uniform_random(env: Any, policy: Any, obs: np.ndarray,
                   rng: np.random.Generator) -> np.ndarray:
    """Uniform actions in [-1, 1]^4: the random reference policy."""
    return rng.uniform(-1.0, 1.0, tasks.ACTION_SIZE).astype(np.float32)


def run_episode(env: Any, act: ActFn, rng: np.random.Generator, *,
                policy: Any = None) -> Episode:
    """Resets ``env`` and runs one episode of ``env.max_path_length`` steps with ``act``
    (:func:`noisy_expert`'s, with ``policy``, or :func:`uniform_random`); ``rng`` draws the noise.
    """
    horizon = int(env.max_path_length)
    obs_buf = np.zeros((horizon, tasks.OBSERVATION_SIZE), np.float32)
    act_buf = np.zeros((horizon, tasks.ACTION_SIZE), np.float32)
    rew_buf = np.zeros(horizon, np.float32)
    succ_buf = np.zeros(horizon, bool)
    obs, _ = env.reset()
    for t in range(horizon):
        action = act(env, policy, obs, rng)
        obs_buf[t], act_buf[t] = obs, action
        obs, reward, _, truncated, info = env.step(action)
        rew_buf[t], succ_buf[t] = reward, bool(info["success"])
    if not truncated:  # Meta-World's own time limit must agree with ours
        raise RuntimeError(f"{env.task_name}: not truncated after {horizon} steps")
    return Episode(observations=obs_buf, actions=act_buf, rewards=rew_buf, successes=succ_buf,
                   final_observation=np.asarray(obs, np.float32))


def expert_success_rate(suite: str, index: int, episodes: int, *, seed: int = 0,
                        noise: float = EXPERT_ACTION_NOISE,
                        episode_length: int = tasks.EPISODE_LENGTH) -> tuple[float, float]:
    """(success rate, mean return) of the noisy scripted expert on one task, in-process."""
    env = tasks.make_env(suite, index, episode_length=episode_length)
    policy = expert_policy(tasks.env_name(suite, index))
    rng = np.random.default_rng([seed, index])
    runs = [run_episode(env, noisy_expert(noise), rng, policy=policy) for _ in range(episodes)]
    env.close()
    return float(np.mean([r.success for r in runs])), float(np.mean([r.ret for r in runs]))
