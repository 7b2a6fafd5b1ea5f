"""The trainer convention shared by every study: ``make_train(config) -> train``.

A :class:`Trainer` bundles a pure ``init(*inputs) -> state`` and a pure ``chunk(state) ->
(state, metrics)`` that runs a fixed number of training steps as a ``lax.scan``. Calling the
trainer runs the whole training as one pure function, so ``jax.jit(jax.vmap(train))`` trains a
batch of seeds and sweep members in one compiled program; the host-side driver
(:func:`jaxthesis.core.run.run_chunks`) runs the same two functions chunk by chunk instead, to
show progress and write checkpoints between chunks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class Trainer:
    """``init``, ``chunk`` and how many chunks make a run.

    Attributes:
        init: ``(*inputs) -> state``, pure.
        chunk: ``state -> (state, metrics)``, pure; metrics carry a leading [steps] axis.
        num_chunks: chunks in a whole run.
    """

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
