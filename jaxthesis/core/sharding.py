"""Sweep members sharded over every visible device, as the same program that runs on one;
and data parallelism: one large batch split over the devices.

Members (the leading vmapped axis) go on a 1-D ``members`` mesh, padded by repeating the last
one; checkpoints hold only the real members. A batch goes on a 1-D ``batch`` mesh and must
divide the device count (padding would change the loss). Across processes each holds the same
host values and :func:`put` hands each device its own piece.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

MEMBER_AXIS = "members"
BATCH_AXIS = "batch"


def member_mesh(devices: list | None = None) -> Mesh:
    """A 1-D mesh over ``devices`` (default: all visible devices) named ``members``."""
    return Mesh(np.array(devices if devices is not None else jax.devices()), (MEMBER_AXIS,))


def batch_mesh(devices: list | None = None) -> Mesh:
    """A 1-D mesh over ``devices`` (default: all visible devices) named ``batch``."""
    return Mesh(np.array(devices if devices is not None else jax.devices()), (BATCH_AXIS,))


def member_sharding(mesh: Mesh) -> NamedSharding:
    """The leading (member) axis split over ``mesh``; as ``out_shardings`` it keeps
    replicated leaves from changing layout after the first chunk (a second compile).
    """
    return NamedSharding(mesh, PartitionSpec(MEMBER_AXIS))


def put(x: Any, sharding: NamedSharding) -> jax.Array:
    """``x`` laid out by ``sharding``, from each process's identical copy."""
    if jax.process_count() == 1:
        return jax.device_put(x, sharding)
    host = np.asarray(x)
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])


def gather(x: jax.Array) -> np.ndarray:
    """The whole of ``x`` on the host, also when its pieces live in other processes."""
    if getattr(x, "is_fully_addressable", True):
        return jax.device_get(x)
    if x.size == 0:  # no piece to gather (mjx.Data's empty leaves)
        return np.zeros(x.shape, x.dtype)
    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def shard_batch(tree: Any, mesh: Mesh, *, field: str = "batch") -> Any:
    """Splits the leading axis of every leaf of ``tree`` over ``mesh``'s devices;
    ValueError naming ``field`` when one does not divide the device count.
    """
    size = mesh.devices.size
    sharding = NamedSharding(mesh, PartitionSpec(mesh.axis_names[0]))

    def place(x):
        x = jnp.asarray(x)
        if x.ndim == 0 or x.shape[0] % size:
            raise ValueError(f"{field}: a batch of {x.shape[:1] or 'scalar'} does not split "
                             f"over {size} devices; use a multiple of {size}")
        return put(x, sharding)

    return jax.tree.map(place, tree)


def replicate(tree: Any, mesh: Mesh) -> Any:
    """Every leaf of ``tree`` copied whole to each of ``mesh``'s devices."""
    sharding = NamedSharding(mesh, PartitionSpec())
    return jax.tree.map(lambda x: put(x, sharding), tree)


def padded_size(count: int, mesh: Mesh) -> int:
    """``count`` rounded up to a multiple of the mesh's device count."""
    size = mesh.devices.size
    return -(-count // size) * size


def shard_members(tree: Any, mesh: Mesh) -> Any:
    """Pads the leading member axis to a multiple of the device count and shards it.

    Padding repeats the last member, so it never produces NaNs. Leaves may be host data or arrays
    already on devices (a restored checkpoint).
    """
    sharding = member_sharding(mesh)

    def place(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return _pad_members(x, padded_size(x.shape[0], mesh) - x.shape[0], sharding)
        x = jnp.asarray(x)
        pad = padded_size(x.shape[0], mesh) - x.shape[0]
        if pad:
            x = jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)])
        return put(x, sharding)

    return jax.tree.map(place, tree)


def unshard_members(tree: Any, count: int) -> Any:
    """The first ``count`` members (the real ones), gathered off the mesh."""
    return jax.tree.map(lambda x: gather(x)[:count], tree)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _pad_members(x: jax.Array, pad: int, sharding: NamedSharding) -> jax.Array:
    x = jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]) if pad else x
    return jax.lax.with_sharding_constraint(x, sharding)


def real_members(tree: Any, count: int, mesh: Mesh) -> Any:
    """The real members of a sharded sweep, left on ``mesh``: what a checkpoint holds.

    Split over the members where ``count`` divides the device count (each process saves its own),
    else whole on every device (an uneven split is no layout); either restores anywhere.
    """
    spec = PartitionSpec(MEMBER_AXIS) if count % mesh.devices.size == 0 else PartitionSpec()
    return _first(tree, count, NamedSharding(mesh, spec))


@functools.partial(jax.jit, static_argnums=(1, 2))
def _first(tree: Any, count: int, sharding: NamedSharding) -> Any:
    return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x[:count], sharding), tree)
