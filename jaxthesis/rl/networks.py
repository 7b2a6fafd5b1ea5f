"""Policy and value networks and the two action distributions of PPO (appendix A.2.2).

RLlib's ``FullyConnectedNetwork``: separate policy and value networks of two 512-unit tanh
layers, ``normc`` initialisation (0.01 on the outputs); the "512-unit linear output layer" is read
as the linear output on top. A distribution is a flat ``[..., P]`` array (RLlib's
``ACTION_DIST_INPUTS``: logits, P = A, or means and log-stds, P = 2A).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

_LOG_2PI = math.log(2 * math.pi)


def normc_init(std: float = 1.0) -> nn.initializers.Initializer:
    """RLlib's ``normc_initializer``: N(0, 1), each output column ([in, out]) of norm ``std``."""

    def init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
        w = jax.random.normal(key, shape, dtype)
        return w * std / jnp.sqrt(jnp.sum(jnp.square(w), axis=0, keepdims=True))

    return init


class MLP(nn.Module):
    """tanh ``hidden_sizes`` layers, then a linear ``out_size`` output (normc scale ``out_std``)."""

    hidden_sizes: Sequence[int]
    out_size: int
    out_std: float = 0.01

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:  # [..., in] -> [..., out_size]
        for width in self.hidden_sizes:
            x = nn.tanh(nn.Dense(width, kernel_init=normc_init(1.0))(x))
        return nn.Dense(self.out_size, kernel_init=normc_init(self.out_std))(x)


class PolicyNetwork(nn.Module):
    """obs -> logits, or a Gaussian's (mean, log_std) when ``continuous``."""

    hidden_sizes: Sequence[int]
    action_size: int
    continuous: bool = False
    init_log_std: float = 0.0

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        """[..., obs_size] -> [..., A] logits, or [..., 2A] = (mean, log_std)."""
        out = MLP(self.hidden_sizes, self.action_size, out_std=0.01, name="mlp")(obs)
        if not self.continuous:
            return out
        # A state-independent log-std (RLlib's ``free_log_std=True``).
        log_std = self.param("log_std", nn.initializers.constant(self.init_log_std),
                             (self.action_size,))
        return jnp.concatenate([out, jnp.broadcast_to(log_std, out.shape)], axis=-1)


class ValueNetwork(nn.Module):
    """obs -> V(obs), with no layers shared with the policy."""

    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:  # [..., obs_size] -> [...]
        return MLP(self.hidden_sizes, 1, out_std=0.01, name="mlp")(obs)[..., 0]


@dataclasses.dataclass(frozen=True)
class Categorical:
    """A categorical distribution over ``num_actions`` actions, parametrised by logits [..., A]."""

    num_actions: int

    @property
    def param_size(self) -> int:
        return self.num_actions

    def sample(self, key: jax.Array, logits: jax.Array) -> jax.Array:
        """[..., A] -> [...] int32 actions."""
        return jax.random.categorical(key, logits, axis=-1).astype(jnp.int32)

    def mode(self, logits: jax.Array) -> jax.Array:
        """[..., A] -> [...] int32, the most likely action."""
        return jnp.argmax(logits, axis=-1).astype(jnp.int32)

    def log_prob(self, logits: jax.Array, action: jax.Array) -> jax.Array:
        """log pi(a): [..., A], [...] -> [...]."""
        log_p = jax.nn.log_softmax(logits, axis=-1)
        return jnp.take_along_axis(log_p, action[..., None].astype(jnp.int32), axis=-1)[..., 0]

    def entropy(self, logits: jax.Array) -> jax.Array:
        """-sum_a p log p: [..., A] -> [...]."""
        log_p = jax.nn.log_softmax(logits, axis=-1)
        return -jnp.sum(jnp.exp(log_p) * log_p, axis=-1)

    def kl(self, old_logits: jax.Array, new_logits: jax.Array) -> jax.Array:
        """KL(old || new) = sum_a p_old (log p_old - log p_new): [..., A] x 2 -> [...]."""
        log_p_old = jax.nn.log_softmax(old_logits, axis=-1)
        log_p_new = jax.nn.log_softmax(new_logits, axis=-1)
        return jnp.sum(jnp.exp(log_p_old) * (log_p_old - log_p_new), axis=-1)


