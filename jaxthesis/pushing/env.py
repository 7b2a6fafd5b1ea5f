"""Shared machinery of the two pushing tasks: the env state, task params, MJX stepping.

Brax / Playground API: ``reset(key) -> State``, ``step(state, action) -> State``. What a task
varies without changing shapes is a :class:`PushParams` in ``state.info["params"]``, so such tasks
share one program. The running cost bounds of eqs. (1.11), (1.14) in ``state.info["bounds"]`` are
reduced over the batch (``pmin``/``pmax`` over ``batch_axis``) and survive resets.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxthesis.core import physics
from jaxthesis.core.config import ConfigError, param, validate
from jaxthesis.core.physics import mjx
from jaxthesis.pushing import cost as cost_lib
from jaxthesis.pushing import rewards as rewards_lib
from jaxthesis.pushing import scene as scene_lib
from jaxthesis.rl.env import State

# The discrete actions of section 1.5.2 as fractions of v, wheel order [right, left].
ACTIONS = np.array([[1.0, 1.0], [0.5, -0.5], [-0.5, 0.5], [0.0, 0.0]], np.float32)
ACTION_NAMES = ("forward", "turn_left", "turn_right", "stop")
# z axis more than 45 degrees off vertical: tipped over (``box_tipped``).
TIPPED_COS = float(np.cos(np.pi / 4))


@struct.dataclass
class PushParams:
    """Task numbers that vary without recompiling: ``floor_mu`` [n_bands] (friction task:
    [y < 0, y > 0]), ``box_mass`` [K] kg, ``configuration`` [] int32 (the mass task's 4 bits).
    """

    floor_mu: jax.Array
    box_mass: jax.Array
    configuration: jax.Array


@dataclasses.dataclass(frozen=True)
class PushConfig:
    """Fields shared by both tasks; each task's config adds its own."""

    reward: str = param(
        "basic", "reward variant (figures 1.3 and 1.5)", choices=rewards_lib.REWARD_VARIANTS
    )
    action_space: str = param(
        "discrete",
        "discrete: the 4 actions of section 1.5.2; continuous: 2 wheel velocities "
        "in [-1, 1] x v (for Brax's PPO)",
        choices=("discrete", "continuous"),
    )
    max_steps: int = param(
        cost_lib.H_MAX, "actions per episode before truncation (table A.1)", low=1
    )
    physics_dt: float = param(
        scene_lib.PHYSICS_DT,
        "physics step in s (table A.1: 1/240); 1/120 needs solver_iterations 16 to keep the "
        "pushing physics (benchmarks/pushing_solver_check.py)",
        low=0,
        low_inclusive=False,
    )
    action_dt: float = param(
        scene_lib.ACTION_DT,
        "time between actions in s (table A.1: 0.1)",
        low=0,
        low_inclusive=False,
    )
    solver_iterations: int = param(
        scene_lib.SOLVER_ITERATIONS, "Newton solver iterations (8 throws and tips boxes)",
        low=1,
    )
    ls_iterations: int = param(
        scene_lib.SOLVER_LS_ITERATIONS,
        "solver line-search iterations (benchmarks/pushing_solver_check.py checks a setting)", low=1
    )
    solver_tolerance: float = param(
        scene_lib.SOLVER_TOLERANCE,
        "the solver stops early once an iteration improves its cost by less than this "
        "(MuJoCo's default 1e-8; 0 runs every iteration)", low=0,
    )
    matmul_precision: str = param(
        physics.PHYSICS_MATMUL_PRECISION,
        "precision of the MJX step's matrix products: highest (full float32) or default (TF32 "
        "on recent NVIDIA GPUs; jaxthesis.core.physics)", choices=physics.PRECISIONS,
    )
    max_contact_points: int = param(
        scene_lib.MAX_CONTACT_POINTS,
        "contacts kept per physics step, deepest first (0 keeps every candidate pair's)",
        low=0,
    )
    success_reward: float = param(10.0, "R, reward on success", low=0, low_inclusive=False)
    collision_reward: float = param(-10.0, "r_n, reward when the robot touches a wall", high=0)
    box_wall_collides: bool = param(
        False,
        "count a box touching a wall as a collision (r_n) too: eq. (1.16) charges nothing "
        "for pushing a box pinned against a wall (it does no work), a trap; a departure "
        "(off is the dissertation's reward)",
    )

    def check(self) -> None:
        n = round(self.action_dt / self.physics_dt)
        if n < 1 or abs(n * self.physics_dt - self.action_dt) > 1e-9:
            raise ConfigError(
                f"action_dt: {self.action_dt} must be a whole multiple of physics_dt "
                f"= {self.physics_dt}"
            )


def quat_to_euler(quat: jax.Array) -> jax.Array:
    """[..., 4] (w, x, y, z) unit quaternions to [..., 3] (roll, pitch, yaw), z-y-x order."""
    w, x, y, z = jnp.moveaxis(quat, -1, 0)
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw], axis=-1)


