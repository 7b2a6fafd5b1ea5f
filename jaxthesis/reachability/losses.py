"""Conditional binary NCE (eq. 3.6).

    J = E_{(x+, y) ~ P(X, Y)} log sigma(f(x+, y))
        + K E_{y ~ P_Y} E_{x- ~ P_n} log(1 - sigma(f(x-, y)))

The loss is -J. K enters as the weight of the negative term: with a fixed number M of negatives
per positive, the negative expectation is their mean, so the Bayes optimum is still
exp f = P(x|y) / (K P_n(x)) (eq. 3.7, appendix C.2) while K stays a traced float that a sweep
can vmap over (and need not be an integer).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def binary_nce_loss(f_pos: jax.Array, f_neg: jax.Array, K: jax.Array) -> jax.Array:
    """-J of eq. (3.6).

    Args:
        f_pos: [B] scores of the positive pairs.
        f_neg: [B, M] scores of each positive's y against M negatives.
        K: the negative-to-positive ratio (scalar).

    Returns:
        The scalar loss.
    """
    positive = jnp.mean(jax.nn.log_sigmoid(f_pos))
    negative = jnp.mean(jax.nn.log_sigmoid(-f_neg))  # log(1 - sigma(f)) = log sigma(-f)
    return -(positive + K * negative)


def classifier_accuracy(f_pos: jax.Array, f_neg: jax.Array, K: jax.Array) -> jax.Array:
    """Share of pairs classified right at the Bayes threshold f = 0, weighting negatives by K."""
    right_pos = jnp.mean(f_pos > 0)
    right_neg = jnp.mean(f_neg <= 0)
    return (right_pos + K * right_neg) / (1 + K)
