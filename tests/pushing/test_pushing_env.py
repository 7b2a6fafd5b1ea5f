"""The MJX tasks: robot kinematics, band friction, contacts, success, rewards, resets.

Each scene compiles one batched step (B = 2) and one batched reset, shared by every test
through module-scoped fixtures, and the cases below run through those programs with states
edited in between (plus two physics-free ones: a 32-key reset and ``reset_done``). Step and
compile times on this CPU are in ``jaxthesis/pushing/env.py``.
"""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.pushing import mass as mass_lib
from jaxthesis.pushing import scene as scene_lib
from jaxthesis.pushing.cost import GRAVITY
from jaxthesis.pushing.registry import make_env

B = 2
FORWARD, LEFT, RIGHT, STOP = 0, 1, 2, 3


def _compile(name: str, **overrides) -> SimpleNamespace:
    env = make_env(name, batch_axis="envs", **overrides)
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step, axis_name="envs"))
    state = reset(jax.random.split(jax.random.PRNGKey(0), B))
    jax.block_until_ready(step(state, actions(STOP, STOP)))  # compile once, here
    return SimpleNamespace(env=env, reset=reset, step=step, state=state)


@pytest.fixture(scope="module")
def friction():
    return _compile("friction", reward="physics")


@pytest.fixture(scope="module")
def mass():
    return _compile("mass", reward="physics")


def place(env, state, *, robot=None, boxes=None, box_quat=None, box_z=None):
    """Edits the batch's poses: robot [(x, y, yaw)] * B, boxes [[(x, y, yaw)] * K] * B."""
    sc = env.scene
    q = np.array(state.data.qpos)
    for i in range(B):
        if robot is not None:
            x, y, yaw = robot[i]
            q[i, sc.robot_qpos : sc.robot_qpos + 7] = [
                x,
                y,
                0,
                np.cos(yaw / 2),
                0,
                0,
                np.sin(yaw / 2),
            ]
        for k, adr in enumerate(sc.box_qpos if boxes is not None else []):
            x, y, yaw = boxes[i][k]
            z = sc.box_size[k, 2] / 2 if box_z is None else box_z
            quat = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)] if box_quat is None else box_quat
            q[i, adr : adr + 7] = [x, y, z, *quat]
    data = state.data.replace(qpos=jnp.asarray(q), qvel=jnp.zeros_like(state.data.qvel))
    return state.replace(data=data)


def actions(*a: int) -> jax.Array:
    # always int32 arrays: a weakly typed action would compile a second program
    return jnp.asarray(a, jnp.int32)


def run(task, state, acts, n):
    for _ in range(n):
        state = task.step(state, actions(*acts))
    return state


def test_friction_reset_matches_table_a4(friction):
    obs = np.asarray(friction.state.obs)
    assert obs.shape == (B, 12)
    np.testing.assert_allclose(obs[0, 0:2], [-1.8, -0.4], atol=1e-6)  # robot x, y
    np.testing.assert_allclose(obs[0, 3:6], 0, atol=1e-6)  # roll, pitch, yaw
    np.testing.assert_allclose(obs[0, 6:9], [-1.2, -0.4, 0.36], atol=1e-6)  # box
    assert int(friction.state.info["step"][0]) == 0


