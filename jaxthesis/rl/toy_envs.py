"""A tiny pure-JAX task for testing PPO: a point on a line that must reach a goal.

x_0 ~ U[-1, 1], the goal g 0.2-1 away; an action moves the point by ``step_size`` u, u in
{-1, 0, +1} (discrete) or [-1, 1]. Reaching |g - x| < ``goal_radius`` terminates. Terms:
``distance`` -|g - x| and ``goal`` 1. At a 30-step limit random play gets about -18, the optimum
about -2: a margin a broken learner misses. Observation (x, g - x).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from jaxthesis.core.config import param
from jaxthesis.rl.env import Env, State

# Velocities of the three discrete actions: left, stay, right.
DISCRETE_VELOCITIES = (-1.0, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class PointGoalConfig:
    """Dynamics and reward scales of :class:`PointGoal`."""

    step_size: float = param(0.1, "distance moved per action at |u| = 1", low=0,
                             low_inclusive=False)
    goal_radius: float = param(0.05, "the goal is reached within this distance", low=0,
                               low_inclusive=False)
    min_distance: float = param(0.2, "smallest initial distance to the goal", low=0, high=1)
    distance_scale: float = param(1.0, "scale of the -|g - x| shaping term", low=0)
    goal_scale: float = param(1.0, "scale of the reaching bonus", low=0)


def default_config() -> PointGoalConfig:
    return PointGoalConfig()


@struct.dataclass
class PointData:
    """The 'physics' of the task: two scalars."""

    pos: jax.Array  # float32, x
    goal: jax.Array  # float32, g


class PointGoal(Env):
    """Reach a goal on the line [-1, 1]; see the module docstring.

    Attributes:
        config: the task's :class:`PointGoalConfig`.
        discrete: three discrete actions if True, one continuous velocity otherwise.
    """

    def __init__(self, config: PointGoalConfig | None = None, *, discrete: bool):
        self.config = config if config is not None else default_config()
        self.discrete = bool(discrete)

    @property
    def observation_size(self) -> int:
        return 2

    @property
    def action_size(self) -> int:
        return len(DISCRETE_VELOCITIES) if self.discrete else 1

    def reset(self, key: jax.Array) -> State:
        key_pos, key_dist, key_side = jax.random.split(key, 3)
        pos = jax.random.uniform(key_pos, (), minval=-1.0, maxval=1.0)
        distance = jax.random.uniform(key_dist, (), minval=self.config.min_distance,
                                      maxval=1.0)
        side = jnp.where(jax.random.bernoulli(key_side), 1.0, -1.0)
        goal = pos + side * distance
        # Off the track: put it on the other side, which then lies inside [-1, 1].
        goal = jnp.where(jnp.abs(goal) > 1.0, pos - side * distance, goal)
        data = PointData(pos=pos, goal=goal)
        zero = jnp.zeros((), jnp.float32)
        metrics = {"reward/distance": zero, "reward/goal": zero, "success": zero}
        return State(data=data, obs=self._get_obs(data), reward=zero, done=zero,
                     metrics=metrics, info={})

    def step(self, state: State, action: jax.Array) -> State:
        velocity = self._velocity(action)
        pos = jnp.clip(state.data.pos + self.config.step_size * velocity, -1.0, 1.0)
        data = state.data.replace(pos=pos)
        terms = self._get_reward(data)
        scales = {"distance": self.config.distance_scale, "goal": self.config.goal_scale}
        scaled = {name: scales[name] * value for name, value in terms.items()}
        reward = sum(scaled.values())
        done = self._get_termination(data)
        metrics = {"reward/distance": scaled["distance"], "reward/goal": scaled["goal"],
                   "success": done}
        return state.replace(data=data, obs=self._get_obs(data), reward=reward, done=done,
                             metrics=metrics)

    def _velocity(self, action: jax.Array) -> jax.Array:
        if self.discrete:
            return jnp.asarray(DISCRETE_VELOCITIES, jnp.float32)[action]
        return jnp.clip(jnp.reshape(action, ()), -1.0, 1.0)

    def _get_obs(self, data: PointData) -> jax.Array:
        return jnp.stack([data.pos, data.goal - data.pos]).astype(jnp.float32)

    def _get_reward(self, data: PointData) -> dict[str, jax.Array]:
        distance = jnp.abs(data.goal - data.pos)
        return {"distance": -distance, "goal": self._get_termination(data)}

    def _get_termination(self, data: PointData) -> jax.Array:
        return (jnp.abs(data.goal - data.pos) < self.config.goal_radius).astype(jnp.float32)
