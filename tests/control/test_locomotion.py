"""Cheetah-Velocity and Ant-Direction: splits, observations, reward and termination rules on
hand-made states, the action clip, agreement with CPU MuJoCo's ``mj_step``, and config errors.

One jitted unbatched ``reset`` and ``step`` per task are compiled once (module fixtures, ~20 s
each on the 2-core CPU) and every physics case runs through them; the reward and termination
rules are also checked on hand-made ``mjx.Data`` outside any physics.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxthesis.control import ant, cheetah
from jaxthesis.control.locomotion import cfrc_ext
from jaxthesis.control.registry import SUITE_NAMES, make_env, task_suite
from jaxthesis.core.config import ConfigError

STEPS = 12  # open-loop actions of the agreement tests (60 substeps, 0.6 s)


def _commit(tree):
    # jit keys its cache on whether inputs are committed to a device: commit everything so
    # that eager-built and step-returned states share one compile
    return jax.device_put(tree, jax.devices()[0])


def _compiled(name):
    env = make_env(name)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    state = _commit(reset(jax.random.PRNGKey(0), params=jnp.array([1.0])))
    jax.block_until_ready(step(state, _commit(jnp.zeros(env.action_size))))
    return env, reset, step


@pytest.fixture(scope="module")
def cheetah_fns():
    return _compiled("cheetah-velocity")


@pytest.fixture(scope="module")
def ant_fns():
    return _compiled("ant-direction")


# --- splits -----------------------------------------------------------------------------------
def test_cheetah_goals_and_split():
    suite = task_suite("cheetah-velocity")
    np.testing.assert_allclose(suite.params[:, 0], np.linspace(0.075, 3.0, 40), rtol=1e-6)
    assert suite.test == (2, 7, 15, 23, 26) and len(suite.train) == 35
    # 0.075 + i * 0.075: the test goals are 0.225, 0.6, 1.2, 1.8, 2.025 m/s
    np.testing.assert_allclose(suite.params[list(suite.test), 0], [0.225, 0.6, 1.2, 1.8, 2.025],
                               rtol=1e-6)
    assert suite.param_names == ("goal_velocity",)


def test_ant_directions_and_split():
    suite = task_suite("ant-direction")
    dirs = suite.params[:, 0]
    assert suite.num_tasks == 50 and len(suite.train) == 45 and len(suite.test) == 5
    np.testing.assert_allclose(sorted(dirs[list(suite.test)]),
                               sorted(ant.TEST_DIRECTIONS), rtol=1e-6)
    assert suite.test == (4, 8, 11, 25, 33)
    assert np.all(np.diff(dirs) > 0) and dirs.min() >= 0 and dirs.max() < 2 * np.pi
    # the documented rule, recomputed here
    train = np.round(np.random.default_rng(0).uniform(0, 2 * np.pi, 45), 3)
    np.testing.assert_allclose(np.sort(dirs[list(suite.train)]), np.sort(train), rtol=1e-6)


def test_registry_lists_the_new_suites():
    assert {"maze2d", "cheetah-velocity", "ant-direction"} <= set(SUITE_NAMES)
    with pytest.raises(ConfigError, match="'cheetah-velocity'"):
        make_env("cheetah-speed")


# --- observations -----------------------------------------------------------------------------
@pytest.mark.parametrize("name, size", [("cheetah-velocity", 20), ("ant-direction", 27)])
def test_observation_size_and_goal_not_observed(name, size, request):
    env, reset, _ = request.getfixturevalue(
        "cheetah_fns" if name == "cheetah-velocity" else "ant_fns")
    key = jax.random.PRNGKey(3)
    a = reset(key, params=jnp.array([0.3]))
    b = reset(key, params=jnp.array([2.9]))
    assert a.obs.shape == (size,) == (env.observation_size,)
    np.testing.assert_array_equal(a.obs, b.obs)  # the task parameter is not observed...
    np.testing.assert_allclose(b.info["goal"], [2.9])  # ...but carried in the state
    other = reset(jax.random.PRNGKey(4), params=jnp.array([0.3]))
    assert not np.allclose(a.obs, other.obs)  # the reset noise differs per key


def test_cheetah_observation_layout(cheetah_fns):
    env, reset, _ = cheetah_fns
    state = reset(jax.random.PRNGKey(5), params=jnp.array([1.0]))
    data, obs = state.data, np.asarray(state.obs)
    np.testing.assert_allclose(obs[:8], data.qpos[1:])
    np.testing.assert_allclose(obs[8:17], data.qvel)
    torso = mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    np.testing.assert_allclose(obs[17:], data.xpos[torso], atol=1e-6)
    # the torso starts at gym's (qpos[0], 0, 0.7 + qpos[1]) after the reset noise
    np.testing.assert_allclose(obs[17:], [data.qpos[0], 0.0, 0.7 + data.qpos[1]], atol=1e-6)
    assert np.all(np.abs(data.qpos - env.mj_model.qpos0) <= 0.1 + 1e-6)


def test_ant_observation_layout_and_unit_quaternion(ant_fns):
    _, reset, _ = ant_fns
    state = reset(jax.random.PRNGKey(6), params=jnp.array([1.0]))
    obs = np.asarray(state.obs)
    np.testing.assert_allclose(obs[:13], state.data.qpos[2:])
    np.testing.assert_allclose(obs[13:], state.data.qvel)
    np.testing.assert_allclose(np.linalg.norm(state.data.qpos[3:7]), 1.0, rtol=1e-6)


# --- reward and termination on hand-made states -----------------------------------------------
def test_cheetah_reward_terms_by_hand(cheetah_fns):
    env, reset, _ = cheetah_fns
    before = reset(jax.random.PRNGKey(0)).data
    before = before.replace(qpos=before.qpos.at[0].set(1.0))
    after = before.replace(qpos=before.qpos.at[0].set(1.1))
    action = jnp.array([1.0, -1.0, 0.5, 0.0, 0.0, 0.0])
    terms = env._get_reward(before, after, action, jnp.array([1.5]))
    # v_x = 0.1 / 0.05 = 2.0 -> -|2.0 - 1.5| = -0.5; ||a||^2 = 1 + 1 + 0.25 = 2.25
    np.testing.assert_allclose(terms["velocity"], -0.5, rtol=1e-5)
    np.testing.assert_allclose(terms["control"], 2.25, rtol=1e-6)
    scales = env.reward_scales()
    reward = sum(scales[k] * v for k, v in terms.items())
    np.testing.assert_allclose(reward, -0.5 - 0.05 * 2.25, rtol=1e-5)  # -0.6125
    assert float(env._get_termination(after)) == 0.0


def test_ant_reward_terms_by_hand(ant_fns):
    env, reset, _ = ant_fns
    before = reset(jax.random.PRNGKey(0)).data
    torso = 1
    xpos = before.xpos.at[torso, :2].set(jnp.array([0.0, 0.0]))
    before = before.replace(xpos=xpos)
    after = before.replace(xpos=xpos.at[torso, :2].set(jnp.array([0.1, 0.05])))
    forces = jnp.zeros_like(cfrc_ext(after)).at[2].set(jnp.array([2.0, -0.5, 0, 0, 0, 0.0]))
    after = after.replace(_impl=after._impl.replace(cfrc_ext=forces))
    action = jnp.full(8, 0.5)
    terms = env._get_reward(before, after, action, jnp.array([np.pi / 2]))
    # v = (0.1, 0.05) / 0.05 = (2, 1); along (cos, sin)(pi/2) = (0, 1): 1.0
    np.testing.assert_allclose(terms["forward"], 1.0, atol=1e-5)
    np.testing.assert_allclose(terms["control"], 8 * 0.25, rtol=1e-6)
    # clip(2, -1, 1)^2 + clip(-0.5)^2 = 1 + 0.25
    np.testing.assert_allclose(terms["contact"], 1.25, rtol=1e-6)
    scales = env.reward_scales()
    reward = sum(scales[k] * v for k, v in terms.items())
    np.testing.assert_allclose(reward, 1.0 - 0.5 * 2.0 - 0.5e-3 * 1.25 + 1.0, rtol=1e-5)


@pytest.mark.parametrize("z, nan, done", [
    (0.55, False, 0.0), (0.2, False, 0.0), (1.0, False, 0.0),  # inclusive bounds
    (0.19, False, 1.0), (1.01, False, 1.0), (0.55, True, 1.0),  # fallen, jumped, blew up
])
def test_ant_termination_rule(ant_fns, z, nan, done):
    env, reset, _ = ant_fns
    data = reset(jax.random.PRNGKey(0)).data
    data = data.replace(qpos=data.qpos.at[2].set(z),
                        qvel=data.qvel.at[5].set(jnp.nan if nan else 0.0))
    assert float(env._get_termination(data)) == done


def test_step_reward_is_the_sum_of_its_terms_and_actions_are_clipped(cheetah_fns):
    env, reset, step = cheetah_fns
    state = _commit(reset(jax.random.PRNGKey(7), params=jnp.array([2.0])))
    a = step(state, _commit(jnp.array([3.0, -2.0, 1.0, -1.0, 0.5, 0.0])))
    b = step(state, _commit(jnp.array([1.0, -1.0, 1.0, -1.0, 0.5, 0.0])))
    np.testing.assert_array_equal(a.obs, b.obs)  # beyond the actuator range acts as +/-1
    np.testing.assert_allclose(a.reward, b.reward)
    v = (a.data.qpos[0] - state.data.qpos[0]) / 0.05
    np.testing.assert_allclose(a.reward, -abs(v - 2.0) - 0.05 * 4.25, rtol=1e-5)
    np.testing.assert_allclose(a.metrics["reward/velocity"] + a.metrics["reward/control"],
                               a.reward, rtol=1e-6)
    assert float(a.done) == 0.0


# --- MJX against CPU MuJoCo -------------------------------------------------------------------
def _cpu_from(env, state):
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(state.data.qpos, np.float64)
    d.qvel[:] = np.asarray(state.data.qvel, np.float64)
    mujoco.mj_forward(m, d)
    return m, d


def _cpu_step(m, d, action, frame_skip=5):
    d.ctrl[:] = np.clip(action, -1, 1)
    contacts = 0
    for _ in range(frame_skip):
        mujoco.mj_step(m, d)
        contacts = max(contacts, d.ncon)
    return contacts


def test_cheetah_mjx_agrees_with_mj_step(cheetah_fns):
    """12 open-loop actions from a reset: the cheetah drops onto its feet and pushes."""
    env, reset, step = cheetah_fns
    state = _commit(reset(jax.random.PRNGKey(11), params=jnp.array([1.0])))
    m, d = _cpu_from(env, state)
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, 6))
    touched = 0
    for a in actions:
        x_before = d.qpos[0]
        touched = max(touched, _cpu_step(m, d, a))
        state = step(state, _commit(jnp.asarray(a, jnp.float32)))
        np.testing.assert_allclose(state.data.qpos, d.qpos, atol=2e-3)
        np.testing.assert_allclose(state.data.qvel, d.qvel, atol=5e-2)
        obs = np.concatenate([d.qpos[1:], d.qvel, d.xpos[1]])  # xpos: as after mj_step
        np.testing.assert_allclose(state.obs, obs, atol=5e-2)
        reward = -abs((d.qpos[0] - x_before) / 0.05 - 1.0) - 0.05 * np.sum(a**2)
        np.testing.assert_allclose(state.reward, reward, atol=2e-2)
    assert touched > 0  # the feet reached the floor: contacts were part of the comparison


def test_ant_mjx_agrees_with_mj_step(ant_fns):
    """12 open-loop actions from a reset, contact forces (cfrc_ext) included."""
    env, reset, step = ant_fns
    state = _commit(reset(jax.random.PRNGKey(12), params=jnp.array([0.904])))
    m, d = _cpu_from(env, state)
    actions = np.random.default_rng(1).uniform(-1, 1, (STEPS, 8))
    touched = 0
    direction = np.array([np.cos(0.904), np.sin(0.904)])
    for a in actions:
        xy_before = d.xpos[1, :2].copy()
        touched = max(touched, _cpu_step(m, d, a))
        mujoco.mj_rnePostConstraint(m, d)
        state = step(state, _commit(jnp.asarray(a, jnp.float32)))
        np.testing.assert_allclose(state.data.qpos, d.qpos, atol=2e-3)
        np.testing.assert_allclose(state.data.qvel, d.qvel, atol=5e-2)
        contact = np.sum(np.square(np.clip(d.cfrc_ext, -1, 1)))
        np.testing.assert_allclose(-state.metrics["reward/contact"] / 0.5e-3, contact,
                                   atol=0.05 + 0.02 * contact)
        forward = (d.xpos[1, :2] - xy_before) @ direction / 0.05
        np.testing.assert_allclose(state.metrics["reward/forward"], forward, atol=2e-2)
        assert float(state.done) == float(not 0.2 <= d.qpos[2] <= 1.0)
    assert touched > 0


# --- config errors ----------------------------------------------------------------------------
def test_bad_configs_name_the_field():
    with pytest.raises(ConfigError, match="^frame_skip"):
        make_env("cheetah-velocity", frame_skip=0)
    with pytest.raises(ConfigError, match="^integrator"):
        make_env("ant-direction", integrator="RK5")
    with pytest.raises(ConfigError, match="^healthy_z_low"):
        make_env("ant-direction", healthy_z_low=1.5)
    with pytest.raises(ConfigError, match="^episode_lenght: not a field"):
        make_env("cheetah-velocity", episode_lenght=5)
    with pytest.raises(ConfigError, match="^reset_noise_scale"):
        cheetah.CheetahVelocity(cheetah.CheetahConfig(reset_noise_scale=-0.1))
