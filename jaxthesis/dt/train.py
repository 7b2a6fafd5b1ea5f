"""Algorithm 1: training a (prompted) decision transformer on every training task at once.

Each step samples ``per_task`` K-step segments from every training task and takes one AdamW
step on eq. 2.4's masked action loss (table B.9). The learning rate is a per-member array, so
members of different methods share one program.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxthesis.core.config import param, validate
from jaxthesis.core.trainer import Trainer
from jaxthesis.dt.data import Episodes, sample_prompts, sample_segments
from jaxthesis.dt.losses import action_loss, error_count, squared_error_sum
from jaxthesis.dt.model import DecisionTransformer, ModelConfig, PromptInputs, PromptSwitch
from jaxthesis.dt.model import init_params as init_model_params

# cuBLAS's gemms, not Triton's, which pad token rows (benchmarks/HISTORY.md).
CHUNK_COMPILER_OPTIONS = {"xla_gpu_enable_triton_gemm": False}


@dataclasses.dataclass(frozen=True)
class TrainSettings:
    """Static settings of the training loop (defaults: table B.9, B.11).

    Attributes:
        steps_per_chunk: gradient steps per jitted chunk (iterations per eval x 10).
        num_chunks: chunks in a whole run.
        per_task: segments per training task per step (16).
        weight_decay: AdamW's decoupled weight decay.
        warmup_steps: linear learning-rate warmup.
        grad_clip: global gradient-norm clip.
        prompt_episodes, prompt_steps: J and H of the trajectory prompt.
        prompt_crop: ``last`` or ``random`` (:func:`jaxthesis.dt.data.sample_prompts`).
        microbatches: the step's segments are split into this many equal pieces whose
            gradients are summed one after another (gradient accumulation): the same loss and
            gradient as the whole batch (dropout aside: each piece draws its own masks), with
            about 1/microbatches of the activation memory.
        batch_sharding: data parallelism: a ``NamedSharding`` that splits each step's segments
            over the devices (:mod:`jaxthesis.core.sharding`); None keeps the batch whole.
    """

    steps_per_chunk: int = param(dataclasses.MISSING, "gradient steps per jitted chunk", low=1)
    num_chunks: int = param(dataclasses.MISSING, "chunks in a whole run", low=1)
    per_task: int = param(16, "segments per training task per step", low=1)
    weight_decay: float = param(1e-4, "AdamW's decoupled weight decay", low=0)
    warmup_steps: int = param(10_000, "linear learning-rate warmup steps", low=0)
    grad_clip: float = param(0.25, "global gradient-norm clip", low=0, low_inclusive=False)
    prompt_episodes: int = param(1, "J of the trajectory prompt", low=1)
    prompt_steps: int = param(2, "H of the trajectory prompt", low=1)
    prompt_crop: str = param("last", "which H steps of a prompt episode",
                             choices=("last", "random"))
    microbatches: int = param(1, "sequential pieces of each step's batch", low=1)
    batch_sharding: Any = None

    def __post_init__(self):
        validate(self)


@struct.dataclass
class TrainData:
    """The training tasks' data on the device: episodes [n_train, N, T, ...], task [n_train, d],
    prompts [n_train, N_prompt, T, ...].
    """

    episodes: Episodes
    task: jax.Array
    prompts: Episodes


@struct.dataclass
class Hyper:
    """Per-member settings that vary within one program: the peak ``learning_rate`` and the
    method's ``switch``.
    """

    learning_rate: jax.Array
    switch: PromptSwitch


@struct.dataclass
class TrainState:
    """One member's training state; step i's batch and dropout come from ``fold_in(key, i)``."""

    params: Any
    opt_state: Any
    step: jax.Array
    key: jax.Array
    hypers: Hyper


def optimizer(settings: TrainSettings) -> optax.GradientTransformation:
    """Clip, Adam and decoupled weight decay; the (per-member) learning rate comes after."""
    return optax.chain(optax.clip_by_global_norm(settings.grad_clip),
                       optax.scale_by_adam(b1=0.9, b2=0.999, eps=1e-8),
                       optax.add_decayed_weights(settings.weight_decay))


def learning_rate(hypers: Hyper, step: jax.Array, warmup: int) -> jax.Array:
    """Linear warmup to the member's peak: ``lr * min((step + 1) / warmup, 1)``."""
    return hypers.learning_rate * jnp.minimum((step + 1.0) / max(warmup, 1), 1.0)


def make_batch(config: ModelConfig, settings: TrainSettings, data: TrainData,
               key: jax.Array):
    """(segments, prompt inputs) of one step: ``per_task`` segments from every task,
    the prompt grouped by task.
    """
    key_segments, key_prompts = jax.random.split(key)
    segments, task = sample_segments(data.episodes, key_segments, settings.per_task,
                                     config.context)
    trajectory = None
    if config.trajectory_steps:
        trajectory = sample_prompts(data.prompts, key_prompts, task,
                                    episodes=settings.prompt_episodes,
                                    steps=settings.prompt_steps, crop=settings.prompt_crop)
    return segments, PromptInputs(task=data.task, trajectory=trajectory, group=task,
                                  per_group=settings.per_task)  # task-major: read in place


