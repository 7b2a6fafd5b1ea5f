"""RLlib's PPO (tables A.5-A.7) as one pure, jittable, vmappable trainer.

``make_train(config, env) -> Trainer``; a chunk scans ``iterations_per_chunk`` iterations of
RLlib's synchronous ``training_step``: a rollout of ``num_envs`` x ``unroll_length`` steps
(table A.5: 20 x 200), GAE with truncations bootstrapped from the final observation, advantages
standardised over the batch, ``num_epochs`` passes of shuffled minibatches of Adam on
:mod:`jaxthesis.rl.losses`, and the adaptive KL rule on beta. ``value_clip`` and ``kl_from``
select RLlib's earlier value loss and KL rule (docs/chapter1.md). ``normalize_observations``
(running statistics refreshed after the update, so its ratios start at exactly 1, as Brax's)
and ``reward_scaling`` are for locomotion. The swept hyperparameters are arrays in
:class:`Hyper` and beta lives in :class:`TrainState`, so ``jax.vmap`` over stacked keys and
hypers trains a figure's runs as one program.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct
from jax.sharding import Mesh

from jaxthesis.core.config import ConfigError, param, validate
from jaxthesis.core.sharding import replicate, shard_batch
from jaxthesis.core.trainer import Trainer, scan_steps
from jaxthesis.rl import losses
from jaxthesis.rl.env import is_discrete
from jaxthesis.rl.gae import compute_gae
from jaxthesis.rl.networks import PPONetworks, make_networks
from jaxthesis.rl.normalize import RunningStats, normalize
from jaxthesis.rl.wrappers import METRIC_KEYS, wrap_for_training

# PPOConfig.value_clip and .kl_from: today's RLlib first (jaxthesis.rl.losses)
VALUE_CLIPS = ("squared-error", "around-old")
KL_FROM = ("all-epochs", "last-epoch")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO's settings; defaults are table A.5 and RLlib's PPO defaults where A.5 is silent."""

    num_envs: int = param(20, "parallel envs; train batch = num_envs x unroll_length", low=1)
    unroll_length: int = param(
        200, "steps per env per iteration (RLlib's rollout_fragment_length)", low=1)
    episode_length: int = param(400, "actions per episode before truncation (table A.1)",
                                low=1)
    minibatch_size: int = param(512, "SGD minibatch size (table A.5)", low=1)
    num_epochs: int = param(30, "passes over each train batch (RLlib's num_sgd_iter)", low=1)
    learning_rate: float = param(1e-4, "Adam learning rate (table A.5); swept via Hyper",
                                 low=0, low_inclusive=False)
    gamma: float = param(0.99, "discount factor (table A.5)", low=0, high=1)
    gae_lambda: float = param(0.98, "GAE lambda (table A.5)", low=0, high=1)
    clip_param: float = param(0.3, "surrogate clip eps (RLlib default; table A.6: 0.3-0.35)",
                              low=0, low_inclusive=False)
    kl_coeff: float = param(0.2, "initial KL penalty coefficient beta (table A.6: 0.2, 0.3)",
                            low=0)
    kl_target: float = param(0.01, "KL target of the adaptive beta rule (table A.5)", low=0,
                             low_inclusive=False)
    vf_clip_param: float = param(10.0, "clip on the per-sample squared value error (A.5)",
                                 low=0, low_inclusive=False)
    vf_loss_coeff: float = param(1.0, "weight of the value loss (RLlib default)", low=0)
    value_clip: str = param("squared-error", "what vf_clip_param clips: each squared value "
                            "error (RLlib since 1.11) or the value's move from the rollout's "
                            "(around-old, before)", choices=VALUE_CLIPS)
    kl_from: str = param("all-epochs", "the KL that adapts beta: over every epoch (RLlib since "
                         "late 2021) or the last epoch's (before)", choices=KL_FROM)
    entropy_coeff: float = param(0.0, "weight of the entropy bonus (table A.5)", low=0)
    standardize_advantages: bool = param(True, "standardise advantages per train batch (RLlib)")
    grad_clip: float | None = param(None, "global-norm gradient clip; None: off (RLlib)", low=0,
                                    low_inclusive=False)
    hidden_size: int = param(512, "width of each hidden layer (appendix A.2.2)", low=1)
    hidden_layers: int = param(2, "tanh hidden layers per network (appendix A.2.2)", low=1)
    init_log_std: float = param(0.0, "initial log-std of the Gaussian policy", low=-5, high=2)
    normalize_observations: bool = param(
        False, "feed the networks observations standardised by running statistics (Brax)")
    reward_scaling: float = param(1.0, "factor on the rewards GAE sees (Brax's reward_scaling)",
                                  low=0, low_inclusive=False)
    num_iterations: int = param(250, "PPO iterations (train batches) in a run", low=1)
    iterations_per_chunk: int = param(10, "iterations per jitted chunk (progress, checkpoints)",
                                      low=1)

    @property
    def train_batch_size(self) -> int:
        return self.num_envs * self.unroll_length

    @property
    def num_minibatches(self) -> int:
        """Minibatches per epoch; the last partial one is dropped (as RLlib's multi-GPU path)."""
        return self.train_batch_size // self.minibatch_size

    def check(self) -> None:
        if self.minibatch_size > self.train_batch_size:
            raise ConfigError(f"minibatch_size: {self.minibatch_size} exceeds the train batch "
                              f"num_envs x unroll_length = {self.train_batch_size}")
        if self.num_iterations % self.iterations_per_chunk:
            raise ConfigError(f"num_iterations: {self.num_iterations} must be a multiple of "
                              f"iterations_per_chunk = {self.iterations_per_chunk}")


