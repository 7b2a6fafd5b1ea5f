"""The pushing tasks as PPO trains them: the reward variant as an array, episodes that carry
their task and running bounds, and the time limit left to the trainer.

``reset(key, params=EnvParams(task, reward))`` puts the task and the variant's index
(:data:`~jaxthesis.pushing.rewards.REWARD_VARIANTS`) in the state, so a figure's variants vmap as
one program; :func:`variant_weight` weights each from the one physics step. Robot-energy bounds:
``info["energy_bounds"]``. ``done`` is success only: the trainer truncates at step 400.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxthesis.pushing import cost as cost_lib
from jaxthesis.pushing import mass as mass_lib
from jaxthesis.pushing import rewards as rewards_lib
from jaxthesis.pushing.env import PushEnv, PushParams, State, yaw_to_quat

REWARD_INDEX = {name: i for i, name in enumerate(rewards_lib.REWARD_VARIANTS)}


@struct.dataclass
class EnvParams:
    """What a member varies in its env, as arrays: the ``task`` numbers and the ``reward``
    variant's int32 index.
    """

    task: PushParams
    reward: jax.Array


class TrainingEnv:
    """A pushing task with the reward variant in its state; see the module docstring.

    ``env`` is built with ``reward="physics"`` (its bounds then cover the pushing cost) and, for
    batched training, a ``batch_axis``.
    """

    discrete: bool

    def __init__(self, env: PushEnv):
        if env.config.reward != "physics":
            raise ValueError(f"TrainingEnv needs a task built with reward='physics' (its "
                             f"bounds track the pushing cost), got {env.config.reward!r}")
        self.env = env
        self.discrete = env.discrete
        self._is_mass = isinstance(env, mass_lib.VariableMass)
        self._scales = env.reward_scales()

    @property
    def batch_axis(self) -> str | None:
        return self.env.batch_axis

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def num_boxes(self) -> int:
        return self.env.num_boxes

    @property
    def is_mass(self) -> bool:
        return self._is_mass

    def params(self, reward: str = "physics", *, configuration: int | None = None) -> EnvParams:
        """The env's default task params with reward ``reward`` (and a mass-task
        ``configuration``, if given)."""
        task = self.env.default_params()
        if configuration is not None:
            task = task.replace(configuration=jnp.asarray(configuration, jnp.int32))
        return EnvParams(task=task, reward=jnp.asarray(REWARD_INDEX[reward], jnp.int32))

    def reset(self, key: jax.Array, *, params: EnvParams | None = None) -> State:
        """A fresh episode with empty running bounds (the start of training)."""
        params = self.params() if params is None else params
        state = self.env.reset(key, params=params.task)
        return self._with_own_info(state, params.reward, cost_lib.RunningCosts.empty())

    def reset_from(self, state: State, key: jax.Array) -> State:
        """The episode after ``state``: same params, running bounds carried over."""
        info = state.info
        fresh = self.env.reset(key, params=info["params"], bounds=info["bounds"])
        return self._with_own_info(fresh, info["reward_variant"], info["energy_bounds"])

    def reset_in_direction(self, key: jax.Array, direction: jax.Array, *,
                           params: EnvParams) -> State:
        """Mass task: a fresh episode facing ``direction`` (0-3, table A.3),
        with the poses ``reset`` draws for it.
        """
        if not self._is_mass:
            raise ValueError("reset_in_direction is for the mass task")
        state = self.reset(key, params=params)
        yaw, light, heavy = mass_lib.initial_layout(params.task.configuration, direction)
        sc = self.env.scene
        quat = yaw_to_quat(yaw)
        qpos = state.data.qpos.at[sc.robot_qpos + 3 : sc.robot_qpos + 7].set(quat)
        for adr, xy in zip(sc.box_qpos, (light, heavy)):
            qpos = qpos.at[adr : adr + 2].set(xy).at[adr + 3 : adr + 7].set(quat)
        data = state.data.replace(qpos=qpos)
        bits = mass_lib.configuration_bits(params.task.configuration)
        info = {**state.info, "direction": jnp.asarray(direction, jnp.int32),
                "light_right": bits[direction]}
        return state.replace(data=data, obs=self.env._get_obs(data), info=info)

    def step(self, state: State, action: jax.Array) -> State:
        """One action; the reward is the state's variant's (see the module docstring)."""
        inner = self.env.step(state, action)
        m, info = inner.metrics, inner.info
        success = m["success"] > 0
        axis = self.batch_axis
        energy = info["energy_bounds"]
        energy = cost_lib.RunningCosts(
            step=energy.step.update(m["robot_energy"], axis_name=axis),
            episode=energy.episode.update(info["episode_energy"], where=success,
                                          axis_name=axis))
        weight = variant_weight(info["reward_variant"], is_mass=self._is_mass, metrics=m,
                                info=info, energy_bounds=energy,
                                fixed_step=self.env.fixed_step_bound(info["params"]),
                                fixed_episode=self.env.fixed_episode_bound(info["params"]))
        if self._is_mass:
            terms = rewards_lib.mass_terms(success, m["collision"] > 0, weight)
        else:
            terms = rewards_lib.friction_terms(success, m["collision"] > 0, m["push"] > 0,
                                               weight)
        metrics = {**m, **rewards_lib.scaled(terms, self._scales)}
        return inner.replace(reward=rewards_lib.total(terms, self._scales),
                             done=success.astype(jnp.float32), metrics=metrics,
                             info={**info, "energy_bounds": energy})

    def _with_own_info(self, state: State, reward: jax.Array,
                       energy_bounds: cost_lib.RunningCosts) -> State:
        info: dict[str, Any] = {**state.info, "reward_variant": jnp.asarray(reward, jnp.int32),
                                "energy_bounds": energy_bounds}
        return state.replace(done=jnp.zeros(()), info=info)


def variant_weight(
    variant: jax.Array,
    *,
    is_mass: bool,
    metrics: dict[str, jax.Array],
    info: dict[str, Any],
    energy_bounds: cost_lib.RunningCosts,
    fixed_step: float,
    fixed_episode: float,
) -> jax.Array:
    """The cost weight of reward variant ``variant`` [] int32.

    Args:
        is_mass: weight c(tau) of R (mass) rather than c(t) of r_p (friction).
        metrics: the physics step's ``cost``, ``cost_normalized``, ``episode_cost_normalized``
            and ``robot_energy`` (eq. 1.21); ``info``: ``episode_cost``, ``episode_energy``.
        energy_bounds: the robot-energy bounds, covering this step.
        fixed_step, fixed_episode: E_max (eq. 1.22) and E_max H_max.

    Returns:
        [] friction: the weight of r_p (1 basic); mass: c(tau) in R (1 - c(tau)) (0 basic).
    """
    if is_mass:
        weights = [
            jnp.zeros(()),
            metrics["episode_cost_normalized"],  # c(tau), eq. (1.12)
            cost_lib.normalize_fixed(info["episode_cost"], fixed_episode),
            energy_bounds.episode.normalize(info["episode_energy"]),
        ]
    else:
        weights = [
            jnp.ones(()),
            metrics["cost_normalized"],  # c(t), eq. (1.10)
            cost_lib.normalize_fixed(metrics["cost"], fixed_step),
            energy_bounds.step.normalize(metrics["robot_energy"]),
        ]
    return jnp.stack([jnp.asarray(w, jnp.float32) for w in weights])[variant]
