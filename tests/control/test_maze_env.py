"""Maze2D-medium: layout and splits, reset, reward and termination on hand-made states, the
velocity clip, agreement with CPU MuJoCo's ``mj_step``, and the registry's errors.

One jitted unbatched ``step`` is compiled once (module fixture) and every physics case runs
through it with states edited in between.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxthesis.control import maze2d
from jaxthesis.control.registry import SUITE_NAMES, make_env, task_suite
from jaxthesis.core.config import ConfigError

MASS = 4.0 / 3.0 * np.pi * 0.1**3 * 1000.0  # the sphere: radius 0.1, density 1000 -> 4.18879 kg
H = 0.01


@pytest.fixture(scope="module")
def env():
    return make_env("maze2d")


def _commit(tree):
    # jit keys its cache on whether inputs are committed to a device: states built eagerly are
    # not, states that a jitted step returns are; committing both keeps one compile
    return jax.device_put(tree, jax.devices()[0])


@pytest.fixture(scope="module")
def step(env):
    fn = jax.jit(env.step)
    state = _commit(env.reset(jax.random.PRNGKey(0), params=jnp.array([1.0, 2.0])))
    jax.block_until_ready(fn(state, _commit(jnp.zeros(2))))  # compile once, here
    return fn


def _at(env, pos, vel, goal):
    state = env.reset(jax.random.PRNGKey(1), params=jnp.asarray(goal, jnp.float32))
    data = state.data.replace(qpos=jnp.asarray(pos, jnp.float32),
                              qvel=jnp.asarray(vel, jnp.float32))
    return _commit(state.replace(data=data, obs=jnp.concatenate([data.qpos, data.qvel])))


def test_layout_free_cells_and_splits():
    free = maze2d.free_cells()
    assert free.shape == (26, 2)  # appendix B.2.2: 26 empty cells
    np.testing.assert_array_equal(free[list(maze2d.TRAIN_TASKS)], maze2d.TRAIN_GOALS)
    np.testing.assert_array_equal(free[list(maze2d.TEST_TASKS)], maze2d.TEST_GOALS)
    suite = task_suite("maze2d")
    assert len(suite.train) == 21 and len(suite.test) == 5
    assert not set(suite.train) & set(suite.test)
    assert sorted(suite.train + suite.test) == list(range(26))
    assert [tuple(int(v) for v in suite.params[i]) for i in suite.test] == list(
        maze2d.TEST_GOALS)
    assert suite.split_of(25) == "test" and suite.split_of(24) == "train"


def test_wall_boxes_cover_exactly_the_walls():
    wall = maze2d.wall_mask(maze2d.MEDIUM_MAZE)
    count = np.zeros(wall.shape, int)
    for r, c, h, w in maze2d.wall_boxes(maze2d.MEDIUM_MAZE):
        count[r : r + h, c : c + w] += 1
    np.testing.assert_array_equal(count, wall.astype(int))  # disjoint, and only walls


def test_reset_observation_in_a_free_cell_without_the_goal(env):
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    goal_a, goal_b = jnp.array([1.0, 1.0]), jnp.array([6.0, 6.0])
    a = jax.vmap(lambda k: env.reset(k, params=goal_a))(keys)
    b = jax.vmap(lambda k: env.reset(k, params=goal_b))(keys)
    assert a.obs.shape == (64, env.observation_size) == (64, 4)
    np.testing.assert_array_equal(a.obs, b.obs)  # the goal is not observed...
    np.testing.assert_array_equal(b.info["goal"][0], goal_b)  # ...but carried in the state
    cells = np.round(np.asarray(a.obs[:, :2])).astype(int)
    assert not maze2d.wall_mask(maze2d.MEDIUM_MAZE)[cells[:, 0], cells[:, 1]].any()
    assert np.all(np.abs(a.obs[:, :2] - cells) <= 0.1)
    assert 0.05 < float(jnp.std(a.obs[:, 2:])) < 0.2  # 0.1 N(0, 1)
    assert len({tuple(c) for c in cells}) > 10  # random free cells


@pytest.mark.parametrize("offset, reward", [
    ((0.45, 0.0), 1.0),     # |d| = 0.45 <= 0.5
    ((0.0, 0.5), 1.0),      # on the radius: D4RL's "<="
    ((0.36, 0.36), 0.0),    # |d| = 0.509
    ((0.55, 0.0), 0.0),
])
def test_sparse_reward_and_no_termination(env, step, offset, reward):
    goal = np.array([4.0, 4.0])  # cells (5, 4) and (4, 5) are free: no wall within reach
    # at rest with no force the particle stays put, so the post-step distance is |offset|
    nxt = step(_at(env, goal + np.array(offset), (0.0, 0.0), goal), _commit(jnp.zeros(2)))
    np.testing.assert_allclose(nxt.obs[:2], goal + np.array(offset), atol=1e-6)
    assert float(nxt.reward) == reward
    assert float(nxt.metrics["reward/goal"]) == reward
    assert float(nxt.done) == 0.0  # Maze2D never terminates; the time limit ends episodes


def test_velocity_clipped_before_the_step_and_action_clipped(env, step):
    # Euler with implicit damping: v' = (M v + h f) / (M + h b); speed 10 is clipped to 5 first
    # -> v' = 5 M / (M + 0.01) = 4.98809, x' = x + h v' = 3.0498809
    nxt = step(_at(env, (3.0, 3.0), (10.0, 0.0), (1.0, 1.0)), _commit(jnp.zeros(2)))
    v = 5.0 * MASS / (MASS + H * 1.0)
    np.testing.assert_allclose(nxt.obs, [3.0 + H * v, 3.0, v, 0.0], atol=1e-5)
    # from rest, action 3 acts as 1: v' = h 100 / (M + 0.01) = 0.238163
    nxt = step(_at(env, (3.0, 3.0), (0.0, 0.0), (1.0, 1.0)), _commit(jnp.array([3.0, -1.0])))
    v = H * 100.0 / (MASS + H)
    np.testing.assert_allclose(nxt.obs[2:], [v, -v], atol=1e-5)


def test_mjx_step_agrees_with_mj_step_through_wall_contacts(env, step):
    """40 open-loop steps from cell (1, 1) driven into its corner (walls at row 0 and col 0):
    MJX (float32) and CPU MuJoCo agree, contacts included."""
    actions = np.array([[-1.0, -1.0]] * 20 + [[1.0, -0.3]] * 10 + [[-0.5, 1.0]] * 10)
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = [1.1, 0.9]
    d.qvel[:] = [-0.5, 0.2]
    state = _at(env, d.qpos.copy(), d.qvel.copy(), (6.0, 6.0))
    touched = False
    for a in actions:
        d.qvel[:] = np.clip(d.qvel, -5.0, 5.0)  # what the env does before each step
        d.ctrl[:] = a
        mujoco.mj_step(m, d)
        touched |= d.ncon > 0 and np.any(d.efc_force != 0)
        state = step(state, _commit(jnp.asarray(a, jnp.float32)))
        np.testing.assert_allclose(state.obs[:2], d.qpos, atol=1e-4)
        np.testing.assert_allclose(state.obs[2:], d.qvel, atol=1e-3)
    assert touched  # the sequence really pushes the particle into the walls
    assert np.all(np.asarray(state.obs[:2]) > 0.5 + 0.1 - 0.01)  # and the walls held it


def test_registry_and_config_errors():
    with pytest.raises(ConfigError, match="'maze2d'"):
        make_env("maze3d")
    assert "maze2d" in SUITE_NAMES
    with pytest.raises(ConfigError, match="^episode_lenght: not a field"):
        make_env("maze2d", episode_lenght=5)
    with pytest.raises(ConfigError, match="^reset_position_noise"):
        make_env("maze2d", reset_position_noise=0.45)
    with pytest.raises(ConfigError, match="^goal_radius"):
        make_env("maze2d", goal_radius=0.0)
