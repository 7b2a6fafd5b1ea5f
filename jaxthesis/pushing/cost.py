"""The physical pushing cost of section 1.4, pure ``jnp`` and vectorised over any batch shape.

The choices section 1.4.1 leaves open are docs/chapter1.md's "Departures"; the running bounds of
eqs. (1.11), (1.14) are :class:`CostBounds`, carried in the env states.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

GRAVITY = 9.8  # m/s^2, table A.1
H_MAX = 400  # maximum actions per episode, eq. (1.22) and table A.1


def rect_abs_moment(size_x: jax.Array, size_y: jax.Array) -> jax.Array:
    """The integral of sqrt(x^2 + y^2) over an X x Y rectangle centred at the origin, m^3:
    eq. (1.8) with phi = arctan(Y / X) (eq. 1.9). Broadcasts."""
    x = jnp.asarray(size_x, jnp.float32)
    y = jnp.asarray(size_y, jnp.float32)
    phi = jnp.arctan2(y, x)
    s, c = jnp.sin(phi), jnp.cos(phi)
    term_x = x**3 / 12 * (s / c**2 + jnp.log((1 + s) / c))
    term_y = y**3 / 12 * (-c / s**2 + jnp.log(jnp.abs(jnp.tan(phi / 2))))
    return term_x - term_y


def wrap_angle(angle: jax.Array) -> jax.Array:
    """Wraps angles to [-pi, pi)."""
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


def vertical_rotation(quat0: jax.Array, quat1: jax.Array) -> jax.Array:
    """[...] the twist about +z of q1 q0^-1 (swing-twist) in [-pi, pi), from [..., 4] (w, x, y, z)
    quaternions: defined where Euler yaw is not (a box on its side).
    """
    w0, x0, y0, z0 = jnp.moveaxis(quat0, -1, 0)
    w1, x1, y1, z1 = jnp.moveaxis(quat1, -1, 0)
    w = w1 * w0 + x1 * x0 + y1 * y0 + z1 * z0  # (q1 q0^-1).w
    z = w0 * z1 - w1 * z0 - x1 * y0 + y1 * x0  # (q1 q0^-1).z
    return wrap_angle(2 * jnp.arctan2(z, w))


def translation_cost(distance: jax.Array, *, mass: jax.Array, mu: jax.Array,
                     g: float = GRAVITY) -> jax.Array:
    """E_trans = mu m g Delta x, eq. (1.6). Joules; broadcasts."""
    return mu * mass * g * distance


def rotation_cost(theta: jax.Array, *, mass: jax.Array, mu: jax.Array, size_x: jax.Array,
                  size_y: jax.Array, g: float = GRAVITY) -> jax.Array:
    """E_rot = mu m g / (X Y) |theta| (integral of |r| over the footprint), eq. (1.7): the
    friction torque of a uniform-pressure footprint about its centre times the angle."""
    pressure = mass * g / (size_x * size_y)
    return mu * pressure * jnp.abs(theta) * rect_abs_moment(size_x, size_y)


def tilt_cos(quat: jax.Array) -> jax.Array:
    """[...] cos of the angle from a body's z axis to the vertical, of [..., 4] quaternions."""
    x, y = quat[..., 1], quat[..., 2]
    return 1 - 2 * (x * x + y * y)


def step_cost(pos0: jax.Array, pos1: jax.Array, theta: jax.Array, *, mass: jax.Array,
              mu: jax.Array, size_x: jax.Array, size_y: jax.Array,
              g: float = GRAVITY) -> jax.Array:
    """[...] E(t) = E_trans + E_rot of one box in joules, eq. (1.5), from its [..., 2] x-y
    centre at actions t and t + 1 and its rotation ``theta`` (:func:`vertical_rotation`)."""
    distance = jnp.linalg.norm(pos1 - pos0, axis=-1)
    theta = wrap_angle(theta)
    e_trans = translation_cost(distance, mass=mass, mu=mu, g=g)
    e_rot = rotation_cost(theta, mass=mass, mu=mu, size_x=size_x, size_y=size_y, g=g)
    return e_trans + e_rot


def band_fraction(y0: jax.Array, y1: jax.Array, boundary: float = 0.0) -> jax.Array:
    """The fraction of the segment from y0 to y1 on y < boundary (a zero-length one: wholly on
    the band under it); broadcasts."""
    below0, below1 = y0 < boundary, y1 < boundary
    dy = y1 - y0
    safe_dy = jnp.where(dy == 0, 1.0, dy)
    t_cross = jnp.clip((boundary - y0) / safe_dy, 0.0, 1.0)
    crossing = jnp.where(below0, t_cross, 1.0 - t_cross)
    same = jnp.where(below0, 1.0, 0.0)
    return jnp.where(below0 == below1, same, crossing)


