"""The training wrapper: an episode-length limit, auto-reset with fresh randomness, and vmap.

A step that ends an episode returns the next episode's first observation from a fresh ``reset``
(Brax's ``AutoResetWrapper`` replays a cached state), keeping ``info['truncation']``,
``info['final_obs']`` (GAE's bootstrap) and ``metrics['episode_return'/'episode_length']``. Every
step runs ``reset`` and selects leaf by leaf (under ``vmap`` a branch runs both sides anyway).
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
    """A batch of ``num_envs`` auto-resetting copies of ``env``, truncated at
    ``episode_length``; ``axis_name`` names the batch's vmap axis.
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
