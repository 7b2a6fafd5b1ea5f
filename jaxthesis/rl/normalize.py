"""Running observation statistics and the normalisation PPO applies with them (optional).

Locomotion observations mix scales (joint angles ~0.1, velocities ~10), and a tanh network
learns much faster on standardised inputs, as Brax's PPO does by default. :class:`RunningStats`
merges batches exactly (Chan et al.'s parallel update); :func:`normalize` maps an observation to
``clip((obs - mean) / std, -clip, clip)`` with the std floored, so a constant input maps to 0.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

STD_MIN = 1e-2
CLIP = 10.0


@struct.dataclass
class RunningStats:
    """Per-dimension statistics of every observation seen so far: ``count`` (float32; 0 maps
    by the identity), [D] ``mean`` and ``m2``, the sum of squared deviations."""

    count: jax.Array
    mean: jax.Array
    m2: jax.Array

    @classmethod
    def zeros(cls, size: int) -> RunningStats:
        return cls(count=jnp.zeros((), jnp.float32), mean=jnp.zeros((size,), jnp.float32),
                   m2=jnp.zeros((size,), jnp.float32))

    @property
    def std(self) -> jax.Array:
        """[D] the population std, floored at ``STD_MIN``; 1 before any update."""
        var = self.m2 / jnp.maximum(self.count, 1.0)
        std = jnp.maximum(jnp.sqrt(var), STD_MIN)
        return jnp.where(self.count > 0, std, jnp.ones_like(std))

    def update(self, batch: jax.Array) -> RunningStats:
        """Merges ``batch`` ([..., D], every leading axis a sample axis) into the statistics.

        Chan et al. (1979): n = n_a + n_b, delta = mean_b - mean_a,
        mean = mean_a + delta n_b / n, m2 = m2_a + m2_b + delta^2 n_a n_b / n.
        """
        x = batch.reshape(-1, batch.shape[-1]).astype(jnp.float32)
        n_b = jnp.float32(x.shape[0])
        mean_b = jnp.mean(x, axis=0)
        m2_b = jnp.sum(jnp.square(x - mean_b), axis=0)
        n = self.count + n_b
        delta = mean_b - self.mean
        mean = self.mean + delta * (n_b / n)
        m2 = self.m2 + m2_b + jnp.square(delta) * (self.count * n_b / n)
        return RunningStats(count=n, mean=mean, m2=m2)


def normalize(stats: RunningStats | None, obs: jax.Array, *, clip: float = CLIP) -> jax.Array:
    """``clip((obs - mean) / std, -clip, clip)``; ``obs`` unchanged when ``stats`` is None."""
    if stats is None:
        return obs
    return jnp.clip((obs - stats.mean) / stats.std, -clip, clip)