def yaw_to_quat(yaw: jax.Array) -> jax.Array:
    """[...] yaw angles to [..., 4] (w, x, y, z) quaternions about +z."""
    zero = jnp.zeros_like(yaw)
    return jnp.stack([jnp.cos(yaw / 2), zero, zero, jnp.sin(yaw / 2)], axis=-1)


@struct.dataclass
class Touch:
    """What an action's substeps did, over all of them."""

    collides: jax.Array  # bool: the chassis touched a wall
    at_wall: jax.Array  # bool: a box touched a wall
    pushes: jax.Array  # bool: the chassis touched a box
    energy: jax.Array  # the robot's energy, eq. (1.21) summed over the substeps


@struct.dataclass
class StepCosts:
    """One step's costs as the reward sees them."""

    bounds: cost_lib.RunningCosts  # the batch's running bounds, updated with this step
    episode_cost: jax.Array  # eq. (1.13) so far
    episode_energy: jax.Array
    c_step: jax.Array  # the normalised step cost
    c_episode: jax.Array  # the normalised episode cost


class PushEnv:
    """Base class of the pushing tasks; subclasses define the task hooks.

    State: ``data`` after the last action, ``obs`` [6 (K + 1)] (pose of the robot and each box),
    ``metrics["reward/<name>"]``; ``info``: ``step``, ``truncation``, ``params``, ``bounds``, the
    episode accumulators and the task's entries. Hooks: ``_initial_poses``, ``_box_mu``,
    ``_get_termination``, ``_get_reward``, ``_task_info``, ``_task_metrics``.
    """

    def __init__(
        self, config: PushConfig, scene: scene_lib.Scene, *, batch_axis: str | None = None
    ):
        self._config = validate(config)
        self._scene = scene
        self._batch_axis = batch_axis
        mj = scene.mj_model
        self._mjx_model = scene.mjx_model
        self._data0 = mjx.make_data(scene.mjx_model, device=jax.local_devices()[0])  # scene.py
        self._qpos0 = np.asarray(mj.qpos0, np.float32)
        self._nominal_mass = np.asarray(mj.body_mass[scene.box_body], np.float32)
        self._nominal_inertia = np.asarray(mj.body_inertia[scene.box_body], np.float32)
        self._nominal_invweight = np.asarray(mj.body_invweight0[scene.box_body], np.float32)
        box_dofs = (scene.box_qvel[:, None] + np.arange(6)).reshape(-1)
        self._box_dofs = box_dofs
        self._nominal_dof_invweight = np.asarray(mj.dof_invweight0[box_dofs], np.float32)
        is_wall = np.zeros(mj.ngeom, bool)
        is_wall[scene.wall_geom] = True
        is_box = np.zeros(mj.ngeom, bool)
        is_box[scene.box_geom] = True
        is_chassis = np.zeros(mj.ngeom, bool)
        is_chassis[scene.chassis_geom] = True

        def pair(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return (a[:, None] & b[None, :]) | (b[:, None] & a[None, :])

        self._wall_pair = pair(is_chassis, is_wall)  # [ngeom, ngeom]: "collides"
        self._box_wall_pair = pair(is_box, is_wall)  # a box touching a wall
        self._box_pair = pair(is_chassis, is_box)  # "pushes"
        self._v_max = scene_lib.WHEEL_RADIUS * scene_lib.MAX_WHEEL_SPEED  # m/s

    # --- properties -------------------------------------------------------------------
    @property
    def config(self) -> PushConfig:
        return self._config

    @property
    def scene(self) -> scene_lib.Scene:
        return self._scene

    @property
    def mj_model(self):
        return self._scene.mj_model

    @property
    def mjx_model(self) -> mjx.Model:
        return self._mjx_model

    @property
    def batch_axis(self) -> str | None:
        """The vmap axis name to step this env under (``jax.vmap(env.step, axis_name=...)``)."""
        return self._batch_axis

    @property
    def num_boxes(self) -> int:
        return len(self._scene.box_body)

    @property
    def observation_size(self) -> int:
        return 6 * (self.num_boxes + 1)

    @property
    def discrete(self) -> bool:
        return self._config.action_space == "discrete"

    @property
    def action_size(self) -> int:
        """Policy output size: 4 logits (discrete) or 2 wheel velocities (continuous)."""
        return len(ACTIONS) if self.discrete else 2

    @property
    def dt(self) -> float:
        return self._config.action_dt

    @property
    def n_substeps(self) -> int:
        return self._scene.n_substeps

    def reward_scales(self) -> dict[str, float]:
        raise NotImplementedError

    def default_params(self) -> PushParams:
        raise NotImplementedError

    # --- reset / step -----------------------------------------------------------------
    def reset(
        self,
        key: jax.Array,
        *,
        params: PushParams | None = None,
        bounds: cost_lib.RunningCosts | None = None,
    ) -> State:
        """A fresh episode drawn with ``key``; ``params`` default :meth:`default_params`,
        ``bounds`` (carried over) default empty.
        """
        params = self.default_params() if params is None else params
        bounds = cost_lib.RunningCosts.empty() if bounds is None else bounds
        robot_xy, robot_yaw, box_xy, box_yaw, task_info = self._initial_poses(key, params)
        sc = self._scene
        qpos = jnp.asarray(self._qpos0)
        qpos = qpos.at[sc.robot_qpos : sc.robot_qpos + 2].set(robot_xy)
        qpos = qpos.at[sc.robot_qpos + 2].set(0.0)
        qpos = qpos.at[sc.robot_qpos + 3 : sc.robot_qpos + 7].set(yaw_to_quat(robot_yaw))
        idx = sc.box_qpos[:, None] + np.arange(7)
        box_z = jnp.asarray(sc.box_size[:, 2] / 2, jnp.float32)
        box_q = jnp.concatenate([box_xy, box_z[:, None], yaw_to_quat(box_yaw)], axis=-1)
        qpos = qpos.at[idx].set(box_q)
        data = self._data0.replace(
            qpos=qpos,
            qvel=jnp.zeros_like(self._data0.qvel),
            ctrl=jnp.zeros_like(self._data0.ctrl),
        )
        info = {
            "step": jnp.zeros((), jnp.int32),
            "truncation": jnp.zeros(()),
            "params": params,
            "bounds": bounds,
            "episode_cost": jnp.zeros(()),
            "episode_energy": jnp.zeros(()),
            **task_info,
        }
        metrics = {k: jnp.zeros(()) for k in self._metric_names()}
        return State(
            data=data,
            obs=self._get_obs(data),
            reward=jnp.zeros(()),
            done=jnp.zeros(()),
            metrics=metrics,
            info=info,
        )

    def reset_done(self, state: State, key: jax.Array) -> State:
        """Auto-reset: where ``state.done``, a fresh episode (new randomness from ``key``)
        with the same params and the carried bounds; reward, done and metrics of the final
        step are kept, as in Brax's AutoResetWrapper. Per env: vmap it as ``step``."""
        fresh = self.reset(key, params=state.info["params"], bounds=state.info["bounds"])
        done = state.done.astype(bool)

        def pick(a: jax.Array, b: jax.Array) -> jax.Array:
            d = jnp.reshape(done, done.shape + (1,) * (a.ndim - done.ndim))
            return jnp.where(d, a, b)

        return state.replace(
            data=jax.tree.map(pick, fresh.data, state.data),
            obs=pick(fresh.obs, state.obs),
            info=jax.tree.map(pick, fresh.info, state.info),
        )

    def step(self, state: State, action: jax.Array) -> State:
        """One action for ``action_dt``: [] int index into :data:`ACTIONS` (discrete) or [2]
        [right, left] wheel velocities in [-1, 1] (continuous).
        """
        cfg = self._config
        info, params = state.info, state.info["params"]
        data, touch = self._simulate(state.data.replace(ctrl=self._ctrl(action)), params)
        collides = touch.collides | touch.at_wall if cfg.box_wall_collides else touch.collides
        xy0, quat0 = self._box_xy_quat(state.data.qpos)
        xy1, quat1 = self._box_xy_quat(data.qpos)
        step_cost = self._step_cost(xy0, xy1, quat0, quat1, params)
        success = self._get_termination(xy1)
        costs = self._running_costs(info, step_cost, touch.energy, success, params)
        terms = self._get_reward(success=success, collides=collides, pushes=touch.pushes,
                                 c_step=costs.c_step, c_episode=costs.c_episode)
        scales = self.reward_scales()
        n_steps = info["step"] + 1
        at_limit = n_steps >= cfg.max_steps
        done = success | at_limit
        new_info = {
            **info,
            "step": n_steps,
            "truncation": (at_limit & ~success).astype(jnp.float32),
            "bounds": costs.bounds,
            "episode_cost": costs.episode_cost,
            "episode_energy": costs.episode_energy,
            **self._task_info(info, xy0, xy1),
        }
        f32 = jnp.float32
        metrics = {
            "success": success.astype(f32),
            "collision": collides.astype(f32),
            "push": touch.pushes.astype(f32),
            "cost": step_cost,
            "cost_normalized": costs.c_step,
            "robot_energy": touch.energy,
            "box_tipped": jnp.any(cost_lib.tilt_cos(quat1) < TIPPED_COS).astype(f32),
            "box_at_wall": touch.at_wall.astype(f32),  # where eq. (1.16) pushes for free
            # successful-episode figures, 0 on other steps (average them over successes)
            "episode_cost": jnp.where(success, costs.episode_cost, 0.0),
            "episode_cost_normalized": jnp.where(success, costs.c_episode, 0.0),
            **rewards_lib.scaled(terms, scales),
            **self._task_metrics(new_info, xy1, success, done),
        }
        return State(data=data, obs=self._get_obs(data), reward=rewards_lib.total(terms, scales),
                     done=done.astype(f32), metrics=metrics, info=new_info)

    def _simulate(self, data: mjx.Data, params: PushParams) -> tuple[mjx.Data, Touch]:
        """The action's n_substeps physics steps, and what their contacts touched: the one
        place that reads the engine's contacts."""
        cfg, sc = self._config, self._scene
        model = self._model(params)
        wall_pair = jnp.asarray(self._wall_pair)
        box_wall_pair = jnp.asarray(self._box_wall_pair)
        box_pair = jnp.asarray(self._box_pair)
        wheels = jnp.asarray(sc.wheel_qvel)

        def substep(carry, _):
            d, collides, at_wall, pushes, energy = carry
            omega = d.qvel[wheels]
            d = physics.step(model, d, precision=cfg.matmul_precision)
            contact = d._impl.contact
            touching = contact.dist < 0
            collides |= jnp.any(touching & wall_pair[contact.geom1, contact.geom2])
            at_wall |= jnp.any(touching & box_wall_pair[contact.geom1, contact.geom2])
            pushes |= jnp.any(touching & box_pair[contact.geom1, contact.geom2])
            # eq. (1.21): the actuator force is computed from the pre-step velocity
            energy += cost_lib.robot_energy(omega, d.actuator_force, cfg.physics_dt)
            return (d, collides, at_wall, pushes, energy), None

        no = jnp.zeros((), bool)
        (data, collides, at_wall, pushes, energy), _ = jax.lax.scan(
            substep, (data, no, no, no, jnp.zeros(())), None, length=sc.n_substeps)
        return data, Touch(collides=collides, at_wall=at_wall, pushes=pushes, energy=energy)

    def _step_cost(self, xy0: jax.Array, xy1: jax.Array, quat0: jax.Array, quat1: jax.Array,
                   params: PushParams) -> jax.Array:
        """E(t): eq. (1.5) summed over the boxes."""
        box_size = self._scene.box_size
        box_costs = cost_lib.step_cost(
            xy0, xy1, cost_lib.vertical_rotation(quat0, quat1), mass=params.box_mass,
            mu=self._box_mu(xy0, xy1, params),
            size_x=jnp.asarray(box_size[:, 0], jnp.float32),
            size_y=jnp.asarray(box_size[:, 1], jnp.float32))
        return jnp.sum(box_costs)

    def _running_costs(self, info: dict, step_cost: jax.Array, energy: jax.Array,
                       success: jax.Array, params: PushParams) -> StepCosts:
        """The episode's sums (eq. 1.13), the batch's running bounds and the normalised step
        and episode costs of the reward (eqs. 1.10, 1.12, or the fixed bounds)."""
        cfg = self._config
        episode_cost = info["episode_cost"] + step_cost  # eq. (1.13)
        episode_energy = info["episode_energy"] + energy
        robot = cfg.reward == "robot-energy"
        signal = energy if robot else step_cost
        episode_signal = episode_energy if robot else episode_cost
        bounds = info["bounds"]
        bounds = cost_lib.RunningCosts(
            step=bounds.step.update(signal, axis_name=self._batch_axis),
            episode=bounds.episode.update(
                episode_signal, where=success, axis_name=self._batch_axis
            ),
        )
        if cfg.reward == "physics-fixed-bound":
            c_step = cost_lib.normalize_fixed(step_cost, self.fixed_step_bound(params))
            c_episode = cost_lib.normalize_fixed(episode_cost, self.fixed_episode_bound(params))
        else:
            c_step = bounds.step.normalize(signal)  # eq. (1.10)
            c_episode = bounds.episode.normalize(episode_signal)  # eq. (1.12)
        return StepCosts(bounds=bounds, episode_cost=episode_cost,
                                episode_energy=episode_energy, c_step=c_step,
                                c_episode=c_episode)

    # --- helpers ----------------------------------------------------------------------
    def _model(self, params: PushParams) -> mjx.Model:
        """The MJX model with this task's friction and masses (traced arrays)."""
        m, sc = self._mjx_model, self._scene
        ratio = params.box_mass / self._nominal_mass  # [K]
        inertia = jnp.asarray(self._nominal_inertia) * ratio[:, None]
        # invweight0 (the solver's regularisation scale) is what mj_setConst would compute
        # for the new mass: a free box's inverse weights scale with 1 / mass.
        invweight = jnp.asarray(self._nominal_invweight) / ratio[:, None]
        dof_invweight = jnp.asarray(self._nominal_dof_invweight) / jnp.repeat(ratio, 6)
        return m.replace(
            geom_friction=m.geom_friction.at[sc.band_geom, 0].set(params.floor_mu),
            body_mass=m.body_mass.at[sc.box_body].set(params.box_mass),
            body_inertia=m.body_inertia.at[sc.box_body].set(inertia),
            body_invweight0=m.body_invweight0.at[sc.box_body].set(invweight),
            dof_invweight0=m.dof_invweight0.at[self._box_dofs].set(dof_invweight),
        )

    def _ctrl(self, action: jax.Array) -> jax.Array:
        v = scene_lib.MAX_WHEEL_SPEED
        if self.discrete:
            return jnp.asarray(ACTIONS)[action] * v
        return jnp.clip(action, -1.0, 1.0) * v

    def _box_xy_quat(self, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
        """[K, 2] box-centre x-y and [K, 4] (w, x, y, z) orientations from qpos."""
        idx = self._scene.box_qpos[:, None] + np.arange(7)
        q = qpos[idx]
        return q[:, :2], q[:, 3:]

    def _get_obs(self, data: mjx.Data) -> jax.Array:
        """[6 (K + 1)]: robot x, y, z, roll, pitch, yaw, then the same for each box."""
        sc = self._scene
        idx = np.concatenate([[sc.robot_qpos], sc.box_qpos])[:, None] + np.arange(7)
        q = data.qpos[idx]  # [K + 1, 7]
        return jnp.concatenate([q[:, :3], quat_to_euler(q[:, 3:])], axis=-1).reshape(-1)

    def _metric_names(self) -> list[str]:
        base = [
            "success",
            "collision",
            "push",
            "cost",
            "cost_normalized",
            "robot_energy",
            "box_tipped",
            "box_at_wall",
            "episode_cost",
            "episode_cost_normalized",
        ]
        return base + [f"reward/{k}" for k in self.reward_scales()] + self._task_metric_names()

    def fixed_step_bound(self, params: PushParams) -> jax.Array:
        """E_max of eq. (1.22) for the task ``params``: their largest friction and box mass."""
        return cost_lib.fixed_step_bound(mu_max=jnp.max(params.floor_mu),
                                         mass_max=jnp.max(params.box_mass), v_max=self._v_max,
                                         dt=self._config.action_dt)

    def fixed_episode_bound(self, params: PushParams) -> jax.Array:
        """E_max H_max of section 1.6.3, with H_max the episode's step limit (400)."""
        return self.fixed_step_bound(params) * self._config.max_steps

    # task hooks
    def _initial_poses(self, key, params):
        raise NotImplementedError

    def _box_mu(self, xy0, xy1, params):
        raise NotImplementedError

    def _get_termination(self, box_xy):
        raise NotImplementedError

    def _get_reward(self, *, success, collides, pushes, c_step, c_episode):
        raise NotImplementedError

    def _task_info(self, info, xy0, xy1) -> dict[str, jax.Array]:
        return {}

    def _task_metrics(self, info, xy1, success, done) -> dict[str, jax.Array]:
        return {}

    def _task_metric_names(self) -> list[str]:
        return []
