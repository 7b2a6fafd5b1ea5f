"""Maze2D-medium (appendix B.1.1) as an MJX task: a point mass navigating D4RL's medium maze.

D4RL's ``point_maze`` in grid coordinates (x the row, y the column): a sphere on two slide
joints, no gravity, Euler at 0.01 s, velocity clipped to +/-5. The goal cell is ``info["goal"]``,
so all 26 tasks share a program; reward 1 within 0.5 of the goal; 600 steps, no termination.
Test tasks 1, 6, 10, 12, 25 (appendix B.2.2); departures: docs/chapter2.md.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxthesis.core import physics
from jaxthesis.core.config import ConfigError, param, validate
from jaxthesis.core.physics import mjx
from jaxthesis.rl.env import Env, State

# D4RL's MEDIUM_MAZE; 'G' is D4RL's fixed goal marker, a free cell like 'O'.
MEDIUM_MAZE = (
    "########",
    "#OO##OO#",
    "#OO#OOO#",
    "##OOO###",
    "#OO#OOO#",
    "#O#OO#O#",
    "#OOO#OG#",
    "########",
)
# Appendix B.2.2: indices into the row-major list of free cells, and the cells they name.
TRAIN_TASKS = (0, 2, 3, 4, 5, 7, 8, 9, 11, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24)
TEST_TASKS = (1, 6, 10, 12, 25)
TRAIN_GOALS = (
    (1, 1), (1, 5), (1, 6), (2, 1), (2, 2), (2, 5), (2, 6), (3, 2), (3, 4), (4, 2), (4, 4),
    (4, 5), (4, 6), (5, 1), (5, 3), (5, 4), (5, 6), (6, 1), (6, 2), (6, 3), (6, 5),
)
TEST_GOALS = ((1, 2), (2, 4), (3, 3), (4, 1), (6, 6))

PARTICLE_RADIUS = 0.1
OBSERVATION_SIZE = 4  # x, y, vx, vy
ACTION_SIZE = 2


@dataclasses.dataclass(frozen=True)
class Maze2DConfig:
    """Maze2D-medium's numbers; the defaults are D4RL's and appendix B's."""

    episode_length: int = param(600, "steps per episode (D4RL maze2d-medium: 600)", low=1)
    goal_radius: float = param(
        0.5, "sparse reward radius around the goal (D4RL: 0.5)", low=0, low_inclusive=False
    )
    goal_reward: float = param(1.0, "scale of the sparse goal reward term", low=0)
    max_velocity: float = param(
        5.0, "joint speed clip applied before each step (D4RL: 5)", low=0, low_inclusive=False
    )
    reset_position_noise: float = param(
        0.1, "half-width of the uniform position noise at reset (D4RL: 0.1; above 0.39 a "
        "start could touch a wall)", low=0, high=0.39,
    )
    reset_velocity_noise: float = param(
        0.1, "std of the Gaussian velocity at reset (D4RL: 0.1)", low=0
    )
    timestep: float = param(0.01, "physics timestep in s (D4RL: 0.01)", low=0,
                            low_inclusive=False)
    gear: float = param(100.0, "motor gear: force per unit control (D4RL: 100)", low=0,
                        low_inclusive=False)
    damping: float = param(1.0, "slide-joint damping (D4RL: 1)", low=0)
    solver_iterations: int = param(
        20, "constraint solver iterations (D4RL: 20; one frictionless contact converges in 1-2)",
        low=1,
    )


def default_config() -> Maze2DConfig:
    """Maze2D-medium as D4RL and appendix B define it."""
    return Maze2DConfig()


# --- layout ---------------------------------------------------------------------------------
def wall_mask(layout: tuple[str, ...]) -> np.ndarray:
    """[R, C] bool, True on '#'; ConfigError for ragged rows or a character not '#', 'O', 'G'."""
    if len({len(row) for row in layout}) != 1:
        raise ConfigError(f"layout: rows differ in length: {[len(r) for r in layout]}")
    bad = sorted({ch for row in layout for ch in row} - set("#OG"))
    if bad:
        raise ConfigError(f"layout: unknown cell {bad[0]!r}; expected '#', 'O' or 'G'")
    return np.array([[ch == "#" for ch in row] for row in layout], bool)