def test_robot_speed_and_turning(friction):
    v, r, track = scene_lib.MAX_WHEEL_SPEED, scene_lib.WHEEL_RADIUS, scene_lib.TRACK_WIDTH
    far_box = [[(3.0, -2.4, 0.0)]] * B
    state = place(
        friction.env, friction.state, robot=[(-2.5, 1.5, 0.0), (-1.0, 1.5, 0.0)], boxes=far_box
    )
    state = run(friction, state, [FORWARD, LEFT], 3)  # accelerate
    obs0 = np.asarray(state.obs)
    state = run(friction, state, [FORWARD, LEFT], 5)
    obs1 = np.asarray(state.obs)
    speed = np.linalg.norm(obs1[0, :2] - obs0[0, :2]) / 0.5
    np.testing.assert_allclose(speed, r * v, rtol=0.03)  # wheel radius x omega = 0.526 m/s
    yaw_rate = np.unwrap([obs0[1, 5], obs1[1, 5]])
    yaw_rate = (yaw_rate[1] - yaw_rate[0]) / 0.5
    # [0.5v, -0.5v] turns left (counter-clockwise) at r (0.5v + 0.5v) / track = 1.40 rad/s
    np.testing.assert_allclose(yaw_rate, r * v / track, rtol=0.05)
    assert np.linalg.norm(obs1[1, :2] - [-1.0, 1.5]) < 0.02  # turns in place
    assert abs(obs1[0, 1] - 1.5) < 0.01 and abs(obs1[0, 5]) < 0.01  # drives straight
    state = run(friction, state, [STOP, RIGHT], 4)
    assert np.asarray(state.obs)[1, 5] < obs1[1, 5]  # turn_right turns clockwise


def _slide_mu(friction, state, floor_mu):
    """Slides a box lying on its side (footprint 0.72 x 0.45 m, 0.45 m high) on each band
    under a constant horizontal force F = 2 mu m g at its centre, and recovers mu from the
    acceleration a = F / m - mu g, fitted to the positions of five actions.

    (An impulsive start makes MuJoCo's four-corner box rock at mu = 0.8, and a 0.72 m tall
    box tips under any horizontal force when mu > 0.45 / 0.72, so a lying box under a steady
    force is the clean measurement.)"""
    env, sc = friction.env, friction.env.scene
    lying = [np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0]
    state = place(
        env,
        state,
        robot=[(-2.5, 2.0, 0.0), (-2.5, -2.0, 0.0)],
        boxes=[[(-1.8, -1.0, 0.0)], [(-1.8, 1.0, 0.0)]],
        box_quat=lying,
        box_z=0.225,
    )
    params = state.info["params"].replace(floor_mu=jnp.tile(jnp.asarray(floor_mu), (B, 1)))
    mass = float(params.box_mass[0, 0])
    band_mu = np.asarray(floor_mu)  # env 0 on y < 0, env 1 on y > 0
    force = 2 * band_mu * mass * GRAVITY
    xfrc = np.zeros(state.data.xfrc_applied.shape, np.float32)
    xfrc[:, sc.box_body[0], 0] = force
    state = state.replace(
        data=state.data.replace(xfrc_applied=jnp.asarray(xfrc)),
        info={**state.info, "params": params},
    )
    state = run(friction, state, [STOP, STOP], 1)
    xs = []
    for _ in range(6):
        xs.append(np.asarray(state.data.qpos[:, sc.box_qpos[0]]))
        state = run(friction, state, [STOP, STOP], 1)
    t = np.arange(6) * 0.1
    accel = np.array([2 * np.polyfit(t, np.array(xs)[:, i], 2)[0] for i in range(B)])
    return (force / mass - accel) / GRAVITY, state


def test_effective_mu_of_each_band(friction):
    mu, state = _slide_mu(friction, friction.state, [0.2, 0.8])
    np.testing.assert_allclose(mu, [0.2, 0.8], rtol=0.02)
    # box-floor contacts carry the band's mu, not max(box 0.5, band) (the contact list holds
    # both tiles' candidates; at mu = 0.8 the box may be between bounces at this instant)
    sc = friction.env.scene
    contact = state.data._impl.contact
    g1, g2 = np.asarray(contact.geom1), np.asarray(contact.geom2)
    on_box = np.maximum(g1, g2) == sc.box_geom[0]
    for band, want in zip(sc.band_geom, [0.2, 0.8], strict=True):
        pairs = on_box & (np.minimum(g1, g2) == band)
        assert pairs.sum() >= 4
        np.testing.assert_allclose(np.asarray(contact.friction[..., 0])[pairs], want, rtol=1e-6)
    assert (np.asarray(contact.dist[0])[on_box[0] & (g1[0] == sc.band_geom[0])] < 0).all()
    # The lying box (pitch pi/2, where Euler yaw is undefined) slides and barely turns (0.05
    # rad at mu = 0.8): E(t) is its sliding work mu m g dx (eq. 1.6) within 5 %, where its
    # Euler "yaw change" (2.8 rad on this step) would have added about 40 J; the step counts
    # as a tipped box.
    xy0 = np.asarray(state.data.qpos[:, sc.box_qpos[0]:sc.box_qpos[0] + 2])
    state = run(friction, state, [STOP, STOP], 1)
    moved = np.linalg.norm(np.asarray(state.data.qpos[:, sc.box_qpos[0]:sc.box_qpos[0] + 2])
                           - xy0, axis=-1)
    assert np.all(moved > 0.05)
    np.testing.assert_allclose(state.metrics["cost"], np.array([0.2, 0.8]) * 10.0 * GRAVITY
                               * moved, rtol=0.05)
    np.testing.assert_array_equal(state.metrics["box_tipped"], [1.0, 1.0])
    # other coefficients through params run in the same compiled program
    mu, _ = _slide_mu(friction, friction.state, [0.3, 0.6])
    np.testing.assert_allclose(mu, [0.3, 0.6], rtol=0.02)
    assert friction.step._cache_size() == 1