@struct.dataclass
class Hyper:
    """The hyperparameters a sweep varies, as float32 arrays (scalars per member)."""

    kl_coeff: jax.Array  # beta's initial value
    clip_param: jax.Array  # eps
    learning_rate: jax.Array  # Adam's step size

    @classmethod
    def from_config(cls, config: PPOConfig, **overrides: float) -> Hyper:
        """The config's values, with ``overrides`` (e.g. ``kl_coeff=0.3``) replacing some."""
        values = {f.name: getattr(config, f.name) for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - set(values))
        if unknown:
            raise ConfigError(f"{unknown[0]}: not a swept hyperparameter; expected one of "
                              f"{', '.join(values)}")
        values.update(overrides)
        return cls(**{k: jnp.float32(v) for k, v in values.items()})


@struct.dataclass
class TrainState:
    """Everything that changes during training; all randomness lives in ``key``."""

    params: dict  # {"policy", "value"}
    opt_state: optax.OptState
    kl_coeff: jax.Array  # float32, the current adaptive beta
    hyper: Hyper
    env_state: Any  # the batched env state, [num_envs] leaves
    key: jax.Array
    iteration: jax.Array  # int32, completed PPO iterations
    env_steps: jax.Array  # int32, env steps sampled so far
    obs_stats: RunningStats | None = None  # with normalize_observations: the running stats


@struct.dataclass
class Transition:
    """One rollout step of every env, [B] leaves (stacked to [T, B] by the scan)."""

    obs: jax.Array  # [B, obs_size]
    action: jax.Array  # [B] int32 or [B, A]
    dist_params: jax.Array  # [B, P] pi_old's parameters (RLlib's ACTION_DIST_INPUTS)
    log_prob: jax.Array  # [B] log pi_old(a|s)
    reward: jax.Array  # [B]
    terminated: jax.Array  # [B] 1.0 where the step ended in a terminal state
    truncated: jax.Array  # [B] 1.0 where the step hit the time limit
    final_obs: jax.Array  # [B, obs_size] pre-reset observation after the step
    done: jax.Array  # [B] terminated or truncated
    metrics: dict  # the env's per-step metrics, [B] each


@struct.dataclass
class Batch:
    """A flattened train batch (or minibatch), [N] leaves."""

    obs: jax.Array
    action: jax.Array
    dist_params: jax.Array
    log_prob: jax.Array
    advantage: jax.Array
    value_target: jax.Array
    old_value: jax.Array  # V under the rollout's parameters (RLlib's VF_PREDS)


@struct.dataclass
class _RolloutCarry:
    env_state: Any
    key: jax.Array


@struct.dataclass
class _SGDCarry:
    params: dict
    opt_state: optax.OptState
    key: jax.Array


def shard_envs(state: TrainState, mesh: Mesh) -> TrainState:
    """Data parallelism for one run: its envs split over ``mesh``'s devices, everything else
    (networks, optimiser, key) replicated. ``jax.jit(trainer.chunk)`` on the result runs the
    rollouts of each device's envs there and all-reduces the gradients; the numbers are those
    of the one-device run up to the order of the reductions.

    Raises:
        ValueError: when ``num_envs`` does not divide the device count.
    """
    return replicate(state, mesh).replace(
        env_state=shard_batch(state.env_state, mesh, field="num_envs"))


