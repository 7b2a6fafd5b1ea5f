"""Sweep members sharded over every visible device, as the same program that runs on one.

A sweep's state has a leading member axis (seeds x hyperparameters, ``jax.vmap``-ed). Placing
that axis on a one-dimensional ``Mesh`` with a ``NamedSharding`` lets ``jax.jit`` partition the
vmapped program over the devices, each running its own members; nothing else changes. A member
count that does not divide the device count is padded by repeating the last member; the
padding is dropped again before anything is saved or evaluated, so checkpoints hold exactly the
real members and restore on any number of devices.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

MEMBER_AXIS = "members"


def member_mesh(devices: list | None = None) -> Mesh:
    """A 1-D mesh over ``devices`` (default: all visible devices) named ``members``."""
    return Mesh(np.array(devices if devices is not None else jax.devices()), (MEMBER_AXIS,))


def padded_size(count: int, mesh: Mesh) -> int:
    """``count`` rounded up to a multiple of the mesh's device count."""
    size = mesh.devices.size
    return -(-count // size) * size


def shard_members(tree: Any, mesh: Mesh) -> Any:
    """Pads the leading member axis to a multiple of the device count and shards it.

    Padding repeats the last member, so padded members run real (duplicate) work and never
    produce NaNs; :func:`unshard_members` drops them.
    """
    sharding = NamedSharding(mesh, PartitionSpec(MEMBER_AXIS))

    def place(x):
        x = jnp.asarray(x)
        pad = padded_size(x.shape[0], mesh) - x.shape[0]
        if pad:
            x = jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)])
        return jax.device_put(x, sharding)

    return jax.tree.map(place, tree)


def unshard_members(tree: Any, count: int) -> Any:
    """The first ``count`` members (the real ones), gathered off the mesh."""
    return jax.tree.map(lambda x: jax.device_get(x)[:count], tree)