def free_cells(layout: tuple[str, ...] = MEDIUM_MAZE) -> np.ndarray:
    """[n_free, 2] int32 (row, col) of the free cells in row-major order: task i's goal."""
    return np.argwhere(~wall_mask(layout)).astype(np.int32)


def wall_boxes(layout: tuple[str, ...]) -> list[tuple[int, int, int, int]]:
    """(row0, col0, n_rows, n_cols) rectangles covering the walls: each row run grown down."""
    wall = wall_mask(layout)
    covered = np.zeros_like(wall)
    boxes = []
    n_r, n_c = wall.shape
    for r in range(n_r):
        for c in range(n_c):
            if not wall[r, c] or covered[r, c]:
                continue
            w = 1
            while c + w < n_c and wall[r, c + w] and not covered[r, c + w]:
                w += 1
            h = 1
            while r + h < n_r and np.all(wall[r + h, c : c + w] & ~covered[r + h, c : c + w]):
                h += 1
            covered[r : r + h, c : c + w] = True
            boxes.append((r, c, h, w))
    return boxes


def maze_xml(layout: tuple[str, ...], config: Maze2DConfig) -> str:
    """The MJCF of the point-mass maze (D4RL's ``point_maze`` in grid coordinates)."""
    walls = "\n".join(
        f'    <geom name="wall_{i}" type="box" pos="{r + (h - 1) / 2} {c + (w - 1) / 2} 0" '
        f'size="{h / 2} {w / 2} 0.2"/>'
        for i, (r, c, h, w) in enumerate(wall_boxes(layout))
    )
    return f"""<mujoco model="maze2d">
  <compiler inertiafromgeom="true" angle="radian"/>
  <option timestep="{config.timestep}" gravity="0 0 0" integrator="Euler"
          iterations="{config.solver_iterations}"/>
  <default>
    <joint damping="{config.damping}" limited="false"/>
    <geom friction=".5 .1 .1" density="1000" margin="0" condim="1" contype="2"
          conaffinity="1"/>
  </default>
  <worldbody>
    <body name="particle" pos="0 0 0">
      <geom name="particle_geom" type="sphere" size="{PARTICLE_RADIUS}" contype="1"/>
      <joint name="ball_x" type="slide" pos="0 0 0" axis="1 0 0"/>
      <joint name="ball_y" type="slide" pos="0 0 0" axis="0 1 0"/>
    </body>
{walls}
  </worldbody>
  <actuator>
    <motor joint="ball_x" ctrlrange="-1 1" ctrllimited="true" gear="{config.gear}"/>
    <motor joint="ball_y" ctrlrange="-1 1" ctrllimited="true" gear="{config.gear}"/>
  </actuator>
</mujoco>
"""


