"""Cheetah-Velocity (section 2.5.1): gym's half-cheetah running at a goal velocity, in MJX.

MACAW's / Prompt-DT's ``HalfCheetahVelEnv`` (oyster ``half_cheetah_vel.py``). Reward
``-|v_x - v_goal| - 0.05 ||a||^2``, v_x the root slider's displacement / dt; never terminates
(200 actions). Observation [20]: ``qpos[1:]``, ``qvel``, torso position (no root x). Tasks: 40
goals ``linspace(0.075, 3, 40)`` m/s, test tasks 2, 7, 15, 23, 26 (table B.6); ``info["goal"]``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.control.locomotion import LocomotionEnv, task_params
from jaxthesis.core.config import param, validate
from jaxthesis.core.physics import mjx

GOAL_VELOCITIES = np.linspace(0.075, 3.0, 40)
TEST_TASKS = (2, 7, 15, 23, 26)
TRAIN_TASKS = tuple(i for i in range(40) if i not in TEST_TASKS)
OBSERVATION_SIZE = 20  # qpos[1:] 8, qvel 9, torso position 3
ACTION_SIZE = 6


@dataclasses.dataclass(frozen=True)
class CheetahConfig:
    """Cheetah-Velocity's numbers; defaults are MACAW's / Prompt-DT's env."""

    episode_length: int = param(200, "actions per episode (MACAW, Prompt-DT: 200)", low=1)
    timestep: float = param(0.01, "physics timestep in s (gym half_cheetah.xml: 0.01)", low=0,
                            low_inclusive=False)
    frame_skip: int = param(5, "physics steps per action (gym: 5, dt = 0.05 s)", low=1)
    ctrl_cost_weight: float = param(0.05, "weight of ||a||^2 (oyster: 0.5 * 1e-1)", low=0)
    velocity_weight: float = param(1.0, "weight of -|v_x - v_goal|", low=0)
    reset_noise_scale: float = param(
        0.1, "reset: U(+/-s) on qpos, s N(0, 1) on qvel (gym: 0.1)", low=0, high=1)
    solver_iterations: int = param(
        4, "constraint solver iterations (MuJoCo default 100; 4 as MuJoCo Playground)", low=1)
    ls_iterations: int = param(
        8, "solver line-search iterations (MuJoCo default 50; 8 as MuJoCo Playground)", low=1)


def default_config() -> CheetahConfig:
    """Cheetah-Velocity as MACAW and Prompt-DT define it."""
    return CheetahConfig()


class CheetahVelocity(LocomotionEnv):
    """The half-cheetah with a goal velocity; ``reset(key, params=[v_goal])``."""

    xml = "half_cheetah.xml"
    torso = "torso"
    observation_size = OBSERVATION_SIZE
    action_size = ACTION_SIZE

    def __init__(self, config: CheetahConfig | None = None):
        super().__init__(validate(config if config is not None else default_config()))

    def default_params(self) -> jax.Array:
        """Task 0's goal, 0.075 m/s."""
        return jnp.asarray(GOAL_VELOCITIES[:1], jnp.float32)

    def goal_features(self, goal: jax.Array) -> jax.Array:
        return goal_features(goal)

    def reward_scales(self) -> dict[str, float]:
        return {"velocity": self._config.velocity_weight,
                "control": -self._config.ctrl_cost_weight}

    def _get_obs(self, data: mjx.Data) -> jax.Array:
        """[20] qpos[1:], qvel, torso position."""
        return jnp.concatenate([data.qpos[1:], data.qvel,
                                data.xpos[self._torso_id]]).astype(jnp.float32)

    def _get_reward(self, before: mjx.Data, after: mjx.Data, action: jax.Array,
                    goal: jax.Array) -> dict[str, jax.Array]:
        """Raw terms: ``velocity`` = -|v_x - v_goal|, ``control`` = ||a||^2."""
        return {"velocity": -jnp.abs(forward_velocity(before, after, self.dt) - goal[0]),
                "control": jnp.sum(jnp.square(action))}

    def _get_termination(self, data: mjx.Data) -> jax.Array:
        """The cheetah never terminates; only the 200-step limit ends an episode."""
        return jnp.zeros((), jnp.float32)

    def _metrics(self, data: mjx.Data, before: mjx.Data, goal: jax.Array) -> dict:
        v = forward_velocity(before, data, self.dt)
        return {"velocity": v, "velocity_error": jnp.abs(v - goal[0])}


def goal_features(goal: jax.Array) -> jax.Array:
    """What a task-conditioned expert sees of the goal: the goal velocity itself, [..., 1]."""
    return jnp.asarray(goal, jnp.float32)


def forward_velocity(before: mjx.Data, after: mjx.Data, dt: float) -> jax.Array:
    """v_x = (qpos'[0] - qpos[0]) / dt, the root slider's mean speed over the action."""
    return (after.qpos[0] - before.qpos[0]) / dt


def goals() -> np.ndarray:
    """[40, 1] float32 goal velocities; row i is task i's."""
    return task_params(GOAL_VELOCITIES)
