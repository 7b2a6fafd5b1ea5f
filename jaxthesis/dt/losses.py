"""The behaviour-cloning loss of eq. (2.4), masked on padding; importable without a dataset."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def action_loss(predicted: jax.Array, target: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean squared action error over the valid steps, [B, K, act_dim] x 2 and mask [B, K] -> [].

    eq. (2.4) sums over a segment's K steps; like the reference DT code we average over the valid
    steps and action dimensions (a rescaling AdamW absorbs). 0 when nothing is valid.
    """
    return squared_error_sum(predicted, target, mask) / jnp.maximum(
        error_count(mask, predicted.shape[-1]), 1.0)


def squared_error_sum(predicted: jax.Array, target: jax.Array, mask: jax.Array) -> jax.Array:
    """The numerator of :func:`action_loss`: squared errors summed over the valid steps."""
    on = mask.astype(predicted.dtype)[..., None]
    return (jnp.square(predicted - target) * on).sum()


def error_count(mask: jax.Array, act_dim: int) -> jax.Array:
    """The denominator of :func:`action_loss` before its floor of 1: valid steps x act_dim."""
    return mask.sum().astype(jnp.float32) * act_dim
