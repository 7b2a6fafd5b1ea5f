"""Ant-Direction (section 2.5.1): gym's ant running in a goal direction, in MJX.

MACAW's / Prompt-DT's ``AntDirEnv`` (oyster ``ant_dir.py``) on gym's ``ant.xml``, with Euler and
elliptic cones (docs/chapter2.md). Reward ``v . (cos g, sin g) - 0.5 ||a||^2 - contact + 1``, the
contact cost ``0.5e-3 sum(clip(cfrc_ext, -1, 1)^2)`` from :func:`mujoco.mjx.rne_postconstraint`.
Terminates when torso z leaves [0.2, 1.0]; 200 actions. Observation [27]: ``qpos[2:]``, ``qvel``.
Tasks: 50 directions, Prompt-DT's 5 test ones and 45 seeded draws, sorted; goal in ``info["goal"]``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.control.locomotion import (
    CONES,
    INTEGRATORS,
    LocomotionEnv,
    cfrc_ext,
    task_params,
)
from jaxthesis.core.config import ConfigError, param, validate
from jaxthesis.core.physics import mjx

TEST_DIRECTIONS = (0.245, 1.778, 0.904, 3.569, 4.142)
TRAIN_SEED = 0
OBSERVATION_SIZE = 27  # qpos[2:] 13, qvel 14
ACTION_SIZE = 8


def directions() -> np.ndarray:
    """[50] all task directions, ascending: 45 seeded uniform draws plus the 5 test ones."""
    train = np.round(np.random.default_rng(TRAIN_SEED).uniform(0.0, 2 * np.pi, 45), 3)
    return np.sort(np.concatenate([train, np.asarray(TEST_DIRECTIONS)]))


def _test_tasks() -> tuple[int, ...]:
    all_dirs = directions()
    return tuple(sorted(int(np.flatnonzero(all_dirs == d)[0]) for d in TEST_DIRECTIONS))


TEST_TASKS = _test_tasks()  # (4, 8, 11, 25, 33)
TRAIN_TASKS = tuple(i for i in range(50) if i not in TEST_TASKS)


@dataclasses.dataclass(frozen=True)
class AntConfig:
    """Ant-Direction's numbers; defaults are MACAW's / Prompt-DT's env on gym's ant.xml."""

    episode_length: int = param(200, "actions per episode (MACAW, Prompt-DT: 200)", low=1)
    timestep: float = param(0.01, "physics timestep in s (gym ant.xml: 0.01)", low=0,
                            low_inclusive=False)
    frame_skip: int = param(5, "physics steps per action (gym: 5, dt = 0.05 s)", low=1)
    integrator: str = param("Euler", "MuJoCo integrator (gym ant.xml: RK4, ~6x slower in MJX; "
                            "Euler as Brax's MJX ant)", choices=tuple(INTEGRATORS))
    cone: str = param("elliptic", "friction cone (gym: pyramidal, which MJX's capsule-plane "
                      "contacts do not reproduce; elliptic agrees with CPU MuJoCo)",
                      choices=tuple(CONES))
    ctrl_cost_weight: float = param(0.5, "weight of ||a||^2 (oyster: 0.5)", low=0)
    contact_cost_weight: float = param(
        0.5e-3, "weight of sum(clip(cfrc_ext, -1, 1)^2) (oyster: 0.5 * 1e-3); 0: off", low=0)
    survive_reward: float = param(1.0, "reward per step alive (oyster: 1)", low=0)
    healthy_z_low: float = param(0.2, "episode terminates below this torso z (oyster: 0.2)",
                                 low=0)
    healthy_z_high: float = param(1.0, "episode terminates above this torso z (oyster: 1.0)",
                                  low=0)
    reset_noise_scale: float = param(
        0.1, "reset: U(+/-s) on qpos, s N(0, 1) on qvel (gym: 0.1)", low=0, high=1)
    solver_iterations: int = param(
        4, "constraint solver iterations (MuJoCo default 100; 4 as MuJoCo Playground)", low=1)
    ls_iterations: int = param(
        8, "solver line-search iterations (MuJoCo default 50; 8 as MuJoCo Playground)", low=1)

    def check(self) -> None:
        if self.healthy_z_low >= self.healthy_z_high:
            raise ConfigError(f"healthy_z_low: {self.healthy_z_low} must be below "
                              f"healthy_z_high = {self.healthy_z_high}")


def default_config() -> AntConfig:
    """Ant-Direction as MACAW and Prompt-DT define it."""
    return AntConfig()


class AntDirection(LocomotionEnv):
    """The gym ant with a goal direction; ``reset(key, params=[g])``, g in radians."""

    xml = "ant.xml"
    torso = "torso"
    observation_size = OBSERVATION_SIZE
    action_size = ACTION_SIZE

    def __init__(self, config: AntConfig | None = None):
        super().__init__(validate(config if config is not None else default_config()))

    def default_params(self) -> jax.Array:
        """Direction 0 (the +x axis)."""
        return jnp.zeros((1,), jnp.float32)

    def goal_features(self, goal: jax.Array) -> jax.Array:
        return goal_features(goal)

    def reward_scales(self) -> dict[str, float]:
        cfg = self._config
        return {"forward": 1.0, "control": -cfg.ctrl_cost_weight,
                "contact": -cfg.contact_cost_weight, "survive": cfg.survive_reward}

    def _post_step(self, data: mjx.Data) -> mjx.Data:
        if self._config.contact_cost_weight == 0:
            return data
        return mjx.rne_postconstraint(self._mjx_model, data)

    def _get_obs(self, data: mjx.Data) -> jax.Array:
        """[27] qpos[2:], qvel."""
        return jnp.concatenate([data.qpos[2:], data.qvel]).astype(jnp.float32)

    def _get_reward(self, before: mjx.Data, after: mjx.Data, action: jax.Array,
                    goal: jax.Array) -> dict[str, jax.Array]:
        """``forward`` v . (cos g, sin g), ``control`` ||a||^2, ``contact``, ``survive``."""
        velocity = self._planar_velocity(before, after)
        contact = (jnp.sum(jnp.square(jnp.clip(cfrc_ext(after), -1.0, 1.0)))
                   if self._config.contact_cost_weight else jnp.zeros(()))
        return {"forward": jnp.dot(velocity, self.goal_features(goal)),
                "control": jnp.sum(jnp.square(action)), "contact": contact,
                "survive": jnp.ones(())}

    def _get_termination(self, data: mjx.Data) -> jax.Array:
        """1.0 when torso z leaves [healthy_z_low, healthy_z_high] or the state is not finite."""
        return is_unhealthy(data.qpos, data.qvel, self._config.healthy_z_low,
                            self._config.healthy_z_high)

    def _planar_velocity(self, before: mjx.Data, after: mjx.Data) -> jax.Array:
        """[2] the torso's x-y displacement over the action / dt (oyster's ``get_body_com``)."""
        torso = self._torso_id
        return (after.xpos[torso, :2] - before.xpos[torso, :2]) / self.dt

    def _metrics(self, data: mjx.Data, before: mjx.Data, goal: jax.Array) -> dict:
        return {"x_position": data.qpos[0], "y_position": data.qpos[1],
                "speed": jnp.linalg.norm(self._planar_velocity(before, data))}


def goal_features(goal: jax.Array) -> jax.Array:
    """The expert's view of the goal: (cos g, sin g), [..., 1] -> [..., 2]."""
    goal = jnp.asarray(goal, jnp.float32)
    return jnp.concatenate([jnp.cos(goal), jnp.sin(goal)], axis=-1)


def is_unhealthy(qpos: jax.Array, qvel: jax.Array, z_low: float, z_high: float) -> jax.Array:
    """1.0 where torso z leaves [z_low, z_high] or a number is not finite (oyster's ``notdone``)."""
    z = qpos[..., 2]
    finite = jnp.all(jnp.isfinite(qpos), axis=-1) & jnp.all(jnp.isfinite(qvel), axis=-1)
    healthy = finite & (z >= z_low) & (z <= z_high)
    return 1.0 - healthy.astype(jnp.float32)


def goals() -> np.ndarray:
    """[50, 1] float32 goal directions in radians; row i is task i's."""
    return task_params(directions())
