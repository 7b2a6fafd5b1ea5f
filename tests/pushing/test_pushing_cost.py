"""The physical cost (eq. 1.5-1.14, 1.21-1.22), rewards (eq. 1.15-1.18) and alpha (eq. 1.19)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

from jaxthesis.pushing import cost, metrics, rewards

G = 9.8


@pytest.mark.parametrize("size", [(0.45, 0.45), (0.45, 0.97), (1.0, 2.0), (0.97, 0.45)])
def test_rect_abs_moment_matches_double_integral(size):
    x, y = size
    numeric, _ = integrate.dblquad(lambda yy, xx: np.hypot(xx, yy), -x / 2, x / 2, -y / 2, y / 2)
    np.testing.assert_allclose(jax.jit(cost.rect_abs_moment)(x, y), numeric, rtol=1e-5)


def test_step_cost_against_numeric_integral():
    # A 0.45 x 0.97 m, 50 kg box on mu = 0.5 moves 0.3 m and turns 0.2 rad (wrapping across pi).
    mass, mu, x, y = 50.0, 0.5, 0.45, 0.97
    p0, p1 = jnp.array([1.0, 2.0]), jnp.array([1.18, 2.24])  # |dp| = 0.3
    yaw0, yaw1 = jnp.array(np.pi - 0.1), jnp.array(-np.pi + 0.1)  # dtheta = +0.2
    # The work of uniform-pressure friction mu (m g / XY) |r| over the footprint, rotated by
    # theta, as a numeric double integral, plus mu m g |dp| = 0.5 * 50 * 9.8 * 0.3 = 73.5 J.
    pressure = mass * G / (x * y)
    rot, _ = integrate.dblquad(
        lambda yy, xx: mu * pressure * np.hypot(xx, yy) * 0.2, -x / 2, x / 2, -y / 2, y / 2
    )
    expected = 73.5 + rot
    fn = jax.jit(lambda *a: cost.step_cost(*a, mass=mass, mu=mu, size_x=x, size_y=y))
    np.testing.assert_allclose(fn(p0, p1, yaw1 - yaw0), expected, rtol=1e-5)
    # mirrored rotation costs the same
    np.testing.assert_allclose(fn(p0, p1, yaw0 - yaw1), expected, rtol=1e-5)


def test_step_cost_is_vectorised():
    key_p, key_y, key_m = jax.random.split(jax.random.PRNGKey(0), 3)
    pos = jax.random.uniform(key_p, (2, 3, 2, 2))  # [B, K, 2 times, xy]
    yaw = jax.random.uniform(key_y, (2, 3, 2), minval=-3, maxval=3)
    mass = jax.random.uniform(key_m, (3,), minval=5, maxval=50)
    mu = jnp.array([0.2, 0.5, 0.8])
    size_x, size_y = jnp.array([0.45, 0.45, 1.0]), jnp.array([0.45, 0.97, 0.5])
    batched = jax.jit(cost.step_cost)(
        pos[..., 0, :],
        pos[..., 1, :],
        yaw[..., 1] - yaw[..., 0],
        mass=mass,
        mu=mu,
        size_x=size_x,
        size_y=size_y,
    )
    for b in range(2):
        for k in range(3):
            one = cost.step_cost(
                pos[b, k, 0],
                pos[b, k, 1],
                yaw[b, k, 1] - yaw[b, k, 0],
                mass=mass[k],
                mu=mu[k],
                size_x=size_x[k],
                size_y=size_y[k],
            )
            np.testing.assert_allclose(batched[b, k], one, rtol=1e-6)


def _quat(axis, angle):
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _mul(a, b):  # Hamilton product of (w, x, y, z) quaternions
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def test_vertical_rotation_is_the_turn_about_the_vertical():
    fn = jax.jit(cost.vertical_rotation)
    # Upright boxes: the wrapped yaw change (here across pi).
    z = (0.0, 0.0, 1.0)
    np.testing.assert_allclose(fn(_quat(z, np.pi - 0.1), _quat(z, -np.pi + 0.1)), 0.2, atol=1e-6)
    np.testing.assert_allclose(fn(_quat(z, 0.5), _quat(z, 0.2)), -0.3, atol=1e-6)
    # Tipping over about a horizontal axis is no turn.
    lying = _mul(_quat(z, 0.7), _quat((0.0, 1.0, 0.0), np.pi / 2))  # yaw 0.7, then on its side
    np.testing.assert_allclose(fn(_quat(z, 0.7), lying), 0.0, atol=1e-6)
    # A box lying on its side (pitch pi/2), spun by 0.3 rad about the vertical, turned 0.3 rad,
    # although its Euler yaw is undefined there and jumps.
    spun = _mul(_quat(z, 0.3), lying)
    np.testing.assert_allclose(fn(lying, spun), 0.3, atol=1e-5)
    np.testing.assert_allclose(fn(spun, lying), -0.3, atol=1e-5)


def test_tilt_cos_of_upright_tilted_and_lying_boxes():
    z, y = (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)
    quats = np.stack([_quat(z, 1.0), _mul(_quat(z, 0.4), _quat(y, np.pi / 3)),
                      _mul(_quat(z, -2.0), _quat(y, np.pi / 2)), _quat((1.0, 0.0, 0.0), np.pi)])
    np.testing.assert_allclose(jax.jit(cost.tilt_cos)(quats), [1.0, 0.5, 0.0, -1.0], atol=1e-6)


def test_running_bounds_hand_computed():
    # E = 2, 5, 3, 5, 1. Bounds after each step (eq. 1.11) and c (eq. 1.10):
    #   (2, 2) equal -> c = 1;  (2, 5) -> (5-2)/3 = 1;  (2, 5) -> (3-2)/3 = 1/3;
    #   (2, 5) -> 1;  (1, 5) -> (1-1)/4 = 0.
    seq = [2.0, 5.0, 3.0, 5.0, 1.0]
    want_c = [1.0, 1.0, 1 / 3, 1.0, 0.0]
    want_bounds = [(2, 2), (2, 5), (2, 5), (2, 5), (1, 5)]

    @jax.jit
    def run(values):
        def body(bounds, e):
            bounds = bounds.update(e)
            return bounds, (bounds.normalize(e), bounds.low, bounds.high)

        return jax.lax.scan(body, cost.CostBounds.empty(), values)

    final, (c, low, high) = run(jnp.array(seq))
    np.testing.assert_allclose(c, want_c, rtol=1e-6)
    np.testing.assert_allclose(np.stack([low, high], 1), want_bounds)
    assert float(final.low) == 1.0 and float(final.high) == 5.0
    # empty bounds normalise to 1 as well
    assert float(cost.CostBounds.empty().normalize(jnp.array(3.0))) == 1.0


def test_bounds_reduce_over_batch_and_vmap_axis():
    bounds = cost.CostBounds.empty().update(jnp.array([[4.0, 2.0], [7.0, 3.0]]))
    assert (float(bounds.low), float(bounds.high)) == (2.0, 7.0)
    # masked (successful episodes only, eq. 1.14)
    masked = cost.CostBounds.empty().update(
        jnp.array([4.0, 2.0, 7.0]), where=jnp.array([True, False, True])
    )
    assert (float(masked.low), float(masked.high)) == (4.0, 7.0)

    # inside vmap with an axis name, every member ends with the batch's bounds
    def member(b, e, ok):
        b = b.update(e, where=ok, axis_name="envs")
        return b, b.normalize(e)

    empty = jax.tree.map(lambda x: jnp.broadcast_to(x, (3,)), cost.CostBounds.empty())
    out, c = jax.jit(jax.vmap(member, axis_name="envs"))(
        empty, jnp.array([4.0, 2.0, 7.0]), jnp.array([True, False, True])
    )
    np.testing.assert_allclose(out.low, [4, 4, 4])
    np.testing.assert_allclose(out.high, [7, 7, 7])
    np.testing.assert_allclose(c, [0.0, 0.0, 1.0])  # 2 is clipped below E_min


def test_fixed_bounds_and_robot_energy():
    # eq. (1.22): 0.8 * 10 kg * 0.52635 m/s * 9.8 * 0.1 s = 4.1265... J
    e_max = cost.fixed_step_bound(mu_max=0.8, mass_max=10.0, v_max=0.0605 * 8.7, dt=0.1)
    np.testing.assert_allclose(e_max, 0.8 * 10 * 0.52635 * 9.8 * 0.1, rtol=1e-9)
    ep = cost.fixed_episode_bound(mu_max=0.8, mass_max=10.0, v_max=0.52635, dt=0.1)
    np.testing.assert_allclose(ep, e_max * 400, rtol=1e-6)
    np.testing.assert_allclose(
        cost.normalize_fixed(jnp.array([0.0, 2.0, 9.0]), 4.0), [0.0, 0.5, 1.0]
    )
    # eq. (1.21): (|8 * 2| + |-4 * 3|) * 0.004 = 0.112 J
    np.testing.assert_allclose(
        cost.robot_energy(jnp.array([8.0, -4.0]), jnp.array([2.0, 3.0]), 0.004), 0.112, rtol=1e-6
    )
    # eq. (1.13) with a mask
    np.testing.assert_allclose(
        cost.episode_cost(jnp.array([1.0, 2.0, 4.0]), jnp.array([True, True, False])), 3.0
    )


def test_band_fraction_and_segment_mu():
    # y from -0.1 to 0.3 crosses y = 0 a quarter of the way: mu = 0.25 * 0.2 + 0.75 * 0.8
    np.testing.assert_allclose(cost.band_fraction(-0.1, 0.3), 0.25, rtol=1e-6)
    np.testing.assert_allclose(cost.band_fraction(0.3, -0.1), 0.25, rtol=1e-6)
    np.testing.assert_allclose(cost.segment_mu(-0.1, 0.3, 0.2, 0.8), 0.65, rtol=1e-6)
    assert float(cost.band_fraction(-0.5, -0.2)) == 1.0
    assert float(cost.band_fraction(0.5, 0.2)) == 0.0
    assert float(cost.band_fraction(-0.5, -0.5)) == 1.0  # no motion, on the low band


def test_alpha_on_hand_made_path():
    # Segments: (0,-1)->(3,-1) 3 m low; (3,-1)->(3,0) 1 m low (ends on the boundary);
    # (3,0)->(3,1) 1 m high; (3,1)->(3,1) 0 m. alpha = 4 / 5.
    path = jnp.array([[0.0, -1.0], [3.0, -1.0], [3.0, 0.0], [3.0, 1.0], [3.0, 1.0]])
    np.testing.assert_allclose(metrics.path_length(path), 5.0, rtol=1e-6)
    np.testing.assert_allclose(jax.jit(metrics.alpha)(path), 0.8, rtol=1e-6)
    # a segment crossing the boundary halfway: (0,-0.5)->(0,0.5) counts 0.5 m low, then
    # the mask drops the last (invalid) segment: alpha = (3 + 0.5) / (3 + 1)
    path2 = jnp.array([[-3.0, -0.5], [0.0, -0.5], [0.0, 0.5], [9.0, 9.0]])
    valid = jnp.array([True, True, False])
    np.testing.assert_allclose(metrics.alpha(path2, valid), 3.5 / 4.0, rtol=1e-6)
    # batched, and a box that never moved has alpha 0
    batch = jnp.stack([path2, jnp.zeros_like(path2)])
    np.testing.assert_allclose(
        metrics.alpha(batch, jnp.stack([valid, valid])), [3.5 / 4.0, 0.0], rtol=1e-6
    )


FRICTION_SCALES = {"success": 10.0, "collision": -10.0, "push": -0.5, "elapsed": -1.0}


@pytest.mark.parametrize(
    "success, collides, pushes, c, basic, physics",
    [
        (1, 1, 1, 0.4, 10.0, 10.0),  # success wins over everything
        (0, 1, 1, 0.4, -10.0, -10.0),  # a collision wins over pushing
        (0, 0, 1, 0.4, -0.5, -0.2),  # eq. (1.16): r_p * c(t) = -0.5 * 0.4
        (0, 0, 1, 0.0, -0.5, 0.0),  # a free push
        (0, 0, 0, 0.4, -1.0, -1.0),  # otherwise: r_e
    ],
)
def test_friction_reward_cases(success, collides, pushes, c, basic, physics):
    args = [jnp.array(bool(v)) for v in (success, collides, pushes)]
    terms_basic = rewards.friction_terms(*args, jnp.array(1.0))
    terms_phys = rewards.friction_terms(*args, jnp.array(c))
    assert sum(float(v != 0) for v in terms_basic.values()) == 1  # exactly one case
    np.testing.assert_allclose(rewards.total(terms_basic, FRICTION_SCALES), basic, rtol=1e-6)
    np.testing.assert_allclose(rewards.total(terms_phys, FRICTION_SCALES), physics, rtol=1e-6)


@pytest.mark.parametrize(
    "success, collides, c_tau, basic, physics",
    [
        (1, 0, 0.25, 100.0, 75.0),  # eq. (1.18): R (1 - c(tau)) = 100 * 0.75
        (1, 1, 1.0, 100.0, 0.0),  # success wins; c(tau) = 1 (e.g. equal bounds) gives 0
        (0, 1, 0.25, -10.0, -10.0),
        (0, 0, 0.25, 0.0, 0.0),  # eq. (1.17): no time penalty
    ],
)
def test_mass_reward_cases(success, collides, c_tau, basic, physics):
    scales = {"success": 100.0, "collision": -10.0}
    s, col = jnp.array(bool(success)), jnp.array(bool(collides))
    np.testing.assert_allclose(rewards.total(rewards.mass_terms(s, col, 0.0), scales), basic)
    np.testing.assert_allclose(
        rewards.total(rewards.mass_terms(s, col, jnp.array(c_tau)), scales), physics, rtol=1e-6
    )
    scaled = rewards.scaled(rewards.mass_terms(s, col, jnp.array(c_tau)), scales)
    assert set(scaled) == {"reward/success", "reward/collision"}
