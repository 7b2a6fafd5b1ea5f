"""The environment API that the PPO trainer consumes: Brax's, with a flag for discrete actions.

Pure, unbatched ``reset(key)`` / ``step(state, action)``; ``done`` is termination only (the time
limit is the wrappers' ``truncation``), and reset and step return one pytree structure. Optional:
``reset(key, params=...)`` (tasks share one program) and ``reset_from(state, key)``.
"""

from __future__ import annotations

import abc
from typing import Any

import jax
from flax import struct


@struct.dataclass
class State:
    """One env's state (batched: a leading [B]): physics ``data``, ``obs`` [obs_size], float32
    ``reward`` and ``done``, named scalar ``metrics`` and unobserved ``info``.
    """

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
