"""RLlib's PPO loss and its adaptive KL coefficient, as pure functions on arrays.

The dissertation trained with RLlib's PPO (tables A.5-A.7). Its loss per minibatch (RLlib's
``PPOTorchPolicy.loss``) is

    L = mean_i[ -min(r_i A_i, clip(r_i, 1 - eps, 1 + eps) A_i)          clipped surrogate
                + c_vf * clip((V(s_i) - G_i)^2, 0, vf_clip)             clipped value loss
                - c_ent * H(pi(.|s_i)) ]                                entropy bonus
        + beta * mean_i KL(pi_old(.|s_i) || pi(.|s_i))                  adaptive KL penalty

with r_i = exp(log pi(a_i|s_i) - log pi_old(a_i|s_i)) and the defaults eps = 0.3 (RLlib; table
A.6 tunes 0.3-0.35), c_vf = 1, vf_clip = 10 (table A.5), c_ent = 0 (table A.5), beta starting
at 0.2 or 0.3 (table A.6).

Two RLlib semantics worth stating: they differ from other PPOs, and each changed during RLlib's
1.x releases, which the dissertation (its chapter appeared in mid-2022) does not name. So both
are options of :class:`jaxthesis.rl.ppo.PPOConfig`, their defaults today's RLlib:

- ``value_clip="squared-error"``: since RLlib 1.11 (March 2022; ray-project/ray pull request
  22171) ``vf_clip_param`` clips the per-sample *squared error* at ``vf_clip``
  (``torch.clamp(vf_loss, 0, vf_clip_param)``, :func:`clipped_value_loss`): a sample whose
  squared error exceeds it contributes a constant and no gradient, so with table A.5's clip of
  10 a value more than sqrt(10) from its target does not learn. Before, ``"around-old"``, it was
  the value clipping of OpenAI's baselines,
  max((V - G)^2, (V_old + clip(V - V_old, -vf_clip, vf_clip) - G)^2)
  (:func:`value_loss_around_old`): each train batch may move a value by up to ``vf_clip`` from
  the rollout's prediction V_old, with the full gradient until it has.
- ``kl_from="all-epochs"``: beta adapts once per train batch (:func:`update_kl_coeff`, RLlib's
  ``KLCoeffMixin``) and multiplies the KL term directly; since RLlib gathered its learner
  statistics in a ``LearnerInfoBuilder`` (late 2021) it adapts from the KL averaged over every
  minibatch step of the batch; before, ``"last-epoch"``, from the mean over the last epoch's
  minibatches only (``do_minibatch_sgd`` reset its statistics at every epoch).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def clipped_surrogate_loss(
    log_prob: jax.Array,
    old_log_prob: jax.Array,
    advantages: jax.Array,
    clip_param: float | jax.Array,
) -> jax.Array:
    """Per-sample -min(r A, clip(r, 1 - eps, 1 + eps) A), r = exp(log_prob - old_log_prob).

    Args:
        log_prob: [N] log pi(a|s) under the current policy.
        old_log_prob: [N] log pi_old(a|s) recorded by the rollout.
        advantages: [N] (standardised) advantages.
        clip_param: eps.

    Returns:
        [N] the negated clipped surrogate; its mean is RLlib's ``policy_loss``.
    """
    ratio = jnp.exp(log_prob - old_log_prob)
    clipped = jnp.clip(ratio, 1.0 - clip_param, 1.0 + clip_param)
    return -jnp.minimum(ratio * advantages, clipped * advantages)


def clipped_value_loss(
    values: jax.Array, value_targets: jax.Array, vf_clip_param: float | jax.Array
) -> jax.Array:
    """Per-sample clip((V - G)^2, 0, vf_clip): RLlib's value loss (no 1/2 factor).

    Args:
        values: [N] V(s) under the current value network.
        value_targets: [N] lambda-returns G from the rollout.
        vf_clip_param: the clip on the squared error (table A.5: 10).

    Returns:
        [N] the clipped squared errors; their mean is RLlib's ``vf_loss``.
    """
    return jnp.clip(jnp.square(values - value_targets), 0.0, vf_clip_param)


def value_loss_around_old(
    values: jax.Array, old_values: jax.Array, value_targets: jax.Array,
    vf_clip_param: float | jax.Array,
) -> jax.Array:
    """Per-sample max((V - G)^2, (V_old + clip(V - V_old, -c, c) - G)^2): RLlib's value loss
    before release 1.11 (and OpenAI baselines' PPO2), no 1/2 factor.

    Args:
        values: [N] V(s) under the current parameters.
        old_values: [N] V_old(s), the prediction of the parameters that collected the rollout.
        value_targets: [N] the GAE value targets G.
        vf_clip_param: c, how far one train batch may move a value (table A.5: 10).

    Returns:
        [N] the losses; their mean is that RLlib's ``vf_loss``.
    """
    clipped = old_values + jnp.clip(values - old_values, -vf_clip_param, vf_clip_param)
    return jnp.maximum(jnp.square(values - value_targets), jnp.square(clipped - value_targets))


def ppo_loss(
    *,
    log_prob: jax.Array,
    old_log_prob: jax.Array,
    advantages: jax.Array,
    kl: jax.Array,
    entropy: jax.Array,
    values: jax.Array,
    value_targets: jax.Array,
    kl_coeff: float | jax.Array,
    clip_param: float | jax.Array,
    vf_clip_param: float | jax.Array = 10.0,
    vf_loss_coeff: float | jax.Array = 1.0,
    entropy_coeff: float | jax.Array = 0.0,
    old_values: jax.Array | None = None,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """RLlib's total PPO loss on one minibatch (the module docstring's L).

    Args:
        log_prob, old_log_prob, advantages: [N], as in :func:`clipped_surrogate_loss`.
        kl: [N] KL(pi_old || pi) per sample.
        entropy: [N] H(pi(.|s)) per sample.
        values, value_targets: [N], as in :func:`clipped_value_loss`.
        kl_coeff: beta, the current adaptive KL coefficient.
        clip_param: eps.
        vf_clip_param, vf_loss_coeff, entropy_coeff: as in the module docstring.
        old_values: [N] the rollout's value predictions: given, the value loss is
            :func:`value_loss_around_old` (RLlib before 1.11); None, :func:`clipped_value_loss`.

    Returns:
        (scalar loss, metrics): ``total_loss``, ``policy_loss``, ``vf_loss``, ``kl``,
        ``entropy`` and ``clip_fraction`` (the share of ratios outside [1 - eps, 1 + eps]).
    """
    surrogate = clipped_surrogate_loss(log_prob, old_log_prob, advantages, clip_param)
    vf_loss = (clipped_value_loss(values, value_targets, vf_clip_param) if old_values is None
               else value_loss_around_old(values, old_values, value_targets, vf_clip_param))
    mean_kl = jnp.mean(kl)
    total = jnp.mean(surrogate + vf_loss_coeff * vf_loss - entropy_coeff * entropy)
    total = total + kl_coeff * mean_kl
    ratio = jnp.exp(log_prob - old_log_prob)
    metrics = {
        "total_loss": total,
        "policy_loss": jnp.mean(surrogate),
        "vf_loss": jnp.mean(vf_loss),
        "kl": mean_kl,
        "entropy": jnp.mean(entropy),
        "clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > clip_param).astype(jnp.float32)),
    }
    return total, metrics


def update_kl_coeff(
    kl_coeff: jax.Array, sampled_kl: jax.Array, kl_target: float | jax.Array
) -> jax.Array:
    """RLlib's adaptive KL rule, applied after each train batch.

    beta <- 1.5 beta if KL > 2 target; 0.5 beta if KL < target / 2; unchanged otherwise.

    Args:
        kl_coeff: beta before the update (any shape; elementwise).
        sampled_kl: the train batch's mean KL(pi_old || pi), same shape.
        kl_target: the target KL (table A.5: 0.01).
    """
    kl_coeff = jnp.asarray(kl_coeff)
    grown = jnp.where(sampled_kl > 2.0 * kl_target, 1.5 * kl_coeff, kl_coeff)
    return jnp.where(sampled_kl < 0.5 * kl_target, 0.5 * kl_coeff, grown)


def standardize(x: jax.Array) -> jax.Array:
    """(x - mean) / max(std, 1e-4) over the whole array: RLlib's ``standardized``, which PPO
    applies to the advantages of each train batch before the minibatch epochs."""
    return (x - jnp.mean(x)) / jnp.maximum(jnp.std(x), 1e-4)
