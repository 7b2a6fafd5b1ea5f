"""RLlib's PPO loss terms and adaptive KL rule on hand-computed numbers."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.rl import losses

# Three samples shared by the tests: ratios r = [1.5, 0.5, 1.1], advantages A = [2, -1, -3].
LOG_PROB = jnp.log(jnp.array([1.5, 0.5, 1.1]))
OLD_LOG_PROB = jnp.zeros(3)
ADVANTAGES = jnp.array([2.0, -1.0, -3.0])
VALUES = jnp.array([1.0, 0.0, 5.0])
TARGETS = jnp.array([3.0, 0.5, -1.0])


@pytest.fixture(scope="module")
def surrogate():
    return jax.jit(losses.clipped_surrogate_loss)


def test_clipped_surrogate(surrogate):
    # eps = 0.3, so clip(r) = [1.3, 0.7, 1.1]:
    #   i=0: min(1.5 * 2, 1.3 * 2) = min(3.0, 2.6) = 2.6          -> -2.6
    #   i=1: min(0.5 * -1, 0.7 * -1) = min(-0.5, -0.7) = -0.7      ->  0.7
    #   i=2: min(1.1 * -3, 1.1 * -3) = -3.3                        ->  3.3
    out = surrogate(LOG_PROB, OLD_LOG_PROB, ADVANTAGES, 0.3)
    np.testing.assert_allclose(out, [-2.6, 0.7, 3.3], rtol=1e-5)
    # A wider eps = 0.6 clips nothing (every r lies in [0.4, 1.6]): -r A = [-3.0, 0.5, 3.3].
    np.testing.assert_allclose(surrogate(LOG_PROB, OLD_LOG_PROB, ADVANTAGES, 0.6),
                               [-3.0, 0.5, 3.3], rtol=1e-5)


def test_clipped_surrogate_gradient_vanishes_when_clipped():
    # d/dlogp of -min(r A, clip(r) A) = -r A where the unclipped term is the min, else 0:
    #   i=0 clipped (2.6 < 3.0): 0;  i=1 clipped (-0.7 < -0.5): 0;  i=2 unclipped: -1.1 * -3 = 3.3
    grad = jax.grad(lambda lp: jnp.sum(losses.clipped_surrogate_loss(
        lp, OLD_LOG_PROB, ADVANTAGES, 0.3)))(LOG_PROB)
    np.testing.assert_allclose(grad, [0.0, 0.0, 3.3], rtol=1e-5, atol=1e-7)


def test_clipped_value_loss_clips_the_squared_error():
    # (V - G)^2 = [(1 - 3)^2, (0 - 0.5)^2, (5 + 1)^2] = [4, 0.25, 36]; clip at 10 -> [4, 0.25, 10]
    out = losses.clipped_value_loss(VALUES, TARGETS, 10.0)
    np.testing.assert_allclose(out, [4.0, 0.25, 10.0], rtol=1e-6)
    # The clipped sample gives no gradient; the others 2 (V - G) = [-4, -1].
    grad = jax.grad(lambda v: jnp.sum(losses.clipped_value_loss(v, TARGETS, 10.0)))(VALUES)
    np.testing.assert_allclose(grad, [-4.0, -1.0, 0.0], rtol=1e-6)


def test_value_loss_around_old_is_earlier_rllibs():
    old = jnp.array([0.0, 1.0, 5.2])
    # V - V_old = [1, -1, -0.2], clipped at c = 0.5 -> [0.5, -0.5, -0.2]: V_clip = [0.5, 0.5, 5]
    # (V - G)^2 = [4, 0.25, 36]; (V_clip - G)^2 = [6.25, 0, 36]; max -> [6.25, 0.25, 36]
    out = losses.value_loss_around_old(VALUES, old, TARGETS, 0.5)
    np.testing.assert_allclose(out, [6.25, 0.25, 36.0], rtol=1e-6)
    # i=0: the clipped term is the max and flat in V: no gradient; i=1: the unclipped term is
    # the max, 2 (V - G) = -1; i=2: inside the clip both terms are (V - G)^2: 2 (V - G) = 12.
    grad = jax.grad(lambda v: jnp.sum(losses.value_loss_around_old(v, old, TARGETS, 0.5)))(
        VALUES)
    np.testing.assert_allclose(grad, [0.0, -1.0, 12.0], rtol=1e-6)
    # Unlike the squared error's clamp (RLlib 1.11 on), a value far from its target still
    # learns until it has moved c:
    far = losses.value_loss_around_old(jnp.array([0.0]), jnp.array([0.0]), jnp.array([50.0]),
                                       10.0)
    assert float(far[0]) == 2500.0
    assert float(jax.grad(lambda v: losses.clipped_value_loss(v, 50.0, 10.0)[0])(
        jnp.array([0.0]))[0]) == 0.0
    assert float(jax.grad(lambda v: losses.value_loss_around_old(
        v, jnp.array([0.0]), jnp.array([50.0]), 10.0)[0])(jnp.array([0.0]))[0]) == -100.0


def test_total_loss_with_kl_penalty():
    # policy: mean(-2.6, 0.7, 3.3) = 1.4 / 3 = 0.466667
    # vf:     mean(4, 0.25, 10) = 14.25 / 3 = 4.75, weighted by 0.5 -> 2.375
    # entropy: mean(1.0, 0.6, 0.2) = 0.6, weighted by 0.01 -> -0.006
    # KL:     mean(0.01, 0.02, 0.03) = 0.02, times beta 0.2 -> 0.004
    # total = 0.466667 + 2.375 - 0.006 + 0.004 = 2.839667
    total, metrics = jax.jit(losses.ppo_loss)(
        log_prob=LOG_PROB, old_log_prob=OLD_LOG_PROB, advantages=ADVANTAGES,
        kl=jnp.array([0.01, 0.02, 0.03]), entropy=jnp.array([1.0, 0.6, 0.2]), values=VALUES,
        value_targets=TARGETS, kl_coeff=0.2, clip_param=0.3, vf_clip_param=10.0,
        vf_loss_coeff=0.5, entropy_coeff=0.01)
    np.testing.assert_allclose(total, 1.4 / 3 + 2.375 - 0.006 + 0.004, rtol=1e-5)
    np.testing.assert_allclose(metrics["policy_loss"], 1.4 / 3, rtol=1e-5)
    np.testing.assert_allclose(metrics["vf_loss"], 4.75, rtol=1e-6)
    np.testing.assert_allclose(metrics["kl"], 0.02, rtol=1e-6)
    np.testing.assert_allclose(metrics["entropy"], 0.6, rtol=1e-6)
    # |r - 1| = [0.5, 0.5, 0.1]: two of three ratios lie outside [0.7, 1.3].
    np.testing.assert_allclose(metrics["clip_fraction"], 2 / 3, rtol=1e-6)


def test_kl_penalty_gradient_is_beta_times_kl_gradient():
    # With everything else constant, d total / d kl_i = beta / N = 0.3 / 3 = 0.1.
    def total(kl):
        return losses.ppo_loss(log_prob=LOG_PROB, old_log_prob=OLD_LOG_PROB,
                               advantages=ADVANTAGES, kl=kl, entropy=jnp.zeros(3),
                               values=VALUES, value_targets=TARGETS, kl_coeff=0.3,
                               clip_param=0.3)[0]
    np.testing.assert_allclose(jax.grad(total)(jnp.full(3, 0.05)), [0.1, 0.1, 0.1], rtol=1e-6)


def test_adaptive_kl_coefficient_rule():
    # target 0.01: KL > 0.02 -> beta * 1.5; KL < 0.005 -> beta * 0.5; otherwise unchanged
    # (the bounds themselves are inside: RLlib's comparisons are strict).
    kl = jnp.array([0.03, 0.004, 0.01, 0.02, 0.005, 0.0])
    beta = jnp.array([0.2, 0.2, 0.2, 0.3, 0.3, 0.3])
    out = jax.jit(losses.update_kl_coeff)(beta, kl, 0.01)
    np.testing.assert_allclose(out, [0.3, 0.1, 0.2, 0.3, 0.3, 0.15], rtol=1e-6)


def test_adaptive_kl_coefficient_sequence():
    # Repeated updates from 0.2: KL high twice (0.2 -> 0.3 -> 0.45), then low (-> 0.225).
    beta = jnp.float32(0.2)
    for kl in (0.05, 0.021, 0.001):
        beta = losses.update_kl_coeff(beta, jnp.float32(kl), 0.01)
    np.testing.assert_allclose(beta, 0.2 * 1.5 * 1.5 * 0.5, rtol=1e-6)


def test_standardize():
    # [1, 2, 3]: mean 2, std sqrt(2/3) -> [-1.224745, 0, 1.224745]; a constant stays 0 (std floor).
    np.testing.assert_allclose(losses.standardize(jnp.array([1.0, 2.0, 3.0])),
                               [-math.sqrt(1.5), 0.0, math.sqrt(1.5)], rtol=1e-5)
    np.testing.assert_allclose(losses.standardize(jnp.full(4, 7.0)), np.zeros(4))
