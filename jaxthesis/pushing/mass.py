"""The variable-mass pushing task (section 1.5.4, tables A.2 and A.3, figure 1.2).

Two boxes of 10 kg and 50 kg stand 0.99 m from the robot, which starts at the centre of a
1.5 m circle facing one of four directions; pushing either box's centre out of the circle
succeeds. A configuration (0-15) says, for each direction d, which side the light box is on:
bit d of the index is 1 when the light box is on the robot's right in direction d, so
configuration 0 has it on the left in all four directions (figure 1.2's configuration 0 is
not legible in the text we have; the numbering is ours). Each episode draws its direction
uniformly from the four.

Table A.3 is not consistent with a right-handed frame: with yaw -pi/2 its boxes lie behind the
robot and its "left" box on the robot's right, in every direction. Mirroring its positions in
y (y -> -y) and keeping its yaws makes both boxes lie in front in every direction, one on
each side, as section 1.5.4 describes; that is what :data:`LEFT_XY` and :data:`RIGHT_XY` hold.
(The other reading, keeping the positions and negating the yaws, is the mirror image of this
scene.) Each box is turned with the robot, so its 0.97 m side faces the robot.

The boxes are fixed bodies ``light`` (box 0) and ``heavy`` (box 1): the observation lists them
in that order, as the dissertation's state lists its two objects, and the configuration only
moves them. Their masses are ``params.box_mass`` and the configuration is
``params.configuration``, so all 16 configurations (and other masses) share one program.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxthesis.core.config import param, validate
from jaxthesis.pushing import rewards as rewards_lib
from jaxthesis.pushing import scene as scene_lib
from jaxthesis.pushing.env import PushConfig, PushEnv, PushParams

BOX_SIZE = (0.45, 0.97, 0.72)  # m, table A.2
CIRCLE_RADIUS = 1.5  # m, table A.2
NUM_CONFIGURATIONS = 16
# Table A.3: the robot's yaw in each direction, and the box positions mirrored in y (see the
# module docstring): LEFT_XY[d] is on the robot's left, RIGHT_XY[d] on its right.
DIRECTION_YAW = np.array([0.0, -np.pi / 2, -np.pi, -3 * np.pi / 2], np.float32)
LEFT_XY = np.array([[0.7, 0.7], [0.7, -0.7], [-0.7, -0.7], [-0.7, 0.7]], np.float32)
RIGHT_XY = np.array([[0.7, -0.7], [-0.7, -0.7], [-0.7, 0.7], [0.7, 0.7]], np.float32)


def configuration_bits(configuration: jax.Array) -> jax.Array:
    """[..., 4] int32: 1 where the light box is on the robot's right in direction d."""
    configuration = jnp.asarray(configuration, jnp.int32)
    return (configuration[..., None] >> jnp.arange(4)) & 1


def initial_layout(
    configuration: jax.Array, direction: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The start of an episode: robot yaw [], light-box x-y [2], heavy-box x-y [2]."""
    right = configuration_bits(configuration)[..., direction] == 1
    left_xy = jnp.asarray(LEFT_XY)[direction]
    right_xy = jnp.asarray(RIGHT_XY)[direction]
    light = jnp.where(right, right_xy, left_xy)
    heavy = jnp.where(right, left_xy, right_xy)
    return jnp.asarray(DIRECTION_YAW)[direction], light, heavy


@dataclasses.dataclass(frozen=True)
class MassConfig(PushConfig):
    """The variable-mass task; defaults are tables A.2, A.3 and eq. (1.17)."""

    success_reward: float = param(
        100.0, "R, reward on success (eq. 1.17)", low=0, low_inclusive=False
    )
    collision_reward: float = param(-10.0, "r_n, reward when the robot touches a wall", high=0)
    light_mass: float = param(10.0, "mass of the light box in kg", low=0, low_inclusive=False)
    heavy_mass: float = param(50.0, "mass of the heavy box in kg", low=0, low_inclusive=False)
    mu: float = param(0.5, "box-floor friction everywhere (table A.2)", low=0)
    configuration: int = param(
        0,
        "which side the light box is on in each of the four directions, 4 bits (0-15)",
        low=0,
        high=NUM_CONFIGURATIONS - 1,
    )
    circle_radius: float = param(
        CIRCLE_RADIUS, "radius of the circle to push a box out of", low=1.0, low_inclusive=False
    )


def default_config() -> MassConfig:
    return MassConfig()


class VariableMass(PushEnv):
    """Push either box out of the circle; the physics-aware agent should pick the light one."""

    def __init__(self, config: MassConfig | None = None, *, batch_axis: str | None = None):
        # validated before any model is compiled
        config = validate(default_config() if config is None else config)
        scene = scene_lib.build_scene(
            boxes=[
                scene_lib.BoxSpec(
                    "light", BOX_SIZE, config.light_mass, rgba=(0.95, 0.55, 0.15, 1.0)
                ),
                scene_lib.BoxSpec(
                    "heavy", BOX_SIZE, config.heavy_mass, rgba=(0.55, 0.55, 0.55, 1.0)
                ),
            ],
            bands=[scene_lib.Band(scene_lib.ROOM_Y[0], scene_lib.ROOM_Y[1], config.mu)],
            goal_circle=config.circle_radius,
            physics_dt=config.physics_dt,
            action_dt=config.action_dt,
            iterations=config.solver_iterations,
            ls_iterations=config.ls_iterations,
            tolerance=config.solver_tolerance,
            max_contact_points=config.max_contact_points,
        )
        super().__init__(config, scene, batch_axis=batch_axis)

    def default_params(self) -> PushParams:
        cfg = self._config
        return PushParams(
            floor_mu=jnp.array([cfg.mu], jnp.float32),
            box_mass=jnp.array([cfg.light_mass, cfg.heavy_mass], jnp.float32),
            configuration=jnp.array(cfg.configuration, jnp.int32),
        )

    def reward_scales(self) -> dict[str, float]:
        cfg = self._config
        return {"success": cfg.success_reward, "collision": cfg.collision_reward}

    def _initial_poses(self, key, params):
        direction = jax.random.randint(key, (), 0, 4)
        yaw, light, heavy = initial_layout(params.configuration, direction)
        light_right = configuration_bits(params.configuration)[direction]
        task_info = {"direction": direction, "light_right": light_right}
        return jnp.zeros(2), yaw, jnp.stack([light, heavy]), jnp.stack([yaw, yaw]), task_info

    def _box_mu(self, xy0, xy1, params):
        return jnp.broadcast_to(params.floor_mu[0], (self.num_boxes,))

    def _outside(self, box_xy):
        return jnp.linalg.norm(box_xy, axis=-1) > self._config.circle_radius  # [K]

    def _get_termination(self, box_xy):
        return jnp.any(self._outside(box_xy))

    def _get_reward(self, *, success, collides, pushes, c_step, c_episode):
        weight = c_episode if rewards_lib.uses_cost(self._config.reward) else jnp.zeros(())
        return rewards_lib.mass_terms(success, collides, weight)

    def _task_metrics(self, info, xy1, success, done):
        outside = self._outside(xy1)
        f32 = jnp.float32
        return {
            "light_pushed": (success & outside[0]).astype(f32),
            "heavy_pushed": (success & outside[1]).astype(f32),
        }

    def _task_metric_names(self):
        return ["light_pushed", "heavy_pushed"]