def make_loss(config: ModelConfig, reduce: Callable = action_loss) -> Callable:
    """``loss(params, segments, prompt, switch, dropout_key) -> scalar``: eq. (2.4) by default;
    ``reduce(predicted, target, mask)`` replaces the mean (e.g. by the sum of a microbatch)."""
    model = DecisionTransformer(config)

    def loss(params, segments, prompt, switch, dropout_key):
        predicted = model.apply({"params": params}, segments, prompt, switch,
                                deterministic=config.dropout == 0.0,
                                rngs={"dropout": dropout_key})
        return reduce(predicted, segments.actions, segments.mask)

    return loss


def make_loss_and_grad(config: ModelConfig, settings: TrainSettings) -> Callable:
    """``(params, segments, prompt, switch, dropout_key) -> (loss, grads)`` of eq.
    (2.4), in ``settings.microbatches`` sequential pieces.
    """
    pieces = settings.microbatches

    def constrain(segments, prompt):  # data parallelism: the sums become all-reduces
        if settings.batch_sharding is None:
            return segments, prompt
        per_sequence = (segments, prompt.trajectory, prompt.group)  # the task rows stay whole
        segments, trajectory, group = jax.lax.with_sharding_constraint(
            per_sequence, settings.batch_sharding)
        return segments, prompt.replace(trajectory=trajectory, group=group)

    if pieces == 1:
        mean = jax.value_and_grad(make_loss(config))
        return lambda params, segments, prompt, *rest: mean(
            params, *constrain(segments, prompt), *rest)
    error_sum = jax.value_and_grad(make_loss(config, squared_error_sum))

    def split(tree):  # [B, ...] -> [pieces, B / pieces, ...]
        return jax.tree.map(lambda x: x.reshape(pieces, x.shape[0] // pieces, *x.shape[1:]),
                            tree)

    def loss_and_grad(params, segments, prompt, switch, dropout_key):
        count = jnp.maximum(error_count(segments.mask, config.act_dim), 1.0)
        group = jnp.arange(segments.mask.shape[0]) if prompt.group is None else prompt.group

        def piece(total, xs):  # every piece reads all the task rows through its groups
            seg, trajectory, piece_group, key = xs
            pr = prompt.replace(trajectory=trajectory, group=piece_group, per_group=0)
            value, grads = error_sum(params, *constrain(seg, pr), switch, key)
            return jax.tree.map(jnp.add, total, (value, grads)), None

        zero = (jnp.float32(0), jax.tree.map(jnp.zeros_like, params))
        keys = jax.random.split(dropout_key, pieces)
        xs = (split(segments), split(prompt.trajectory), split(group), keys)
        (value, grads), _ = jax.lax.scan(piece, zero, xs)
        return value / count, jax.tree.map(lambda g: g / count, grads)

    return loss_and_grad


def make_chunk(config: ModelConfig, settings: TrainSettings) -> Callable:
    """``chunk(state, data) -> (state, metrics)``: ``steps_per_chunk`` scanned steps;
    ``loss`` and ``learning_rate`` with a leading [steps] axis.
    """
    loss_and_grad = make_loss_and_grad(config, settings)
    tx = optimizer(settings)

    def step(state: TrainState, data: TrainData) -> tuple[TrainState, dict]:
        key_batch, key_dropout = jax.random.split(jax.random.fold_in(state.key, state.step))
        segments, prompt = make_batch(config, settings, data, key_batch)
        loss, grads = loss_and_grad(state.params, segments, prompt, state.hypers.switch,
                                    key_dropout)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        lr = learning_rate(state.hypers, state.step, settings.warmup_steps)
        params = jax.tree.map(lambda p, u: p - lr * u, state.params, updates)
        state = state.replace(params=params, opt_state=opt_state, step=state.step + 1)
        return state, {"loss": loss, "learning_rate": lr}

    def chunk(state: TrainState, data: TrainData) -> tuple[TrainState, dict]:
        return jax.lax.scan(lambda s, _: step(s, data), state, None,
                            length=settings.steps_per_chunk)

    return chunk


def make_init(config: ModelConfig, settings: TrainSettings) -> Callable:
    """``init(key, hypers) -> TrainState``: fresh parameters from ``key``."""
    tx = optimizer(settings)

    def init(key: jax.Array, hypers: Hyper) -> TrainState:
        key_params, key_train = jax.random.split(key)
        params = init_model_params(config, key_params)
        return TrainState(params=params, opt_state=tx.init(params), step=jnp.int32(0),
                          key=key_train, hypers=hypers)

    return init


def make_train(config: ModelConfig, settings: TrainSettings, data: TrainData) -> Trainer:
    """The :class:`~jaxthesis.core.trainer.Trainer` of one member on ``data`` (the study
    jits :func:`make_chunk` instead, with the data as an argument).
    """
    chunk = make_chunk(config, settings)
    return Trainer(init=make_init(config, settings), chunk=lambda state: chunk(state, data),
                   num_chunks=settings.num_chunks)