def segment_mu(y0: jax.Array, y1: jax.Array, mu_low_side: jax.Array, mu_high_side: jax.Array,
               boundary: float = 0.0) -> jax.Array:
    """The length-weighted mu along a chord over two bands, ``mu_low_side`` on y < boundary
    (table A.4's slippery band) and ``mu_high_side`` above."""
    f = band_fraction(y0, y1, boundary)
    return f * mu_low_side + (1.0 - f) * mu_high_side


def episode_cost(step_costs: jax.Array, valid: jax.Array | None = None) -> jax.Array:
    """E(tau) = sum_t E(t), eq. (1.13), over the last axis of [..., H] step costs (those
    ``valid``, if given)."""
    if valid is not None:
        step_costs = jnp.where(valid, step_costs, 0.0)
    return jnp.sum(step_costs, axis=-1)


def robot_energy(omega: jax.Array, torque: jax.Array, dt: float) -> jax.Array:
    """The robot's output energy sum_j |omega_j tau_j| dt, eq. (1.21), from [..., J] joint
    velocities (rad/s) and torques (N m); the dissertation's dt, 0.004 s, is its physics step."""
    return jnp.sum(jnp.abs(omega * torque), axis=-1) * dt


def fixed_step_bound(*, mu_max: float, mass_max: float, v_max: float, dt: float,
                     g: float = GRAVITY) -> float:
    """E_max = mu_max m_max v_max g Delta t, eq. (1.22); the fixed bounds are [0, E_max]."""
    return mu_max * mass_max * v_max * g * dt


def fixed_episode_bound(*, mu_max: float, mass_max: float, v_max: float, dt: float,
                        h_max: int = H_MAX, g: float = GRAVITY) -> float:
    """E_max H_max, the fixed upper bound of the episode cost (section 1.6.3)."""
    return fixed_step_bound(mu_max=mu_max, mass_max=mass_max, v_max=v_max, dt=dt, g=g) * h_max


def normalize_fixed(cost: jax.Array, upper: float) -> jax.Array:
    """c = E / E_max clipped to [0, 1]: the fixed-bound ablation of eq. (1.10)."""
    return jnp.clip(cost / upper, 0.0, 1.0)


@struct.dataclass
class CostBounds:
    """Running bounds [E_min, E_max] of a cost, eq. (1.11) for steps, (1.14) for episodes;
    empty bounds are (+inf, -inf)."""

    low: jax.Array
    high: jax.Array

    @classmethod
    def empty(cls) -> CostBounds:
        return cls(low=jnp.array(jnp.inf, jnp.float32), high=jnp.array(-jnp.inf, jnp.float32))

    def update(self, values: jax.Array, *, where: jax.Array | None = None,
               axis_name: str | None = None) -> CostBounds:
        """Bounds that also cover every entry of ``values`` (those with ``where`` true, if
        given), reduced over the vmapped ``axis_name`` too if given."""
        values = jnp.asarray(values, jnp.float32)
        low_vals, high_vals = values, values
        if where is not None:
            low_vals = jnp.where(where, values, jnp.inf)
            high_vals = jnp.where(where, values, -jnp.inf)
        low, high = jnp.min(low_vals), jnp.max(high_vals)
        if axis_name is not None:
            low = jax.lax.pmin(low, axis_name)
            high = jax.lax.pmax(high, axis_name)
        return CostBounds(low=jnp.minimum(self.low, low), high=jnp.maximum(self.high, high))

    def normalize(self, values: jax.Array) -> jax.Array:
        """c = (E - E_min) / (E_max - E_min), eq. (1.10)/(1.12), clipped to [0, 1]; 1 where the
        span is not > 0 (section 1.4.2, and empty bounds)."""
        span = self.high - self.low
        ok = span > 0
        c = (values - self.low) / jnp.where(ok, span, 1.0)
        return jnp.where(ok, jnp.clip(c, 0.0, 1.0), 1.0)


@struct.dataclass
class RunningCosts:
    """The two bounds an env carries: per step (eq. 1.11) and per successful episode (1.14)."""

    step: CostBounds
    episode: CostBounds

    @classmethod
    def empty(cls) -> RunningCosts:
        return cls(step=CostBounds.empty(), episode=CostBounds.empty())
