"""Evaluation metrics of section 1.5.5 as pure functions of box paths."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxthesis.pushing.cost import band_fraction


def segment_lengths(path: jax.Array, valid: jax.Array | None = None) -> jax.Array:
    """[..., H] d(p_t, p_{t+1}) of eq. (1.20) from ``path`` [..., H + 1, 2] box-centre x-y
    positions; 0 where the optional ``valid`` [..., H] is off.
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
    """l(tau_low): the path length on y < boundary_y, a crossing segment split where it
    crosses (as :func:`~jaxthesis.pushing.cost.segment_mu`).
    """
    frac = band_fraction(path[..., :-1, 1], path[..., 1:, 1], boundary_y)
    return jnp.sum(frac * segment_lengths(path, valid), axis=-1)


def alpha(path: jax.Array, valid: jax.Array | None = None, *, boundary_y: float = 0.0) -> jax.Array:
    """[...] alpha(tau) = l(tau_low) / l(tau) in [0, 1], eq. (1.19); 0 for a box that never moved.

    Shapes as :func:`segment_lengths`; ``boundary_y``: table A.4's y = 0, low friction below.
    """
    total = path_length(path, valid)
    low = low_band_length(path, valid, boundary_y=boundary_y)
    return jnp.where(total > 0, low / jnp.where(total > 0, total, 1.0), 0.0)
