"""Training the encoders by conditional binary NCE: ``make_train(config) -> train``.

``train(key, task, hyper)`` is pure: it samples the walks from ``key``, then runs ``steps``
Adam steps on pairs drawn on the fly. The layout (``Task``) and the swept hyperparameters
(``Hyper``: C, the negative distribution, K, tau) are arrays, so ``jax.vmap`` over stacked
keys, tasks and hypers trains a whole sweep -- seeds x C x negatives x K x tau, and layouts
padded to a common size -- as one compiled program.

Because the states are the cells of a small grid, each step embeds every cell once ([F, 2] ->
[F, 64]) and gathers the sampled pairs' rows, rather than running the encoders per pair: the
gradient is the same, and the cost no longer grows with the batch.
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxthesis.core.trainer import SweepMember, Trainer, scan_steps, seed_keys, stack
from jaxthesis.reachability import gridworld
from jaxthesis.reachability.config import ReachabilityConfig
from jaxthesis.reachability.losses import binary_nce_loss, classifier_accuracy
from jaxthesis.reachability.model import ReachabilityEncoders
from jaxthesis.reachability.walks import (
    NEGATIVE_INDEX,
    sample_negatives,
    sample_pairs,
    sample_walks,
)


@struct.dataclass
class Task:
    """A layout as arrays, padded to ``F`` cells when layouts are stacked.

    Attributes:
        table: [F, A] int32 next-cell index per action (padding cells loop on themselves).
        inputs: [F, D] float32, the encoders' input per cell (:func:`cell_inputs`).
        start: int32 scalar, the start cell s_0.
        num_free: int32 scalar, the real (unpadded) number of free cells.
    """

    table: jax.Array
    inputs: jax.Array
    start: jax.Array
    num_free: jax.Array


@struct.dataclass
class Hyper:
    """The swept hyperparameters of one member, as arrays."""

    C: jax.Array  # int32, look-ahead
    negative: jax.Array  # int32, index into NEGATIVE_DISTRIBUTIONS
    K: jax.Array  # float32, negative ratio
    temperature: jax.Array  # float32, tau (the initial value when learned)


@struct.dataclass
class TrainState:
    params: dict
    opt_state: optax.OptState
    step: jax.Array
    key: jax.Array
    walks: jax.Array  # [N, T + 1] int32
    task: Task
    hyper: Hyper


def cell_inputs(layout: gridworld.Layout, *, inputs: str = "coords", bands: int = 4,
                num_cells: int | None = None) -> np.ndarray:
    """[num_cells, D] float32: the encoders' input for each free cell, padding rows zero.

    ``coords``: (row, col) scaled to [-1, 1], x = 2 (row, col) / (H - 1, W - 1) - 1 (D = 2);
    ``fourier``: x and, for each coordinate and l < ``bands``, sin(2^l pi x) and cos(2^l pi x)
    (D = 2 + 4 bands; the highest band's period, 2^(2 - bands), is 1.5 cells on a 13-cell side at
    4 bands); ``onehot``: the identity over the (padded) cell index (D = num_cells).
    """
    cells = layout.cells.astype(np.float32)
    height, width = layout.shape
    free = len(cells)
    num_cells = num_cells or free
    coords = 2 * cells / np.array([height - 1, width - 1], np.float32) - 1
    if inputs == "coords":
        features = coords
    elif inputs == "fourier":
        angles = np.pi * coords[:, None, :] * (2.0 ** np.arange(bands))[None, :, None]
        features = np.concatenate([coords, np.sin(angles).reshape(free, -1),
                                   np.cos(angles).reshape(free, -1)], axis=1)
    elif inputs == "onehot":
        features = np.eye(free, num_cells)
    else:
        raise ValueError(f"inputs: {inputs!r} is unknown; expected coords, fourier or onehot")
    pad = np.zeros((num_cells - free, features.shape[1]))
    return np.concatenate([features, pad]).astype(np.float32)


def make_task(layout: gridworld.Layout, *, num_cells: int | None = None, inputs: str = "coords",
              bands: int = 4) -> Task:
    """The arrays of ``layout``, padded to ``num_cells`` cells if given; ``inputs`` and
    ``bands`` choose the encoders' input (:func:`cell_inputs`)."""
    table = gridworld.next_cell_table(layout)
    free = len(table)
    num_cells = num_cells or free
    table = np.concatenate([table, np.repeat(np.arange(free, num_cells)[:, None],
                                             gridworld.NUM_ACTIONS, 1)]).astype(np.int32)
    features = cell_inputs(layout, inputs=inputs, bands=bands, num_cells=num_cells)
    return Task(table=jnp.asarray(table), inputs=jnp.asarray(features),
                start=jnp.int32(gridworld.cell_index(layout, layout.start)),
                num_free=jnp.int32(free))


