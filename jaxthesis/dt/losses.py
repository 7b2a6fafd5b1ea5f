"""The behaviour-cloning loss of eq. (2.4), masked on padding; importable without a dataset."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def action_loss(predicted: jax.Array, target: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean squared action error over the valid steps of a batch of segments.

    eq. (2.4) sums ||pi(a_j | ...) - a_j||^2 over a segment's K steps; like the reference DT
    code we average it over the valid (non-padding) steps of the batch and the action
    dimensions, a constant rescaling that AdamW's step size absorbs.

    Args:
        predicted: [B, K, act_dim] predicted actions.
        target: [B, K, act_dim] dataset actions.
        mask: [B, K] bool, True on valid steps.

    Returns:
        A float32 scalar (0 when nothing is valid).
    """
    on = mask.astype(predicted.dtype)[..., None]
    squared = jnp.square(predicted - target) * on
    count = jnp.maximum(on.sum() * predicted.shape[-1], 1.0)
    return squared.sum() / count