# --- the task -------------------------------------------------------------------------------
class Maze2D(Env):
    """The point-mass maze; one unbatched env. ``reset(key, params=goal)`` takes a [2] goal cell
    (default 'G'); ``reset_from(state, key)`` keeps the goal.
    """

    discrete = False

    def __init__(self, config: Maze2DConfig | None = None, *,
                 layout: tuple[str, ...] = MEDIUM_MAZE):
        self._config = validate(config if config is not None else default_config())
        self._layout = tuple(layout)
        self._free = free_cells(self._layout)
        self._mj_model = mujoco.MjModel.from_xml_string(maze_xml(self._layout, self._config))
        # this process's own device (mjx's default is process 0's over several processes)
        device = jax.local_devices()[0]
        self._mjx_model = mjx.put_model(self._mj_model, device=device)
        self._data0 = mjx.make_data(self._mjx_model, device=device)
        marked = [(r, c) for r, row in enumerate(self._layout) for c, ch in enumerate(row)
                  if ch == "G"]
        self._default_goal = np.asarray(marked[0] if marked else self._free[-1], np.float32)

    # --- properties -----------------------------------------------------------------------
    @property
    def config(self) -> Maze2DConfig:
        return self._config

    @property
    def layout(self) -> tuple[str, ...]:
        return self._layout

    @property
    def free_cells(self) -> np.ndarray:
        """[n_free, 2] int32 free cells, row-major: the goal of task i is row i."""
        return self._free

    @property
    def mj_model(self) -> mujoco.MjModel:
        return self._mj_model

    @property
    def mjx_model(self) -> mjx.Model:
        return self._mjx_model

    @property
    def observation_size(self) -> int:
        return OBSERVATION_SIZE

    @property
    def action_size(self) -> int:
        return ACTION_SIZE

    @property
    def dt(self) -> float:
        return self._config.timestep

    def reward_scales(self) -> dict[str, float]:
        return {"goal": self._config.goal_reward}

    def default_params(self) -> jax.Array:
        """The layout's 'G' cell as a [2] float32 goal."""
        return jnp.asarray(self._default_goal)

    # --- reset / step -----------------------------------------------------------------------
    def reset(self, key: jax.Array, *, params: jax.Array | None = None) -> State:
        """A fresh episode on goal ``params`` [2]: a random free cell + U(+/-0.1), velocity
        0.1 N(0, 1).
        """
        cfg = self._config
        goal = self.default_params() if params is None else jnp.asarray(params, jnp.float32)
        key_cell, key_pos, key_vel = jax.random.split(key, 3)
        free = jnp.asarray(self._free, jnp.float32)
        cell = free[jax.random.randint(key_cell, (), 0, free.shape[0])]
        noise = cfg.reset_position_noise
        qpos = cell + jax.random.uniform(key_pos, (2,), minval=-noise, maxval=noise)
        qvel = cfg.reset_velocity_noise * jax.random.normal(key_vel, (2,))
        data = self._data0.replace(qpos=qpos, qvel=qvel, ctrl=jnp.zeros(ACTION_SIZE))
        obs = self._get_obs(data)
        zero = jnp.zeros(())
        metrics = {"success": zero, "distance": jnp.linalg.norm(obs[:2] - goal)}
        metrics.update({f"reward/{k}": zero for k in self.reward_scales()})
        return State(data=data, obs=obs, reward=zero, done=zero, metrics=metrics,
                     info={"goal": goal})

    def reset_from(self, state: State, key: jax.Array) -> State:
        """The next episode on the same goal (used by the training wrapper's auto-reset)."""
        return self.reset(key, params=state.info["goal"])

    def step(self, state: State, action: jax.Array) -> State:
        """One physics step (``timestep``, 0.01 s) under ``action`` ([2], clipped to [-1, 1])."""
        cfg = self._config
        goal = state.info["goal"]
        ctrl = jnp.clip(action, -1.0, 1.0)
        vmax = cfg.max_velocity
        data = state.data.replace(qvel=jnp.clip(state.data.qvel, -vmax, vmax), ctrl=ctrl)
        data = physics.step(self._mjx_model, data)
        obs = self._get_obs(data)
        terms = self._get_reward(obs, goal)
        scales = self.reward_scales()
        reward = sum(scales[k] * v for k, v in terms.items())
        metrics = {
            "success": terms["goal"],
            "distance": jnp.linalg.norm(obs[:2] - goal),
            **{f"reward/{k}": scales[k] * v for k, v in terms.items()},
        }
        return State(data=data, obs=obs, reward=reward, done=self._get_termination(obs),
                     metrics=metrics, info=state.info)

    # --- task terms -------------------------------------------------------------------------
    def _get_obs(self, data: mjx.Data) -> jax.Array:
        """[4] position and velocity in grid coordinates."""
        return jnp.concatenate([data.qpos, data.qvel]).astype(jnp.float32)

    def _get_reward(self, obs: jax.Array, goal: jax.Array) -> dict[str, jax.Array]:
        """Raw reward terms: ``goal`` is 1 within ``goal_radius`` of the goal (D4RL sparse)."""
        return {"goal": goal_reached(obs[:2], goal, self._config.goal_radius)}

    def _get_termination(self, obs: jax.Array) -> jax.Array:
        """Maze2D never terminates (D4RL: ``done = False``); only the time limit ends it."""
        return jnp.zeros((), jnp.float32)


def goal_reached(position: jax.Array, goal: jax.Array, radius: float) -> jax.Array:
    """1.0 where ``|position - goal| <= radius``, else 0.0 ([..., 2] -> [...])."""
    dist = jnp.linalg.norm(position - goal, axis=-1)
    return (dist <= radius).astype(jnp.float32)
