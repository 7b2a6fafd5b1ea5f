"""The environment API that the PPO trainer consumes: Brax's, with a flag for discrete actions.

A pure, unbatched ``reset(key) -> State`` and ``step(state, action) -> State``. The wrappers and
the trainer never name :class:`State`'s physics field, so a Brax env (``pipeline_state``) runs
through them unchanged. As in Brax and Playground, ``done`` marks termination only (the time
limit is :mod:`jaxthesis.rl.wrappers`' ``truncation``), ``reset`` and ``step`` return the same
pytree structure (auto-reset selects leaf by leaf), and ``metrics`` holds the named reward terms.
Optional: ``reset(key, params=...)`` takes a task's numbers as arrays (tasks then share one
program), and ``reset_from(state, key)`` starts the next episode carrying over what persists.
"""

from __future__ import annotations

import abc
from typing import Any

import jax
from flax import struct


@struct.dataclass
class State:
    """One environment's state (batched: a leading [B] on every leaf): ``data`` the physics
    (an ``mjx.Data``, any pytree for a toy task), ``obs`` [obs_size], the float32 scalars
    ``reward`` of the step that led here and ``done`` (1.0: it terminated the episode), named
    scalar ``metrics`` and unobserved ``info`` (targets, counters, keys)."""

    data: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, Any] = struct.field(default_factory=dict)


class Env(abc.ABC):
    """A pure, unbatched environment with Brax's API; ``discrete``: integer actions in
    ``[0, action_size)``, else (Brax's only case) float vectors."""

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
