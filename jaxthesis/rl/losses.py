"""RLlib's PPO loss and its adaptive KL coefficient, as pure functions on arrays.

    L = mean_i[ -min(r_i A_i, clip(r_i, 1 - eps, 1 + eps) A_i)          clipped surrogate
                + c_vf * clip((V(s_i) - G_i)^2, 0, vf_clip)             clipped value loss
                - c_ent * H(pi(.|s_i)) ]                                entropy bonus
        + beta * mean_i KL(pi_old(.|s_i) || pi(.|s_i))                  adaptive KL penalty

with r_i = pi(a_i|s_i) / pi_old(a_i|s_i) (tables A.5-A.6). RLlib's value clip and KL changed
within 1.x: both are :class:`jaxthesis.rl.ppo.PPOConfig` options (docs/chapter1.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def clipped_surrogate_loss(log_prob: jax.Array, old_log_prob: jax.Array, advantages: jax.Array,
                           clip_param: float | jax.Array) -> jax.Array:
    """[N] -min(r A, clip(r, 1 - eps, 1 + eps) A), r = exp(log_prob - old_log_prob), from [N]
    log-probabilities (current and the rollout's) and advantages; eps = ``clip_param``."""
    ratio = jnp.exp(log_prob - old_log_prob)
    clipped = jnp.clip(ratio, 1.0 - clip_param, 1.0 + clip_param)
    return -jnp.minimum(ratio * advantages, clipped * advantages)


def clipped_value_loss(values: jax.Array, value_targets: jax.Array,
                       vf_clip_param: float | jax.Array) -> jax.Array:
    """[N] clip((V - G)^2, 0, vf_clip), RLlib's value loss since 1.11 (no 1/2 factor): a value
    more than sqrt(vf_clip) from its target gets no gradient."""
    return jnp.clip(jnp.square(values - value_targets), 0.0, vf_clip_param)


def value_loss_around_old(values: jax.Array, old_values: jax.Array, value_targets: jax.Array,
                          vf_clip_param: float | jax.Array) -> jax.Array:
    """[N] max((V - G)^2, (V_old + clip(V - V_old, -c, c) - G)^2), RLlib's value loss before
    1.11 (and OpenAI baselines'): a train batch moves a value up to c from the rollout's."""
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
    """The module docstring's L on one minibatch of [N] arrays -> (loss, metrics).

    With ``old_values`` the value loss is :func:`value_loss_around_old`, else
    :func:`clipped_value_loss`.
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


def update_kl_coeff(kl_coeff: jax.Array, sampled_kl: jax.Array,
                    kl_target: float | jax.Array) -> jax.Array:
    """RLlib's adaptive KL rule after each train batch, elementwise: beta <- 1.5 beta if
    KL > 2 target, 0.5 beta if KL < target / 2 (table A.5: target 0.01)."""
    kl_coeff = jnp.asarray(kl_coeff)
    grown = jnp.where(sampled_kl > 2.0 * kl_target, 1.5 * kl_coeff, kl_coeff)
    return jnp.where(sampled_kl < 0.5 * kl_target, 0.5 * kl_coeff, grown)


def standardize(x: jax.Array) -> jax.Array:
    """(x - mean) / max(std, 1e-4) over the whole array: RLlib's ``standardized``, applied to
    each train batch's advantages."""
    return (x - jnp.mean(x)) / jnp.maximum(jnp.std(x), 1e-4)
