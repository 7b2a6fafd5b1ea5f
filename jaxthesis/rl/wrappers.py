"""The training wrapper: an episode-length limit, auto-reset with fresh randomness, and vmap.

:func:`wrap_for_training` turns a pure unbatched env (:mod:`jaxthesis.rl.env`) into a batch of
``num_envs`` that never stops: each step that ends an episode -- terminated by the env, or
truncated at ``episode_length`` actions (400 in table A.1) -- returns the *next* episode's
first observation, drawn by a fresh ``reset`` from a per-env key (issue 3: resets draw fresh
randomness; Brax's ``AutoResetWrapper`` replays a cached first state instead). The information
the learner needs about the episode that just ended stays in the returned state:

- ``info['truncation']``: 1.0 when the step hit the time limit without terminating;
- ``info['final_obs']``: the pre-reset observation of the step, so GAE can bootstrap a
  truncated episode from V(s_final) (:func:`jaxthesis.rl.gae.compute_gae`); equal to ``obs`` on
  steps that did not end an episode;
- ``done`` = terminated or truncated, ``reward`` and the env's ``metrics`` of the step itself;
- ``metrics['episode_return']`` and ``metrics['episode_length']``: the episode's undiscounted
  return and length up to and including this step, so at a ``done`` step they are the finished
  episode's; the trainer averages them over ``done`` steps for its curves.

Every ``step`` runs the env's ``reset`` for every env and selects, leaf by leaf, the fresh state
where an episode ended (under ``vmap`` a branch would run both sides anyway): one extra
``env.reset`` per step, which should stay cheap next to the physics.

Two optional env hooks (:mod:`jaxthesis.rl.env`) let a task keep things across episodes:

- ``reset(key, params=...)``: task numbers that vary without recompiling (a friction, a
  configuration); :meth:`TrainingWrapper.reset` passes the same ``params`` to every env;
- ``reset_from(state, key)``: the fresh episode that follows ``state``, keeping what must
  persist (those params, running statistics such as the physical-cost bounds of chapter 1).
  Without it the wrapper calls ``reset(key)``.

With ``axis_name`` the batch is vmapped under that name, so an env can reduce over all
``num_envs`` copies (``lax.pmin`` over the batch, as the pushing tasks' running bounds do);
:func:`wrap_for_training` takes it from the env's ``batch_axis`` when it has one.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxthesis.rl.env import is_discrete

# The info keys this wrapper owns; the env below never sees them.
INFO_KEYS = ("steps", "truncation", "final_obs", "episode_return", "reset_key")
METRIC_KEYS = ("episode_return", "episode_length")


def _without(d: dict, keys: tuple[str, ...]) -> dict:
    return {k: v for k, v in d.items() if k not in keys}


class TrainingWrapper:
    """A batch of ``num_envs`` auto-resetting copies of ``env`` with a time limit.

    Attributes:
        env: the wrapped unbatched env.
        episode_length: actions per episode before truncation.
        num_envs: batch size B of every state leaf.
        axis_name: the vmap axis name of the batch (None: unnamed).
    """

    def __init__(self, env: Any, *, episode_length: int, num_envs: int,
                 axis_name: str | None = None):
        if episode_length < 1 or num_envs < 1:
            raise ValueError(f"episode_length ({episode_length}) and num_envs ({num_envs}) "
                             "must be at least 1")
        self.env = env
        self.episode_length = int(episode_length)
        self.num_envs = int(num_envs)
        self.axis_name = axis_name

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def discrete(self) -> bool:
        return is_discrete(self.env)

    def reset(self, key: jax.Array, params: Any = None) -> Any:
        """[num_envs] fresh episodes from one key; ``params``, if given, go to every env's
        ``reset(key, params=params)``."""
        keys = jax.random.split(key, self.num_envs)
        return jax.vmap(self._reset_one, in_axes=(0, None), axis_name=self.axis_name)(
            keys, params)

    def step(self, state: Any, action: jax.Array) -> Any:
        """One action per env: ``action`` is [B] int32 (discrete) or [B, action_size]."""
        return jax.vmap(self._step_one, axis_name=self.axis_name)(state, action)

    def _reset_one(self, key: jax.Array, params: Any) -> Any:
        key_reset, key_next = jax.random.split(key)
        if params is None:
            state = self.env.reset(key_reset)
        else:
            state = self.env.reset(key_reset, params=params)
        zero = jnp.zeros_like(state.reward)
        info = {**state.info, "steps": jnp.int32(0), "truncation": zero,
                "final_obs": state.obs, "episode_return": zero, "reset_key": key_next}
        metrics = {**state.metrics, "episode_return": zero, "episode_length": jnp.int32(0)}
        return state.replace(info=info, metrics=metrics)

    def _step_one(self, state: Any, action: jax.Array) -> Any:
        own = {k: state.info[k] for k in INFO_KEYS}
        inner = state.replace(info=_without(state.info, INFO_KEYS),
                              metrics=_without(state.metrics, METRIC_KEYS))
        stepped = self.env.step(inner, action)
        steps = own["steps"] + 1
        terminated = stepped.done
        # Brax's convention: a step that terminates is never also a truncation.
        truncation = jnp.where(steps >= self.episode_length, 1.0 - terminated,
                               jnp.zeros_like(terminated))
        done = jnp.maximum(terminated, truncation)
        episode_return = own["episode_return"] + stepped.reward

        key_next, key_reset = jax.random.split(own["reset_key"])
        reset_from = getattr(self.env, "reset_from", None)
        fresh = (reset_from(stepped, key_reset) if reset_from is not None
                 else self.env.reset(key_reset))
        ended = done > 0
        merged = jax.tree.map(lambda f, s: jnp.where(ended, f, s), fresh, stepped)
        info = {**merged.info,
                "steps": jnp.where(ended, 0, steps).astype(jnp.int32),
                "truncation": truncation,
                "final_obs": stepped.obs,
                "episode_return": jnp.where(ended, jnp.zeros_like(episode_return),
                                            episode_return),
                "reset_key": key_next}
        metrics = {**stepped.metrics, "episode_return": episode_return,
                   "episode_length": steps}
        return merged.replace(reward=stepped.reward, done=done, metrics=metrics, info=info)


def wrap_for_training(env: Any, *, episode_length: int, num_envs: int) -> TrainingWrapper:
    """``env`` batched ``num_envs`` times, auto-resetting, truncated at ``episode_length``;
    vmapped under the env's ``batch_axis`` name when it has one."""
    return TrainingWrapper(env, episode_length=episode_length, num_envs=num_envs,
                           axis_name=getattr(env, "batch_axis", None))