@dataclasses.dataclass(frozen=True)
class DiagGaussian:
    """A diagonal Gaussian, (mean, log_std) [..., 2A]; samples are unbounded, as RLlib's."""

    action_size: int

    @property
    def param_size(self) -> int:
        return 2 * self.action_size

    def _split(self, params: jax.Array) -> tuple[jax.Array, jax.Array]:
        return params[..., : self.action_size], params[..., self.action_size :]

    def sample(self, key: jax.Array, params: jax.Array) -> jax.Array:
        """[..., 2A] -> [..., A] float32 actions, mean + std * N(0, I)."""
        mean, log_std = self._split(params)
        return mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype)

    def mode(self, params: jax.Array) -> jax.Array:
        """[..., 2A] -> [..., A], the mean."""
        return self._split(params)[0]

    def log_prob(self, params: jax.Array, action: jax.Array) -> jax.Array:
        """log N(a; mean, diag(std^2)): [..., 2A], [..., A] -> [...]."""
        mean, log_std = self._split(params)
        z = (action - mean) * jnp.exp(-log_std)
        return jnp.sum(-0.5 * jnp.square(z) - log_std - 0.5 * _LOG_2PI, axis=-1)

    def entropy(self, params: jax.Array) -> jax.Array:
        """sum_i (log std_i + 0.5 log(2 pi e)): [..., 2A] -> [...]."""
        _, log_std = self._split(params)
        return jnp.sum(log_std + 0.5 * (_LOG_2PI + 1.0), axis=-1)

    def kl(self, old_params: jax.Array, new_params: jax.Array) -> jax.Array:
        """KL(old || new) = sum_i log(s1/s0) + (s0^2 + (m0 - m1)^2) / (2 s1^2) - 1/2."""
        mean0, log_std0 = self._split(old_params)
        mean1, log_std1 = self._split(new_params)
        var_ratio = jnp.exp(2 * (log_std0 - log_std1))
        mean_term = jnp.square((mean0 - mean1) * jnp.exp(-log_std1))
        return jnp.sum(log_std1 - log_std0 + 0.5 * (var_ratio + mean_term) - 0.5, axis=-1)


Distribution = Categorical | DiagGaussian


@dataclasses.dataclass(frozen=True)
class PPONetworks:
    """The static parts of PPO's model; parameters live outside, ``{"policy", "value"}``."""

    policy: PolicyNetwork
    value: ValueNetwork
    dist: Distribution

    def init(self, key: jax.Array, observation_size: int) -> dict:
        """Fresh parameters ``{"policy", "value"}``, each network from its own key."""
        key_policy, key_value = jax.random.split(key)
        obs = jnp.zeros((1, observation_size), jnp.float32)
        return {"policy": self.policy.init(key_policy, obs),
                "value": self.value.init(key_value, obs)}

    def dist_params(self, params: dict, obs: jax.Array) -> jax.Array:
        """[..., obs_size] -> [..., P]."""
        return self.policy.apply(params["policy"], obs)

    def values(self, params: dict, obs: jax.Array) -> jax.Array:
        """[..., obs_size] -> [...]."""
        return self.value.apply(params["value"], obs)


def make_networks(
    action_size: int,
    *,
    discrete: bool,
    hidden_sizes: Sequence[int] = (512, 512),
    init_log_std: float = 0.0,
) -> PPONetworks:
    """The separate policy and value networks of appendix A.2.2 and the matching
    distribution (categorical if ``discrete``, else a diagonal Gaussian).
    """
    hidden = tuple(int(h) for h in hidden_sizes)
    dist = Categorical(action_size) if discrete else DiagGaussian(action_size)
    policy = PolicyNetwork(hidden, action_size, continuous=not discrete,
                           init_log_std=init_log_std)
    return PPONetworks(policy=policy, value=ValueNetwork(hidden), dist=dist)
