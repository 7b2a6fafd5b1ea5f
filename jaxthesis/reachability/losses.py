"""Conditional binary NCE (eq. 3.6).

    J = E_{(x+, y) ~ P(X, Y)} log sigma(f(x+, y))
        + K E_{y ~ P_Y} E_{x- ~ P_n} log(1 - sigma(f(x-, y)))

The loss is -J. K weights the mean over M negatives, so the optimum is still
exp f = P(x|y) / (K P_n(x)) (eq. 3.7) and K is a traced float a sweep can vmap.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def binary_nce_loss(f_pos: jax.Array, f_neg: jax.Array, K: jax.Array) -> jax.Array:
    """-J of eq. (3.6) from ``f_pos`` [B], ``f_neg`` [B, M] and the scalar ratio ``K``."""
    positive = jnp.mean(jax.nn.log_sigmoid(f_pos))
    negative = jnp.mean(jax.nn.log_sigmoid(-f_neg))  # log(1 - sigma(f)) = log sigma(-f)
    return -(positive + K * negative)


def classifier_accuracy(f_pos: jax.Array, f_neg: jax.Array, K: jax.Array) -> jax.Array:
    """Share of pairs classified right at the Bayes threshold f = 0, weighting negatives by K."""
    right_pos = jnp.mean(f_pos > 0)
    right_neg = jnp.mean(f_neg <= 0)
    return (right_pos + K * right_neg) / (1 + K)