def make_ppo_networks(config: PPOConfig, env: Any) -> PPONetworks:
    """The policy/value networks and distribution for ``env``'s action space."""
    return make_networks(env.action_size, discrete=is_discrete(env),
                         hidden_sizes=(config.hidden_size,) * config.hidden_layers,
                         init_log_std=config.init_log_std)


def make_policy(networks: PPONetworks) -> Callable[..., jax.Array]:
    """``policy(params, obs, key, *, deterministic=False) -> action`` for evaluation."""

    def policy(params: dict, obs: jax.Array, key: jax.Array, *,
               deterministic: bool = False) -> jax.Array:
        dist_params = networks.dist_params(params, obs)
        if deterministic:
            return networks.dist.mode(dist_params)
        return networks.dist.sample(key, dist_params)

    return policy


def compute_advantages(
    networks: PPONetworks,
    params: dict,
    traj: Transition,
    last_obs: jax.Array,
    *,
    gamma: float | jax.Array,
    lam: float | jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Values, GAE advantages and value targets of a rollout, under the parameters that
    collected it (RLlib's VF_PREDS). A truncated step bootstraps from V(traj.final_obs).

    Args:
        networks, params: the model and its parameters.
        traj: the rollout, [T, B] leaves.
        last_obs: [B, obs_size] the observation after the rollout's last step.
        gamma, lam: as in :func:`jaxthesis.rl.gae.compute_gae`.

    Returns:
        (values, advantages, value_targets), each [T, B].
    """
    values = networks.values(params, traj.obs)  # [T, B]
    truncation_value = networks.values(params, traj.final_obs)  # [T, B]
    bootstrap_value = networks.values(params, last_obs)  # [B]
    advantages, value_targets = compute_gae(
        traj.reward, values, bootstrap_value, traj.terminated, traj.truncated,
        truncation_value, gamma=gamma, lam=lam)
    return values, advantages, value_targets


def _masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of ``x`` where ``mask``; NaN where nothing is selected (no episode ended)."""
    count = jnp.sum(mask)
    return jnp.where(count > 0, jnp.sum(x * mask) / jnp.maximum(count, 1), jnp.nan)


@dataclasses.dataclass(frozen=True)
class _Parts:
    """What every piece of a PPO iteration reads: static, closed over by the trainer."""

    config: PPOConfig
    train_env: Any  # the batched, auto-resetting env (jaxthesis.rl.wrappers)
    networks: PPONetworks
    optimizer: optax.GradientTransformation  # Adam's moment scaling (and the clip)


def rollout(parts: _Parts, params: dict, env_state: Any, key: jax.Array,
            obs_stats: RunningStats | None = None) -> tuple[Any, Transition]:
    """``unroll_length`` steps of every env under the current policy: [T, B] transitions."""
    dist = parts.networks.dist

    def step(carry: _RolloutCarry, _) -> tuple[_RolloutCarry, Transition]:
        key, key_action = jax.random.split(carry.key)
        obs = carry.env_state.obs
        dist_params = parts.networks.dist_params(params, normalize(obs_stats, obs))
        action = dist.sample(key_action, dist_params)
        nxt = parts.train_env.step(carry.env_state, action)
        truncated = nxt.info["truncation"]
        transition = Transition(
            obs=obs, action=action, dist_params=dist_params,
            log_prob=dist.log_prob(dist_params, action), reward=nxt.reward,
            terminated=nxt.done * (1.0 - truncated), truncated=truncated,
            final_obs=nxt.info["final_obs"], done=nxt.done, metrics=nxt.metrics)
        return _RolloutCarry(env_state=nxt, key=key), transition

    carry, traj = jax.lax.scan(step, _RolloutCarry(env_state=env_state, key=key), None,
                               length=parts.config.unroll_length)
    return carry.env_state, traj


def loss_fn(parts: _Parts, params: dict, mb: Batch, kl_coeff: jax.Array,
            clip_param: jax.Array) -> tuple[jax.Array, dict]:
    """The loss of :mod:`jaxthesis.rl.losses` on one minibatch, and its terms."""
    config, networks = parts.config, parts.networks
    dist_params = networks.dist_params(params, mb.obs)
    return losses.ppo_loss(
        log_prob=networks.dist.log_prob(dist_params, mb.action), old_log_prob=mb.log_prob,
        advantages=mb.advantage, kl=networks.dist.kl(mb.dist_params, dist_params),
        entropy=networks.dist.entropy(dist_params), values=networks.values(params, mb.obs),
        value_targets=mb.value_target, kl_coeff=kl_coeff, clip_param=clip_param,
        vf_clip_param=config.vf_clip_param, vf_loss_coeff=config.vf_loss_coeff,
        entropy_coeff=config.entropy_coeff,
        old_values=mb.old_value if config.value_clip == "around-old" else None)


def sgd(parts: _Parts, state: TrainState, batch: Batch,
        key: jax.Array) -> tuple[_SGDCarry, dict]:
    """``num_epochs`` shuffled passes of minibatch Adam; metrics are [E, M]."""
    config, hyper = parts.config, state.hyper
    num_minibatches, minibatch = config.num_minibatches, config.minibatch_size

    def minibatch_step(carry: _SGDCarry, mb: Batch) -> tuple[_SGDCarry, dict]:
        grads, metrics = jax.grad(loss_fn, argnums=1, has_aux=True)(
            parts, carry.params, mb, state.kl_coeff, hyper.clip_param)
        updates, opt_state = parts.optimizer.update(grads, carry.opt_state, carry.params)
        updates = jax.tree.map(lambda u: -hyper.learning_rate * u, updates)
        params = optax.apply_updates(carry.params, updates)
        return carry.replace(params=params, opt_state=opt_state), metrics

    def epoch(carry: _SGDCarry, _) -> tuple[_SGDCarry, dict]:
        key, key_perm = jax.random.split(carry.key)
        order = jax.random.permutation(key_perm, config.train_batch_size)
        order = order[: num_minibatches * minibatch].reshape(num_minibatches, minibatch)
        minibatches = jax.tree.map(lambda x: x[order], batch)  # [M, mb, ...]
        carry, metrics = jax.lax.scan(minibatch_step, carry.replace(key=key), minibatches)
        return carry, metrics

    start = _SGDCarry(params=state.params, opt_state=state.opt_state, key=key)
    return jax.lax.scan(epoch, start, None, length=config.num_epochs)


def train_batch(parts: _Parts, state: TrainState, raw: Transition,
                last_obs: jax.Array) -> tuple[Batch, Transition, jax.Array, jax.Array]:
    """The flat train batch of a rollout, with what the networks and GAE saw: (batch, traj,
    values, value targets). ``raw`` keeps the env's own numbers; ``traj`` has the normalised
    observations and scaled rewards (both no-ops by default)."""
    config = parts.config
    traj = raw
    if config.normalize_observations:
        traj = traj.replace(obs=normalize(state.obs_stats, raw.obs),
                            final_obs=normalize(state.obs_stats, raw.final_obs))
        last_obs = normalize(state.obs_stats, last_obs)
    if config.reward_scaling != 1.0:
        traj = traj.replace(reward=raw.reward * config.reward_scaling)
    values, advantages, value_targets = compute_advantages(
        parts.networks, state.params, traj, last_obs, gamma=config.gamma,
        lam=config.gae_lambda)

    def flat(x: jax.Array) -> jax.Array:  # [T, B, ...] -> [T * B, ...]
        return x.reshape((config.train_batch_size,) + x.shape[2:])

    advantage = flat(advantages)
    if config.standardize_advantages:
        advantage = losses.standardize(advantage)
    batch = Batch(obs=flat(traj.obs), action=flat(traj.action),
                  dist_params=flat(traj.dist_params), log_prob=flat(traj.log_prob),
                  advantage=advantage, value_target=flat(value_targets),
                  old_value=flat(values))
    return batch, traj, values, value_targets


def rollout_metrics(traj: Transition, values: jax.Array, value_targets: jax.Array) -> dict:
    """A rollout's curves: the value fit, the episodes that ended, the env's own terms."""
    residual_var = jnp.var(value_targets - values)
    metrics = {
        "vf_explained_var": 1.0 - residual_var / jnp.maximum(jnp.var(value_targets), 1e-8),
        "episode_return": _masked_mean(traj.metrics["episode_return"], traj.done),
        "episode_length": _masked_mean(traj.metrics["episode_length"], traj.done),
        "episodes": jnp.sum(traj.done),
    }
    env_metrics = {k: v for k, v in traj.metrics.items() if k not in METRIC_KEYS}
    metrics.update({f"env/{name}": jnp.mean(v) for name, v in env_metrics.items()})
    # the extremes over every env step of the iteration (running statistics, outliers)
    metrics.update({f"env_min/{name}": jnp.min(v) for name, v in env_metrics.items()})
    metrics.update({f"env_max/{name}": jnp.max(v) for name, v in env_metrics.items()})
    return metrics


def iteration(parts: _Parts, state: TrainState) -> tuple[TrainState, dict]:
    """One PPO iteration (steps 1-4 of the module docstring)."""
    config = parts.config
    key, key_rollout, key_sgd = jax.random.split(state.key, 3)
    env_state, raw = rollout(parts, state.params, state.env_state, key_rollout,
                             state.obs_stats)
    batch, traj, values, value_targets = train_batch(parts, state, raw, env_state.obs)
    sgd_state, sgd_metrics = sgd(parts, state, batch, key_sgd)
    kl = sgd_metrics["kl"]  # [epochs, minibatches]
    mean_kl = jnp.mean(kl[-1] if config.kl_from == "last-epoch" else kl)
    kl_coeff = losses.update_kl_coeff(state.kl_coeff, mean_kl, config.kl_target)
    env_steps = state.env_steps + config.train_batch_size
    metrics = {
        **{name: jnp.mean(value) for name, value in sgd_metrics.items()},
        "kl_coeff": state.kl_coeff,  # beta in this iteration's loss (RLlib's cur_kl_coeff)
        "next_kl_coeff": kl_coeff,  # after the adaptive rule
        "rule_kl": mean_kl,  # the KL that rule saw (config.kl_from: which epochs)
        "env_steps": env_steps,
        **rollout_metrics(traj, values, value_targets),
    }
    obs_stats = (state.obs_stats.update(raw.obs) if config.normalize_observations
                 else state.obs_stats)
    state = state.replace(params=sgd_state.params, opt_state=sgd_state.opt_state,
                          kl_coeff=kl_coeff, env_state=env_state, key=key,
                          iteration=state.iteration + 1, env_steps=env_steps,
                          obs_stats=obs_stats)
    return state, metrics


def make_train(config: PPOConfig, env: Any) -> Trainer:
    """Builds the PPO trainer for an unbatched ``env`` (wrapped here for training).

    Args:
        config: the validated settings (validated again here).
        env: a pure env with the API of :mod:`jaxthesis.rl.env` (or a Brax env).

    Returns:
        A :class:`Trainer` whose ``init(key, hyper=None, env_params=None)`` takes a PRNG key,
        a :class:`Hyper` (default: the config's values) and the env's task params (passed to
        every env's ``reset(key, params=...)``; None: the env's defaults; they then persist
        in the env state, see :mod:`jaxthesis.rl.wrappers`), and whose ``chunk`` runs
        ``iterations_per_chunk`` iterations, returning metrics with a leading
        [iterations_per_chunk] axis.
    """
    validate(config)
    # Adam's moment scaling; each member's learning rate multiplies it in the update, so the
    # rate can be a swept array (optax.adam = scale_by_adam followed by scaling by -lr).
    transforms = [optax.scale_by_adam(eps=1e-8)]
    if config.grad_clip is not None:
        transforms.insert(0, optax.clip_by_global_norm(config.grad_clip))
    parts = _Parts(config=config, networks=make_ppo_networks(config, env),
                   train_env=wrap_for_training(env, episode_length=config.episode_length,
                                               num_envs=config.num_envs),
                   optimizer=optax.chain(*transforms))
    observation_size = env.observation_size  # once, outside the traced functions

    def init(key: jax.Array, hyper: Hyper | None = None, env_params: Any = None) -> TrainState:
        hyper = Hyper.from_config(config) if hyper is None else hyper
        key_params, key_env, key_train = jax.random.split(key, 3)
        params = parts.networks.init(key_params, observation_size)
        obs_stats = (RunningStats.zeros(observation_size) if config.normalize_observations
                     else None)
        return TrainState(params=params, opt_state=parts.optimizer.init(params),
                          kl_coeff=jnp.asarray(hyper.kl_coeff, jnp.float32), hyper=hyper,
                          env_state=parts.train_env.reset(key_env, env_params),
                          key=key_train, iteration=jnp.int32(0), env_steps=jnp.int32(0),
                          obs_stats=obs_stats)

    return Trainer(init=init,
                   chunk=scan_steps(functools.partial(iteration, parts),
                                    config.iterations_per_chunk),
                   num_chunks=config.num_iterations // config.iterations_per_chunk)
