"""The physical pushing cost of section 1.4, pure ``jnp`` and vectorised over any batch shape.

Interpretations of the dissertation (section 1.4.1 leaves them open):

- Delta x in eq. (1.6) is the planar (x-y) l2 distance between the box centre's positions at
  consecutive actions, and theta in eq. (1.7) the box's rotation about the vertical between
  them (:func:`vertical_rotation`, wrapped to [-pi, pi] before the absolute value). A box moved
  along a curve between two actions is charged for the chord; at 0.1 s per action and about
  0.5 m/s that is a 5 cm chord. The rotation is not the change of the box's Euler yaw: the
  0.72 m box of the friction task can tip onto its side (it did at the earlier, unconverged
  solver setting, see ``jaxthesis.pushing.scene``), where pitch is
  pi/2 and the Euler roll and yaw trade places from step to step; their "yaw change" charged
  up to 45 J for a step whose push costs about 1 J, and such steps set the running bound
  E_max of eq. (1.11) for the rest of training, squeezing every ordinary step's c(t) to 0.
  A tipped box is still charged with its upright footprint and its mass on the floor (the
  dissertation's cost has no tipped state); the env's ``box_tipped`` metric says how often a
  box lies on its side.
- mu in eq. (1.6)-(1.7) is the friction coefficient under the box. When one step's chord
  crosses a band boundary, mu is the length-weighted mean of the two bands' coefficients
  along the chord (:func:`segment_mu`), which is the exact friction work of a uniform-pressure
  box sliding along that chord; the rotation term uses the same mean. For a pure rotation
  (zero-length chord) mu is the band under the centre.
- X and Y are the box's footprint along its own x and y axes (table A.2's 0.45 x 0.97 m box
  has X = 0.45, Y = 0.97); eq. (1.8) is symmetric in the two, so only the footprint matters.
- With K boxes, E(t) is the sum of each box's cost, each with its own mass and mu.
- Eq. (1.22)'s Delta t is the action interval (0.1 s), the interval over which E(t) is
  measured; with the physics step (1/240 s) the bound would be 24 times smaller than any step
  in which the box moves at full speed, and c(t) would saturate at 1. Fixed-bound costs are
  clipped to [0, 1].

The running bounds of eq. (1.11) and (1.14) are a :class:`CostBounds` that the trainer carries
through the whole run (inside the env states, see ``jaxthesis.pushing.env``) and reduces over
the vectorised envs at every step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

GRAVITY = 9.8  # m/s^2, table A.1
H_MAX = 400  # maximum actions per episode, eq. (1.22) and table A.1


def rect_abs_moment(size_x: jax.Array, size_y: jax.Array) -> jax.Array:
    """The integral of sqrt(x^2 + y^2) over an X x Y rectangle centred at the origin.

    Eq. (1.8) with phi = arctan(Y / X) (eq. 1.9). Units m^3. Broadcasts over its arguments.
    """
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
    """The rotation about the world vertical from orientation ``quat0`` to ``quat1``, rad.

    The twist about +z of the world-frame relative rotation q1 q0^-1 (swing-twist
    decomposition), wrapped to [-pi, pi). For upright boxes it is their yaw change; a box
    tipping over (a rotation about a horizontal axis) turns by 0, and a box lying on its side
    turns by the angle it is spun about the vertical, where Euler yaw is undefined.

    Args:
        quat0, quat1: [..., 4] (w, x, y, z) unit quaternions.
    """
    w0, x0, y0, z0 = jnp.moveaxis(quat0, -1, 0)
    w1, x1, y1, z1 = jnp.moveaxis(quat1, -1, 0)
    w = w1 * w0 + x1 * x0 + y1 * y0 + z1 * z0  # (q1 q0^-1).w
    z = w0 * z1 - w1 * z0 - x1 * y0 + y1 * x0  # (q1 q0^-1).z
    return wrap_angle(2 * jnp.arctan2(z, w))


def translation_cost(
    distance: jax.Array, *, mass: jax.Array, mu: jax.Array, g: float = GRAVITY
) -> jax.Array:
    """E_trans = mu m g Delta x, eq. (1.6). Joules; broadcasts."""
    return mu * mass * g * distance


def rotation_cost(
    theta: jax.Array,
    *,
    mass: jax.Array,
    mu: jax.Array,
    size_x: jax.Array,
    size_y: jax.Array,
    g: float = GRAVITY,
) -> jax.Array:
    """E_rot = mu m g / (X Y) |theta| (integral of |r| over the footprint), eq. (1.7).

    The friction torque of a uniform-pressure footprint about its centre times the angle.
    """
    pressure = mass * g / (size_x * size_y)
    return mu * pressure * jnp.abs(theta) * rect_abs_moment(size_x, size_y)


def tilt_cos(quat: jax.Array) -> jax.Array:
    """The cosine of the angle between a body's own z axis and the world vertical, [...].

    1 for an upright box, 0 for one lying on its side. Args: ``quat``, [..., 4] (w, x, y, z).
    """
    x, y = quat[..., 1], quat[..., 2]
    return 1 - 2 * (x * x + y * y)


def step_cost(
    pos0: jax.Array,
    pos1: jax.Array,
    theta: jax.Array,
    *,
    mass: jax.Array,
    mu: jax.Array,
    size_x: jax.Array,
    size_y: jax.Array,
    g: float = GRAVITY,
) -> jax.Array:
    """Raw step cost E(t) = E_trans + E_rot of one box, eq. (1.5).

    Args:
        pos0, pos1: [..., 2] box-centre x-y positions at actions t and t + 1.
        theta: [...] the box's rotation about the vertical between them, rad
            (:func:`vertical_rotation`; wrapped to [-pi, pi) here).
        mass, mu, size_x, size_y: [...] or scalars (kg, -, m, m).

    Returns:
        [...] E(t) in joules.
    """
    distance = jnp.linalg.norm(pos1 - pos0, axis=-1)
    theta = wrap_angle(theta)
    e_trans = translation_cost(distance, mass=mass, mu=mu, g=g)
    e_rot = rotation_cost(theta, mass=mass, mu=mu, size_x=size_x, size_y=size_y, g=g)
    return e_trans + e_rot


def band_fraction(y0: jax.Array, y1: jax.Array, boundary: float = 0.0) -> jax.Array:
    """The fraction of the segment from y0 to y1 that lies on y < boundary; broadcasts.

    A zero-length segment counts as wholly on the band under it.
    """
    below0, below1 = y0 < boundary, y1 < boundary
    dy = y1 - y0
    safe_dy = jnp.where(dy == 0, 1.0, dy)
    t_cross = jnp.clip((boundary - y0) / safe_dy, 0.0, 1.0)
    crossing = jnp.where(below0, t_cross, 1.0 - t_cross)
    same = jnp.where(below0, 1.0, 0.0)
    return jnp.where(below0 == below1, same, crossing)


def segment_mu(
    y0: jax.Array,
    y1: jax.Array,
    mu_low_side: jax.Array,
    mu_high_side: jax.Array,
    boundary: float = 0.0,
) -> jax.Array:
    """Length-weighted friction coefficient along a chord over two bands split at y = boundary.

    ``mu_low_side`` applies on y < boundary (the slippery band of table A.4), ``mu_high_side``
    on y >= boundary.
    """
    f = band_fraction(y0, y1, boundary)
    return f * mu_low_side + (1.0 - f) * mu_high_side


def episode_cost(step_costs: jax.Array, valid: jax.Array | None = None) -> jax.Array:
    """E(tau) = sum_t E(t), eq. (1.13).

    Args:
        step_costs: [..., H] raw step costs along the last axis.
        valid: [..., H] optional mask of the steps inside the episode.
    """
    if valid is not None:
        step_costs = jnp.where(valid, step_costs, 0.0)
    return jnp.sum(step_costs, axis=-1)


def robot_energy(omega: jax.Array, torque: jax.Array, dt: float) -> jax.Array:
    """The robot's output energy sum_j |omega_j tau_j| dt over its driven joints, eq. (1.21).

    Args:
        omega, torque: [..., J] joint angular velocities (rad/s) and torques (N m).
        dt: the interval (s); the dissertation's 0.004 s is its physics step.
    """
    return jnp.sum(jnp.abs(omega * torque), axis=-1) * dt


def fixed_step_bound(
    *, mu_max: float, mass_max: float, v_max: float, dt: float, g: float = GRAVITY
) -> float:
    """E_max = mu_max m_max v_max g Delta t, eq. (1.22); the fixed bounds are [0, E_max]."""
    return mu_max * mass_max * v_max * g * dt


def fixed_episode_bound(
    *,
    mu_max: float,
    mass_max: float,
    v_max: float,
    dt: float,
    h_max: int = H_MAX,
    g: float = GRAVITY,
) -> float:
    """E_max H_max, the fixed upper bound of the episode cost (section 1.6.3)."""
    return fixed_step_bound(mu_max=mu_max, mass_max=mass_max, v_max=v_max, dt=dt, g=g) * h_max


def normalize_fixed(cost: jax.Array, upper: float) -> jax.Array:
    """c = E / E_max clipped to [0, 1]: the fixed-bound ablation of eq. (1.10)."""
    return jnp.clip(cost / upper, 0.0, 1.0)


@struct.dataclass
class CostBounds:
    """Running bounds [E_min, E_max] of a cost, eq. (1.11) for steps, (1.14) for episodes.

    Empty bounds are (+inf, -inf). ``update`` folds new values in (reducing over every axis of
    the values it is given, and over a vmapped ``axis_name`` if given); ``normalize`` maps a
    cost to c in [0, 1], with c = 1 when E_min = E_max (section 1.4.2) or the bounds are empty.
    """

    low: jax.Array
    high: jax.Array

    @classmethod
    def empty(cls) -> CostBounds:
        return cls(low=jnp.array(jnp.inf, jnp.float32), high=jnp.array(-jnp.inf, jnp.float32))

    def update(
        self,
        values: jax.Array,
        *,
        where: jax.Array | None = None,
        axis_name: str | None = None,
    ) -> CostBounds:
        """Bounds that also cover ``values`` (those with ``where`` true, if given).

        Args:
            values: any shape; all entries are reduced.
            where: same shape; entries to include (e.g. the episodes that succeeded now).
            axis_name: a ``jax.vmap`` axis to reduce over as well (``lax.pmin``/``pmax``).
        """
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
        """c = (E - E_min) / (E_max - E_min), eq. (1.10)/(1.12); 1 when the span is not > 0."""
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
