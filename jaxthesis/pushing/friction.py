"""The variable-friction pushing task (section 1.5.3, table A.4, figure 1.1 left).

The robot pushes one 10 kg box from the slippery band (mu = 0.2, y < 0) into the goal region
on the rough band (mu = 0.8, y > 0). The box-floor coefficient is exactly the band's (geom
priority, see ``scene.py``), and the bands' coefficients are ``params.floor_mu``, so tasks
with other coefficients share the compiled program.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxthesis.core.config import ConfigError, param, validate
from jaxthesis.pushing import cost as cost_lib
from jaxthesis.pushing import rewards as rewards_lib
from jaxthesis.pushing import scene as scene_lib
from jaxthesis.pushing.env import PushConfig, PushEnv, PushParams

BOX_SIZE = (0.45, 0.45, 0.72)  # m, table A.4
BAND_BOUNDARY_Y = 0.0  # m, table A.4
ROBOT_START = (-1.8, -0.4)  # m, table A.4 (yaw 0)
BOX_START = (-1.2, -0.4)  # m, table A.4 (yaw 0)
GOAL_X = (1.2, 3.53)  # m, table A.4
GOAL_Y = (0.4, 2.72)  # m


@dataclasses.dataclass(frozen=True)
class FrictionConfig(PushConfig):
    """The variable-friction task; defaults are table A.4 and eq. (1.15)."""

    success_reward: float = param(
        10.0, "R, reward on success (eq. 1.15)", low=0, low_inclusive=False
    )
    collision_reward: float = param(-10.0, "r_n, reward when the robot touches a wall", high=0)
    elapsed_reward: float = param(-1.0, "r_e, time-elapsed penalty per step", high=0)
    push_reward: float = param(
        -0.5, "r_p, reward of a pushing step (times c(t) if physics)", high=0
    )
    mu_low: float = param(0.2, "box-floor friction on the band y < 0 (start)", low=0)
    mu_high: float = param(0.8, "box-floor friction on the band y > 0 (goal)", low=0)
    box_mass: float = param(10.0, "box mass in kg", low=0, low_inclusive=False)
    init_noise: float = param(
        0.0,
        "half-width of a uniform jitter of the initial x, y (m) and yaw (rad) of robot "
        "and box; 0 is table A.4 exactly",
        low=0,
        high=0.1,
    )

    def check(self) -> None:
        super().check()
        if not self.collision_reward <= self.elapsed_reward <= self.push_reward:
            raise ConfigError(
                f"push_reward: expected r_n <= r_e <= r_p (section 1.5.3), got "
                f"{self.collision_reward}, {self.elapsed_reward}, {self.push_reward}"
            )


def default_config() -> FrictionConfig:
    return FrictionConfig()


class VariableFriction(PushEnv):
    """Push the box from the slippery band into the goal rectangle on the rough band."""

    def __init__(self, config: FrictionConfig | None = None, *, batch_axis: str | None = None):
        # validated before any model is compiled
        config = validate(default_config() if config is None else config)
        bands = [
            scene_lib.Band(
                scene_lib.ROOM_Y[0], BAND_BOUNDARY_Y, config.mu_low, rgba=(0.93, 0.55, 0.65, 1.0)
            ),
            scene_lib.Band(
                BAND_BOUNDARY_Y, scene_lib.ROOM_Y[1], config.mu_high, rgba=(0.45, 0.6, 0.9, 1.0)
            ),
        ]
        scene = scene_lib.build_scene(
            boxes=[scene_lib.BoxSpec("box", BOX_SIZE, config.box_mass)],
            bands=bands,
            goal_rect=(*GOAL_X, *GOAL_Y),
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
            floor_mu=jnp.array([cfg.mu_low, cfg.mu_high], jnp.float32),
            box_mass=jnp.array([cfg.box_mass], jnp.float32),
            configuration=jnp.zeros((), jnp.int32),
        )

    def reward_scales(self) -> dict[str, float]:
        cfg = self._config
        return {
            "success": cfg.success_reward,
            "collision": cfg.collision_reward,
            "push": cfg.push_reward,
            "elapsed": cfg.elapsed_reward,
        }

    def _initial_poses(self, key, params):
        noise = self._config.init_noise
        jitter = jax.random.uniform(key, (6,), minval=-noise, maxval=noise)
        robot_xy = jnp.array(ROBOT_START, jnp.float32) + jitter[0:2]
        box_xy = jnp.array([BOX_START], jnp.float32) + jitter[2:4]
        task_info = {"path_length": jnp.zeros(()), "low_band_length": jnp.zeros(())}
        return robot_xy, jitter[4], box_xy, jitter[5:6], task_info

    def _box_mu(self, xy0, xy1, params):
        return cost_lib.segment_mu(
            xy0[:, 1], xy1[:, 1], params.floor_mu[0], params.floor_mu[1], BAND_BOUNDARY_Y
        )

    def _get_termination(self, box_xy):
        x, y = box_xy[0, 0], box_xy[0, 1]
        return (x >= GOAL_X[0]) & (x <= GOAL_X[1]) & (y >= GOAL_Y[0]) & (y <= GOAL_Y[1])

    def _get_reward(self, *, success, collides, pushes, c_step, c_episode):
        weight = c_step if rewards_lib.uses_cost(self._config.reward) else jnp.ones(())
        return rewards_lib.friction_terms(success, collides, pushes, weight)

    def _task_info(self, info, xy0, xy1):
        length = jnp.linalg.norm(xy1[0] - xy0[0])
        frac = cost_lib.band_fraction(xy0[0, 1], xy1[0, 1], BAND_BOUNDARY_Y)
        return {
            "path_length": info["path_length"] + length,
            "low_band_length": info["low_band_length"] + frac * length,
        }

    def _task_metrics(self, info, xy1, success, done):
        total = info["path_length"]
        alpha = jnp.where(
            total > 0, info["low_band_length"] / jnp.where(total > 0, total, 1.0), 0.0
        )
        # eq. (1.19) of the episode, reported on its last step (0 elsewhere)
        return {"alpha": jnp.where(done, alpha, 0.0), "box_x": xy1[0, 0], "box_y": xy1[0, 1]}

    def _task_metric_names(self):
        return ["alpha", "box_x", "box_y"]