def config_task(config: ReachabilityConfig, layout: gridworld.Layout, *,
                num_cells: int | None = None) -> Task:
    """:func:`make_task` with the config's input features."""
    return make_task(layout, num_cells=num_cells, inputs=config.inputs,
                     bands=config.fourier_bands)


@dataclasses.dataclass(frozen=True)
class Member(SweepMember):
    """One sweep member's settings, for labels and analysis."""

    seed: int
    C: int
    negative: str
    K: float
    temperature: float

    @property
    def setting(self) -> str:
        return f"C={self.C},neg={self.negative},K={self.K:g},tau={self.temperature:g}"


def sweep_members(config: ReachabilityConfig) -> list[Member]:
    """The product of the config's sweep axes; the first member is the headline one."""
    return [Member(seed, C, neg, K, tau) for C, neg, K, tau, seed in itertools.product(
        config.C, config.negatives, config.K, config.temperature, config.seeds)]


def stack_members(members: list[Member]) -> tuple[jax.Array, Hyper]:
    """Stacked PRNG keys [M, 2] and ``Hyper`` arrays [M] for ``members``."""
    keys = seed_keys(members)
    return keys, stack([Hyper(C=jnp.int32(m.C), negative=jnp.int32(NEGATIVE_INDEX[m.negative]),
                              K=jnp.float32(m.K), temperature=jnp.float32(m.temperature))
                        for m in members])


def make_encoders(config: ReachabilityConfig) -> ReachabilityEncoders:
    """The config's two encoders (phi, psi)."""
    return ReachabilityEncoders(hidden=config.hidden, layers=config.layers,
                                features=config.features, symmetric=config.symmetric)


def make_train(config: ReachabilityConfig) -> Trainer:
    """Builds the trainer; ``trainer(key, task, hyper) -> (state, metrics)`` is the whole run."""
    model = make_encoders(config)
    optimizer = optax.adam(config.learning_rate)

    def init(key: jax.Array, task: Task, hyper: Hyper) -> TrainState:
        # The walks depend on the seed alone, so members that share a seed share their data.
        key_walks, key_params, key_train = jax.random.split(key, 3)
        walks = sample_walks(key_walks, task.table, task.start, num_walks=config.N,
                             length=config.T)
        params = {
            "encoders": model.init(key_params, task.inputs),
            "log_scale": -jnp.log(hyper.temperature),
        }
        return TrainState(params=params, opt_state=optimizer.init(params), step=jnp.int32(0),
                          key=key_train, walks=walks, task=task, hyper=hyper)

    def loss_fn(params, task, hyper, y, x_pos, x_neg):
        phi, psi = model.apply(params["encoders"], task.inputs)
        scale = jnp.exp(params["log_scale"])
        if not config.learn_temperature:
            scale = jax.lax.stop_gradient(scale)
        f_pos = scale * jnp.sum(phi[y] * psi[x_pos], axis=-1)  # [B]
        f_neg = scale * jnp.einsum("bd,bmd->bm", phi[y], psi[x_neg])  # [B, M]
        loss = binary_nce_loss(f_pos, f_neg, hyper.K)
        return loss, classifier_accuracy(f_pos, f_neg, hyper.K)

    def step(state: TrainState) -> tuple[TrainState, dict]:
        key, key_pos, key_neg = jax.random.split(state.key, 3)
        hyper = state.hyper
        y, x_pos = sample_pairs(key_pos, state.walks, hyper.C, config.batch_size,
                                symmetric=config.symmetric)
        x_neg = sample_negatives(key_neg, state.walks, hyper.C, hyper.negative,
                                 state.task.num_free, (config.batch_size, config.num_negatives),
                                 symmetric=config.symmetric)
        (loss, accuracy), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            state.params, state.task, hyper, y, x_pos, x_neg)
        updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        state = state.replace(params=params, opt_state=opt_state, step=state.step + 1, key=key)
        return state, {"loss": loss, "accuracy": accuracy,
                       "temperature": jnp.exp(-params["log_scale"])}

    return Trainer(init=init, chunk=scan_steps(step, config.steps_per_chunk),
                   num_chunks=config.steps // config.steps_per_chunk)


def embed(config: ReachabilityConfig, params: dict, task: Task) -> tuple[np.ndarray, np.ndarray]:
    """Unit-norm (phi, psi) of the task's real cells, [F, features] each, as numpy."""
    phi, psi = make_encoders(config).apply(params["encoders"], task.inputs)
    free = int(task.num_free)
    return np.asarray(phi[:free], np.float64), np.asarray(psi[:free], np.float64)