def test_friction_success_collision_truncation(friction):
    env = friction.env
    # env 0: the box inside the goal; env 1: the robot 2 mm from the x = -3.42 wall, facing it
    state = place(
        env,
        friction.state,
        robot=[(-1.8, -0.4, 0.0), (-3.42 + 0.257, 1.5, np.pi)],
        boxes=[[(2.0, 1.5, 0.0)], [(2.0, -1.5, 0.0)]],
    )
    state = run(friction, state, [STOP, FORWARD], 1)
    m = {k: np.asarray(v) for k, v in state.metrics.items()}
    np.testing.assert_array_equal(m["success"], [1, 0])
    np.testing.assert_array_equal(np.asarray(state.done), [1, 0])
    np.testing.assert_array_equal(m["collision"], [0, 1])
    np.testing.assert_allclose(np.asarray(state.reward), [10.0, -10.0])  # R and r_n
    np.testing.assert_allclose(m["reward/success"], [10.0, 0.0])
    np.testing.assert_allclose(m["reward/collision"], [0.0, -10.0])
    # the step limit truncates an unsuccessful episode (400 actions, table A.1)
    state = friction.state.replace(
        info={**friction.state.info, "step": jnp.full(B, 399, jnp.int32)}
    )
    state = run(friction, state, [STOP, STOP], 1)
    np.testing.assert_array_equal(np.asarray(state.done), [1, 1])
    np.testing.assert_array_equal(np.asarray(state.info["truncation"]), [1, 1])
    np.testing.assert_allclose(np.asarray(state.reward), [-1.0, -1.0])  # r_e
    np.testing.assert_array_equal(np.asarray(state.metrics["alpha"]), [0, 0])  # box unmoved


def test_push_reward_uses_bounds_shared_by_the_batch(friction):
    state, costs, pushed = friction.state, [], False
    for _ in range(10):
        state = friction.step(state, actions(FORWARD, STOP))  # env 0 pushes the box
        m = {k: np.asarray(v) for k, v in state.metrics.items()}
        costs.append(m["cost"])
        b = state.info["bounds"].step
        np.testing.assert_allclose(b.low[0], b.low[1])  # one set of bounds for the batch
        np.testing.assert_allclose(b.high[0], b.high[1])
        if m["push"][0]:
            pushed = True
            c = (m["cost"][0] - float(b.low[0])) / (float(b.high[0]) - float(b.low[0]))
            np.testing.assert_allclose(m["cost_normalized"][0], c, rtol=1e-5)  # eq. (1.10)
            np.testing.assert_allclose(state.reward[0], -0.5 * c, rtol=1e-5)  # eq. (1.16)
        np.testing.assert_allclose(state.reward[1], -1.0)  # env 1 idles: r_e
    assert pushed
    costs = np.array(costs)
    np.testing.assert_allclose(state.info["episode_cost"], costs.sum(0), rtol=1e-5)
    np.testing.assert_allclose(b.low[0], costs.min(), atol=1e-6)
    np.testing.assert_allclose(b.high[0], costs.max(), rtol=1e-6)
    # the box moved mostly on the low band: its cost is about mu m g dx with mu = 0.2
    box_dx = float(state.obs[0, 6] + 1.2)
    assert box_dx > 0.25
    np.testing.assert_allclose(costs[:, 0].sum(), 0.2 * 10 * GRAVITY * box_dx, rtol=0.15)
    # reset_done starts a new episode where done, keeping bounds and params
    state = state.replace(done=jnp.array([1.0, 0.0]))
    after = jax.jit(jax.vmap(friction.env.reset_done))(
        state, jax.random.split(jax.random.PRNGKey(1), B)
    )
    np.testing.assert_array_equal(np.asarray(after.info["step"]), [0, 10])
    np.testing.assert_allclose(after.obs[0], friction.state.obs[0], atol=1e-6)
    np.testing.assert_allclose(after.obs[1], state.obs[1])
    np.testing.assert_allclose(after.info["bounds"].step.high, state.info["bounds"].step.high)


