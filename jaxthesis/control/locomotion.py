"""What Cheetah-Velocity and Ant-Direction share: gym's MuJoCo models stepped in MJX.

gym's ``half_cheetah.xml`` and ``ant.xml`` (verbatim from gymnasium 1.4.0, MIT licence, (c) 2016
OpenAI and 2022 Farama Foundation) at dt = 0.01 x 5. Reset is gym's ``reset_model``; a step clips
the action and runs ``frame_skip`` MJX steps. Solver caps 4 / 8 (Playground's): under ``vmap`` an
MJX while-loop runs until every env converges. The goal is ``info["goal"]``, set by
``reset(key, params=goal)``.
"""

from __future__ import annotations

import abc
from importlib import resources

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxthesis.core import physics
from jaxthesis.core.physics import mjx
from jaxthesis.rl.env import Env, State

INTEGRATORS = {"Euler": mujoco.mjtIntegrator.mjINT_EULER,
               "RK4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}


def asset_xml(name: str) -> str:
    """The MJCF text of ``assets/<name>`` (gym's XML, shipped as package data)."""
    return resources.files("jaxthesis.control").joinpath("assets", name).read_text()


CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}


def load_model(name: str, *, timestep: float, solver_iterations: int, ls_iterations: int,
               integrator: str | None = None, cone: str | None = None) -> mujoco.MjModel:
    """gym's model ``name`` with the task's timestep, solver caps, integrator and cone."""
    model = mujoco.MjModel.from_xml_string(asset_xml(name))
    model.opt.timestep = timestep
    model.opt.iterations = solver_iterations
    model.opt.ls_iterations = ls_iterations
    if integrator is not None:
        model.opt.integrator = INTEGRATORS[integrator]
    if cone is not None:
        model.opt.cone = CONES[cone]
    return model


def cfrc_ext(data: mjx.Data) -> jax.Array:
    """[nbody, 6] external forces; ``Data._impl`` since MJX 3.3 (the old name warns)."""
    impl = getattr(data, "_impl", None)
    return impl.cfrc_ext if impl is not None and hasattr(impl, "cfrc_ext") else data.cfrc_ext


