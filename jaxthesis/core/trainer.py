"""The trainer convention shared by every study: ``make_train(config) -> Trainer``.

``jax.jit(jax.vmap(trainer))`` trains seeds and sweep members as one program;
:func:`jaxthesis.core.run.run_chunks` runs its ``chunk`` one call at a time instead.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class Trainer:
    """Pure ``init(*inputs) -> state`` and ``chunk(state) -> (state, metrics)`` (a ``lax.scan``
    of steps; metrics lead with [steps]), and the chunks in a run."""

    init: Callable[..., Any]
    chunk: Callable[[Any], tuple[Any, Any]]
    num_chunks: int

    def __call__(self, *inputs: Any) -> tuple[Any, Any]:
        """The whole run: returns (final state, metrics stacked as [num_chunks, steps, ...])."""
        state = self.init(*inputs)
        return jax.lax.scan(lambda s, _: self.chunk(s), state, None, length=self.num_chunks)


class SweepMember:
    """Base of a study's frozen ``Member`` dataclass: named in the run's files by its
    ``setting`` (a str property) and its ``seed`` field."""

    @property
    def label(self) -> str:
        return f"{self.setting},seed={self.seed}"


def seed_keys(members: list[SweepMember]) -> jax.Array:
    """[M, 2] the members' PRNG keys, ``PRNGKey(seed)`` each."""
    return jnp.stack([jax.random.PRNGKey(m.seed) for m in members])


def stack(trees: list[Any]) -> Any:
    """Members' pytrees stacked into one with a leading [M] axis, for ``jax.vmap``."""
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *trees)


def scan_steps(step: Callable[[Any], tuple[Any, Any]], num_steps: int):
    """Turns ``step: state -> (state, metrics)`` into a chunk of ``num_steps`` scanned steps."""

    def chunk(state):
        return jax.lax.scan(lambda s, _: step(s), state, None, length=num_steps)

    return chunk
