"""The environment API that the PPO trainer consumes: Brax's, with a flag for discrete actions.

An environment is pure: ``reset(key) -> State`` and ``step(state, action) -> State`` on one
(unbatched) environment. :class:`State` mirrors ``brax.envs.base.State`` with the physics state
under ``data`` (DESIGN.md); the wrappers and the trainer touch only ``obs``, ``reward``,
``done``, ``metrics`` and ``info`` and never name the physics field, so a Brax env (whose
state calls it ``pipeline_state``) runs through them unchanged.

Conventions every env here keeps, as Brax's and Playground's do:

- ``done`` is 1.0 on the step that *terminates* the episode (a goal reached, a fall); the time
  limit is not the env's business: :mod:`jaxthesis.rl.wrappers` adds it as ``truncation``.
- ``reset`` and ``step`` return the same pytree structure (same ``metrics`` and ``info`` keys),
  so auto-reset can select between them leaf by leaf.
- ``metrics`` holds the step's named reward terms (Playground: one entry per term), for logging.

Two optional extensions, used by :mod:`jaxthesis.rl.wrappers` when present:

- ``reset(key, params=...)``: task numbers (friction, masses, a configuration) as a pytree of
  arrays, so tasks that differ only in them share one program (vmap over params);
- ``reset_from(state, key) -> State``: the fresh episode that follows ``state``, carrying over
  what persists across episodes (its params, running statistics).
"""

from __future__ import annotations

import abc
from typing import Any

import jax
from flax import struct


@struct.dataclass
class State:
    """One environment's state (batched: every leaf gains a leading [B] axis).

    Attributes:
        data: the physics state (an ``mjx.Data``, or any pytree for a toy task).
        obs: [obs_size] float32 observation.
        reward: float32 scalar, the reward of the step that led here (0 after reset).
        done: float32 scalar, 1.0 when that step terminated the episode.
        metrics: named float32 scalars for logging (reward terms, success).
        info: task bookkeeping that is not observed (targets, counters, RNG keys).
    """

    data: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, Any] = struct.field(default_factory=dict)


class Env(abc.ABC):
    """A pure, unbatched environment with Brax's API.

    Attributes:
        discrete: True when actions are integer indices in ``[0, action_size)``; False (Brax's
            only case) when they are float vectors of ``action_size`` numbers.
    """

    discrete: bool = False

    @abc.abstractmethod
    def reset(self, key: jax.Array) -> State:
        """A fresh episode's first state, drawn from ``key``."""

    @abc.abstractmethod
    def step(self, state: State, action: jax.Array) -> State:
        """The state after one action: int32 scalar if ``discrete``, else [action_size]."""

    @property
    @abc.abstractmethod
    def observation_size(self) -> int:
        """Length of ``obs``."""

    @property
    @abc.abstractmethod
    def action_size(self) -> int:
        """Number of discrete actions, or the length of a continuous action vector."""


def is_discrete(env: Any) -> bool:
    """Whether ``env`` takes discrete actions; Brax envs, which lack the flag, are continuous."""
    return bool(getattr(env, "discrete", False))