class LocomotionEnv(Env):
    """A gym locomotion model as a contextual MJX task; one unbatched env.

    Subclasses set ``xml``, ``torso``, ``observation_size``, ``action_size`` and the ``_get_*``
    hooks; the config has ``timestep``, ``frame_skip``, solver and ``reset_noise_scale`` fields.
    """

    discrete = False
    xml: str = ""
    torso: str = "torso"

    def __init__(self, config):
        self._config = config
        self._mj_model = load_model(
            self.xml, timestep=config.timestep, solver_iterations=config.solver_iterations,
            ls_iterations=config.ls_iterations, integrator=getattr(config, "integrator", None),
            cone=getattr(config, "cone", None))
        # this process's own device (mjx's default is process 0's over several processes)
        device = jax.local_devices()[0]
        self._mjx_model = mjx.put_model(self._mj_model, device=device)
        self._data0 = mjx.make_data(self._mjx_model, device=device)
        self._torso_id = mujoco.mj_name2id(self._mj_model, mujoco.mjtObj.mjOBJ_BODY, self.torso)
        # qpos addresses of free-joint quaternions, renormalised after the reset noise
        free = [self._mj_model.jnt_qposadr[j] for j in range(self._mj_model.njnt)
                if self._mj_model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        self._quat_slices = tuple((int(a) + 3, int(a) + 7) for a in free)

    # --- properties -----------------------------------------------------------------------
    @property
    def config(self):
        return self._config

    @property
    def mj_model(self) -> mujoco.MjModel:
        """The CPU model MJX steps (the same options), for agreement tests and rendering."""
        return self._mj_model

    @property
    def mjx_model(self) -> mjx.Model:
        return self._mjx_model

    @property
    def dt(self) -> float:
        """Seconds per action: timestep x frame_skip (0.05)."""
        return self._config.timestep * self._config.frame_skip

    @property
    def goal_feature_size(self) -> int:
        return int(self.goal_features(self.default_params()).shape[-1])

    # --- the task's parts -----------------------------------------------------------------
    @abc.abstractmethod
    def default_params(self) -> jax.Array:
        """The default task parameter, [1] float32."""

    @abc.abstractmethod
    def goal_features(self, goal: jax.Array) -> jax.Array:
        """What a task-conditioned expert is told about ``goal`` ([..., 1] -> [..., k])."""

    @abc.abstractmethod
    def reward_scales(self) -> dict[str, float]:
        """The weight of each raw reward term."""

    @abc.abstractmethod
    def _get_obs(self, data: mjx.Data) -> jax.Array: ...

    @abc.abstractmethod
    def _get_reward(self, before: mjx.Data, after: mjx.Data, action: jax.Array,
                    goal: jax.Array) -> dict[str, jax.Array]: ...

    @abc.abstractmethod
    def _get_termination(self, data: mjx.Data) -> jax.Array: ...

    def _post_step(self, data: mjx.Data) -> mjx.Data:
        """Hook after the frame skip (the ant computes its contact forces here)."""
        return data

    def _metrics(self, data: mjx.Data, before: mjx.Data, goal: jax.Array) -> dict:
        """Task-specific metrics besides the reward terms (same keys after reset and step)."""
        return {}

    # --- reset / step -----------------------------------------------------------------------
    def reset(self, key: jax.Array, *, params: jax.Array | None = None) -> State:
        """A fresh episode on task ``params`` [1] (default :meth:`default_params`): gym's
        reset noise around ``qpos0``.
        """
        goal = self.default_params() if params is None else jnp.asarray(params, jnp.float32)
        goal = jnp.reshape(goal, (1,))
        key_pos, key_vel = jax.random.split(key)
        m = self._mj_model
        noise = self._config.reset_noise_scale
        qpos = jnp.asarray(m.qpos0, jnp.float32) + jax.random.uniform(
            key_pos, (m.nq,), minval=-noise, maxval=noise)
        for start, stop in self._quat_slices:
            quat = qpos[start:stop]
            qpos = qpos.at[start:stop].set(quat / jnp.linalg.norm(quat))
        qvel = noise * jax.random.normal(key_vel, (m.nv,))
        data = self._data0.replace(qpos=qpos, qvel=qvel, ctrl=jnp.zeros(m.nu))
        data = mjx.kinematics(self._mjx_model, data)
        zero = jnp.zeros(())
        metrics = {f"reward/{k}": zero for k in self.reward_scales()}
        metrics.update({k: zero * v for k, v in self._metrics(data, data, goal).items()})
        return State(data=data, obs=self._get_obs(data), reward=zero, done=zero,
                     metrics=metrics, info={"goal": goal})

    def reset_from(self, state: State, key: jax.Array) -> State:
        """The next episode on the same task (the training wrapper's auto-reset)."""
        return self.reset(key, params=state.info["goal"])

    def physics_step(self, data: mjx.Data, action: jax.Array) -> mjx.Data:
        """``frame_skip`` MJX steps under ``action`` (already clipped)."""
        data = data.replace(ctrl=action)
        data = jax.lax.fori_loop(0, self._config.frame_skip,
                                 lambda _, d: physics.step(self._mjx_model, d), data)
        return self._post_step(data)

    def step(self, state: State, action: jax.Array) -> State:
        """One action ([action_size], clipped to [-1, 1]) held for ``frame_skip`` substeps."""
        goal = state.info["goal"]
        action = jnp.clip(action, -1.0, 1.0)
        data = self.physics_step(state.data, action)
        terms = self._get_reward(state.data, data, action, goal)
        scales = self.reward_scales()
        reward = sum(scales[k] * v for k, v in terms.items())
        metrics = {f"reward/{k}": scales[k] * v for k, v in terms.items()}
        metrics.update(self._metrics(data, state.data, goal))
        return State(data=data, obs=self._get_obs(data), reward=reward,
                     done=self._get_termination(data), metrics=metrics, info=state.info)


def task_params(values: np.ndarray) -> np.ndarray:
    """[n] task parameters as the [n, 1] float32 array of a TaskSuite."""
    return np.asarray(values, np.float32).reshape(-1, 1)
