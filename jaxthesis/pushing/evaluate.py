"""Evaluating trained pushing agents (section 1.6): jitted episodes, then per-member scores.

:func:`make_evaluate` runs one member's episodes side by side (the mass task cycles its four
directions), recording each box's path; :func:`score` gives section 1.6's figures: success,
E(tau) of the successes (eq. 1.13), alpha(tau) (eq. 1.19-1.20) and the heavy-box directions
(figure 1.7).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxthesis.pushing import friction as friction_lib
from jaxthesis.pushing import metrics as metrics_lib
from jaxthesis.pushing.training_env import EnvParams, TrainingEnv
from jaxthesis.rl.env import State
from jaxthesis.rl.networks import PPONetworks

NUM_DIRECTIONS = 4


@struct.dataclass
class Episodes:
    """One member's evaluation episodes, [E] leading (stacked: [M, E]).

    Attributes:
        success, steps: [E] success flag and actions taken.
        cost: [E] raw physical cost E(tau) in J, summed over boxes (eq. 1.13).
        light_pushed, heavy_pushed, direction: [E] the mass task's (0 for friction).
        poses: [E, H + 1, K + 1, 3] (x, y, yaw) of the robot then each box, frozen at the end.
    """

    success: jax.Array
    steps: jax.Array
    cost: jax.Array
    light_pushed: jax.Array
    heavy_pushed: jax.Array
    direction: jax.Array
    poses: jax.Array

    @property
    def box_path(self) -> jax.Array:
        """[E, H + 1, K, 2] each box's centre x-y after each action."""
        return self.poses[..., 1:, :2]


@struct.dataclass
class _Carry:
    state: object
    alive: jax.Array  # [E] 1.0 until the episode ends
    poses: jax.Array  # [E, K + 1, 3]


def planar_poses(env: TrainingEnv, obs: jax.Array) -> jax.Array:
    """[E, 6 (K + 1)] observations -> [E, K + 1, 3] planar poses (x, y, yaw), robot first."""
    bodies = obs.reshape(obs.shape[0], env.num_boxes + 1, 6)
    return jnp.concatenate([bodies[..., :2], bodies[..., 5:6]], axis=-1)


def _reset_episodes(env: TrainingEnv, env_params: EnvParams, key: jax.Array,
                    episodes: int) -> tuple[State, jax.Array]:
    """The E episodes' first states and their directions (mass: in turn; friction: 0)."""
    keys = jax.random.split(key, episodes)
    axis = env.batch_axis
    if env.is_mass:
        directions = jnp.arange(episodes, dtype=jnp.int32) % NUM_DIRECTIONS
        state = jax.vmap(lambda k, d: env.reset_in_direction(k, d, params=env_params),
                         axis_name=axis)(keys, directions)
        return state, directions
    state = jax.vmap(lambda k: env.reset(k, params=env_params), axis_name=axis)(keys)
    return state, jnp.zeros(episodes, jnp.int32)


