"""Evaluation metrics of section 1.5.5 as pure functions of box paths."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxthesis.pushing.cost import band_fraction


def segment_lengths(path: jax.Array, valid: jax.Array | None = None) -> jax.Array:
    """d(p_t, p_{t+1}) of eq. (1.20).

    Args:
        path: [..., H + 1, 2] box-centre x-y positions p_0 ... p_H.
        valid: [..., H] optional mask of the segments inside the episode.

    Returns:
        [..., H] segment lengths (0 where not valid).
    """
    lengths = jnp.linalg.norm(path[..., 1:, :] - path[..., :-1, :], axis=-1)
    if valid is not None:
        lengths = jnp.where(valid, lengths, 0.0)
    return lengths


def path_length(path: jax.Array, valid: jax.Array | None = None) -> jax.Array:
    """l(tau) = sum_t d(p_t, p_{t+1}), eq. (1.20); shapes as :func:`segment_lengths`."""
    return jnp.sum(segment_lengths(path, valid), axis=-1)


def low_band_length(
    path: jax.Array, valid: jax.Array | None = None, *, boundary_y: float = 0.0
) -> jax.Array:
    """l(tau_low): the path length on the low-friction band y < boundary_y.

    A segment that crosses the boundary is split where it crosses (the same rule as the
    cost's :func:`~jaxthesis.pushing.cost.segment_mu`).
    """
    frac = band_fraction(path[..., :-1, 1], path[..., 1:, 1], boundary_y)
    return jnp.sum(frac * segment_lengths(path, valid), axis=-1)


def alpha(path: jax.Array, valid: jax.Array | None = None, *, boundary_y: float = 0.0) -> jax.Array:
    """alpha(tau) = l(tau_low) / l(tau), eq. (1.19); 0 for a box that never moved.

    Args:
        path: [..., H + 1, 2] box-centre x-y positions.
        valid: [..., H] optional mask of the segments inside the episode.
        boundary_y: the band boundary (table A.4: y = 0, low friction below).

    Returns:
        [...] the share of the box's path on the low-friction band, in [0, 1].
    """
    total = path_length(path, valid)
    low = low_band_length(path, valid, boundary_y=boundary_y)
    return jnp.where(total > 0, low / jnp.where(total > 0, total, 1.0), 0.0)