def _push_pinned_and_free_box(task):
    """Env 0 pushes a box pinned against the x = 3.53 wall, env 1 one in the open (both on the
    slippery band); returns the last of 4 steps' metrics and rewards."""
    box_x = 3.53 - 0.225 - 0.002
    state = place(task.env, task.state, robot=[(box_x - 0.482, -1.5, 0.0), (-0.482, -1.5, 0.0)],
                  boxes=[[(box_x, -1.5, 0.0)], [(0.0, -1.5, 0.0)]])
    state = run(task, state, [FORWARD, FORWARD], 4)
    return {k: np.asarray(v) for k, v in state.metrics.items()}, np.asarray(state.reward)


def test_a_box_pinned_against_a_wall_is_a_free_push_unless_it_collides(friction):
    # eq. (1.16) as written: the pinned box does no work, so c(t) is about 0 and the push
    # earns about 0, more than idling (r_e = -1): the trap of the 12/8 friction runs
    m, reward = _push_pinned_and_free_box(friction)
    np.testing.assert_array_equal(m["push"], [1, 1])
    np.testing.assert_array_equal(m["box_at_wall"], [1, 0])
    np.testing.assert_array_equal(m["collision"], [0, 0])
    assert m["cost"][0] < 0.02 * m["cost"][1]
    assert -0.02 < reward[0] <= 0 and reward[1] < -0.4
    # --box-wall-collides charges it r_n; the box in the open is pushed as before
    closed = _compile("friction", reward="physics", box_wall_collides=True)
    m, reward = _push_pinned_and_free_box(closed)
    np.testing.assert_array_equal(m["collision"], [1, 0])
    np.testing.assert_array_equal(m["box_at_wall"], [1, 0])
    np.testing.assert_allclose(reward[0], -10.0)
    assert -0.5 <= reward[1] < -0.4


def test_mass_reset_draws_directions_of_the_configuration(mass):
    env = mass.env
    params = env.default_params().replace(configuration=jnp.array(6, jnp.int32))  # 0b0110
    keys = jax.random.split(jax.random.PRNGKey(3), 32)
    states = jax.jit(jax.vmap(lambda k: env.reset(k, params=params)))(keys)
    directions = np.asarray(states.info["direction"])
    assert set(directions) == {0, 1, 2, 3}  # fresh randomness per key
    obs = np.asarray(states.obs)
    assert obs.shape == (32, 18)
    for i, d in enumerate(directions):
        yaw, light, heavy = (np.asarray(v) for v in mass_lib.initial_layout(6, d))
        np.testing.assert_allclose(obs[i, 0:2], 0, atol=1e-6)
        np.testing.assert_allclose(obs[i, 5], np.arctan2(np.sin(yaw), np.cos(yaw)), atol=1e-5)
        np.testing.assert_allclose(obs[i, 6:8], light, atol=1e-6)  # box 0 is the light box
        np.testing.assert_allclose(obs[i, 12:14], heavy, atol=1e-6)
        assert int(states.info["light_right"][i]) == (6 >> d) & 1