def make_evaluate(env: TrainingEnv, networks: PPONetworks, *, episodes: int,
                  episode_length: int, deterministic: bool = False,
                  ) -> Callable[[dict, EnvParams, jax.Array], Episodes]:
    """``evaluate(policy_params, env_params, key) -> Episodes`` for one member; pure.

    ``episodes`` E of at most ``episode_length`` H steps; ``deterministic`` acts with the mode.
    """
    axis = env.batch_axis
    step = jax.vmap(env.step, axis_name=axis)

    def evaluate(policy_params: dict, env_params: EnvParams, key: jax.Array) -> Episodes:
        key_reset, key_policy = jax.random.split(key)
        state, directions = _reset_episodes(env, env_params, key_reset, episodes)
        start = planar_poses(env, state.obs)

        def body(carry: _Carry, key: jax.Array) -> tuple[_Carry, dict]:
            dist_params = networks.dist_params(policy_params, carry.state.obs)
            if deterministic:
                action = networks.dist.mode(dist_params)
            else:
                action = networks.dist.sample(key, dist_params)
            nxt = step(carry.state, action)
            alive, m = carry.alive, nxt.metrics
            poses = jnp.where(alive[:, None, None] > 0, planar_poses(env, nxt.obs),
                              carry.poses)
            record = {
                "alive": alive,
                "success": m["success"] * alive,
                "cost": m["cost"] * alive,
                "light_pushed": m.get("light_pushed", jnp.zeros_like(alive)) * alive,
                "heavy_pushed": m.get("heavy_pushed", jnp.zeros_like(alive)) * alive,
                "poses": poses,
            }
            return _Carry(state=nxt, alive=alive * (1.0 - nxt.done), poses=poses), record

        carry = _Carry(state=state, alive=jnp.ones(episodes), poses=start)
        _, rec = jax.lax.scan(body, carry, jax.random.split(key_policy, episode_length))
        poses = jnp.concatenate([start[None], rec["poses"]], axis=0)  # [H + 1, E, K + 1, 3]
        return Episodes(
            success=rec["success"].sum(0),
            steps=rec["alive"].sum(0).astype(jnp.int32),
            cost=rec["cost"].sum(0),
            light_pushed=rec["light_pushed"].sum(0),
            heavy_pushed=rec["heavy_pushed"].sum(0),
            direction=directions,
            poses=jnp.moveaxis(poses, 0, 1),
        )

    return evaluate


def alphas(episodes: Episodes) -> np.ndarray:
    """alpha(tau) of each episode's box path (eq. 1.19), [...E]; 0 for a box never moved."""
    path = np.asarray(episodes.box_path)[..., 0, :]  # box 0: [..., E, H + 1, 2]
    horizon = path.shape[-2] - 1
    valid = np.arange(horizon) < np.asarray(episodes.steps)[..., None]
    return np.asarray(metrics_lib.alpha(jnp.asarray(path), jnp.asarray(valid),
                                        boundary_y=friction_lib.BAND_BOUNDARY_Y))


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if values.size else float("nan")


def score(episodes: Episodes, *, is_mass: bool) -> dict:
    """One member's evaluation figures from its (numpy or jax) [E] episodes."""
    success = np.asarray(episodes.success) > 0
    cost = np.asarray(episodes.cost, np.float64)
    steps = np.asarray(episodes.steps)
    out = {
        "episodes": int(success.size),
        "success_rate": float(success.mean()),
        "episode_cost": _mean(cost[success]),  # successful episodes' E(tau), J
        "episode_cost_std": float(np.std(cost[success])) if success.any() else float("nan"),
        "episode_steps": _mean(steps[success].astype(np.float64)),
    }
    if not is_mass:
        alpha = alphas(episodes)
        out.update({"alpha_mean": _mean(alpha), "alpha_success_mean": _mean(alpha[success]),
                    "alpha": alpha.tolist()})
        return out
    heavy = np.asarray(episodes.heavy_pushed) > 0
    light = np.asarray(episodes.light_pushed) > 0
    direction = np.asarray(episodes.direction)
    per_direction = []
    for d in range(NUM_DIRECTIONS):
        here = direction == d
        per_direction.append({"episodes": int(here.sum()), "heavy": int((heavy & here).sum()),
                              "light": int((light & here).sum())})
    # A direction counts as a heavy push when the policy pushes the heavy box out more often
    # than the light one there (a deterministic policy: every time).
    heavy_boxes = sum(int(d["heavy"] > d["light"]) for d in per_direction)
    out.update({
        "heavy_boxes": heavy_boxes,
        # directions with a success at all: heavy_boxes reads as a preference only where 4
        "solved_directions": sum(int(d["heavy"] + d["light"] > 0) for d in per_direction),
        "heavy_share": _mean(heavy[success].astype(np.float64)),
        "directions": per_direction,
    })
    return out