def test_mass_success_and_episode_cost_reward(mass):
    env = mass.env
    # env 0: light box out of the circle after an episode cost of 30 J so far; env 1: the
    # heavy box out after 50 J. Both succeed now, so the episode bounds become [~30, ~50]:
    # c(tau) = 0 and 1, and eq. (1.18) gives R (1 - c) = 100 and 0.
    state = place(
        env,
        mass.state,
        robot=[(0.0, 0.0, 0.0)] * B,
        boxes=[[(1.6, 0.0, 0.0), (-0.7, -0.7, 0.0)], [(0.7, 0.7, 0.0), (0.0, -1.7, 0.0)]],
    )
    state = state.replace(info={**state.info, "episode_cost": jnp.array([30.0, 50.0])})
    state = run(mass, state, [STOP, STOP], 1)
    m = {k: np.asarray(v) for k, v in state.metrics.items()}
    np.testing.assert_array_equal(m["success"], [1, 1])
    np.testing.assert_array_equal(m["light_pushed"], [1, 0])
    np.testing.assert_array_equal(m["heavy_pushed"], [0, 1])
    np.testing.assert_allclose(np.asarray(state.reward), [100.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(m["episode_cost"], [30.0, 50.0], atol=0.5)
    # a step inside the circle is not a success, and the basic reward has no time penalty
    state = run(mass, mass.state, [STOP, STOP], 1)
    np.testing.assert_array_equal(np.asarray(state.metrics["success"]), [0, 0])
    np.testing.assert_allclose(np.asarray(state.reward), [0.0, 0.0])


def test_mass_robot_pushes_a_box_out(mass):
    env = mass.env
    # each env faces one box head-on (light in env 0, heavy in env 1), the other box far away
    state = place(
        env,
        mass.state,
        robot=[(0.0, 0.0, 0.0)] * B,
        boxes=[[(0.75, 0.0, 0.0), (0.0, -1.3, 0.0)], [(0.0, -1.3, 0.0), (0.75, 0.0, 0.0)]],
    )
    done = np.zeros(B, bool)
    episode_cost = np.zeros(B)
    for _ in range(40):
        state = mass.step(state, actions(FORWARD, FORWARD))
        newly = np.asarray(state.done).astype(bool) & ~done
        episode_cost[newly] = np.asarray(state.metrics["episode_cost"])[newly]
        done |= newly
        if done.all():
            break
    assert done.all(), "the robot failed to push a box out of the circle in 4 s"
    assert mass.step._cache_size() == 1  # every mass case ran in one compiled program
    # E(tau) ~ mu m g x 0.75 m: 36.8 J light, 184 J heavy (figure 1.5's "around 40" for light)
    np.testing.assert_allclose(
        episode_cost, [0.5 * 10 * GRAVITY * 0.75, 0.5 * 50 * GRAVITY * 0.75], rtol=0.2
    )


def test_fixed_bound_follows_the_task_params():
    # eq. (1.22): E_max = mu_max m_max v_max g dt, v_max = 0.0605 m x 8.7 rad/s, dt = 0.1 s
    v_max, dt = 0.0605 * 8.7, 0.1
    friction_env = make_env("friction", reward="physics-fixed-bound")
    params = friction_env.default_params()
    np.testing.assert_allclose(friction_env.fixed_step_bound(params),
                               0.8 * 10.0 * v_max * GRAVITY * dt, rtol=1e-6)
    # a vmapped task of other physics gets its own bound, not the config's
    heavier = params.replace(box_mass=jnp.array([25.0]), floor_mu=jnp.array([0.3, 0.5]))
    np.testing.assert_allclose(friction_env.fixed_step_bound(heavier),
                               0.5 * 25.0 * v_max * GRAVITY * dt, rtol=1e-6)
    mass_env = make_env("mass", reward="physics-fixed-bound")
    np.testing.assert_allclose(mass_env.fixed_episode_bound(mass_env.default_params()),
                               0.5 * 50.0 * v_max * GRAVITY * dt * 400, rtol=1e-6)
