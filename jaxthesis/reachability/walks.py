"""Random walks and the pair samplers of conditional binary NCE (sections 3.3.2, 3.4.1, 3.8).

Walks are sampled once, by a jitted scan vmapped over walks; training pairs are drawn from them
on the fly, so no T x T matrix is ever built. A positive pair (y, x) is drawn uniformly from all
ordered pairs (S_t, S_j) with t < j <= min(t + C, T), the pair set of eq. (C.1): a chain of T
steps has (T - C + 1) C "body" pairs whose y has all C partners, plus C (C - 1) / 2 "tail" pairs
near its end. C is a traced integer, so one compiled sampler serves every C of a sweep.

Negatives x^- come from P_n(X): P_X or P_Y (the x or the y of an independent uniform pair, i.e.
the empirical marginals of eq. C.2) or U (uniform over the free cells).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxthesis.reachability.exact import NEGATIVE_DISTRIBUTIONS
from jaxthesis.reachability.gridworld import NUM_ACTIONS

NEGATIVE_INDEX = {name: i for i, name in enumerate(NEGATIVE_DISTRIBUTIONS)}


def sample_walks(
    key: jax.Array, table: jax.Array, start: jax.Array, *, num_walks: int, length: int
) -> jax.Array:
    """Uniform-policy walks from a fixed start (section 3.8).

    Args:
        key: PRNG key.
        table: [F, A] int32, the next free-cell index for each cell and action.
        start: int32 scalar, the start cell index s_0.
        num_walks: N.
        length: T, the number of steps; each walk holds T + 1 states.

    Returns:
        [N, T + 1] int32 cell indices, starting with s_0.
    """
    actions = jax.random.randint(key, (length, num_walks), 0, NUM_ACTIONS)
    first = jnp.full((num_walks,), start, jnp.int32)

    def step(cells, action):
        nxt = table[cells, action]
        return nxt, nxt

    _, rest = jax.lax.scan(step, first, actions)
    return jnp.concatenate([first[None], rest], axis=0).T


def sample_pair_offsets(
    key: jax.Array, C: jax.Array, T: int, num: int
) -> tuple[jax.Array, jax.Array]:
    """Draws ``num`` (t, k) uniformly over the pairs (S_t, S_{t+k}), 1 <= k <= C, t + k <= T.

    Returns:
        t: [num] int32 in [0, T - 1]; k: [num] int32 in [1, C].
    """
    key_part, key_t, key_k, key_row, key_k_tail = jax.random.split(key, 5)
    C = jnp.asarray(C, jnp.int32)
    body = (T - C + 1).astype(jnp.float32) * C.astype(jnp.float32)
    tail = C.astype(jnp.float32) * (C - 1).astype(jnp.float32) / 2
    in_body = jax.random.uniform(key_part, (num,)) * (body + tail) < body
    # Body: t uniform in [0, T - C], k uniform in [1, C].
    t_body = jax.random.randint(key_t, (num,), 0, T - C + 1)
    k_body = jax.random.randint(key_k, (num,), 1, C + 1)
    # Tail: row q = T - 1 - t in [0, C - 2] holds q + 1 pairs; invert its triangular CDF,
    # the smallest q with (q + 1)(q + 2) > v for v = u C (C - 1).
    v = jax.random.uniform(key_row, (num,)) * tail * 2
    q = jnp.floor((jnp.sqrt(1 + 4 * v) - 3) / 2).astype(jnp.int32) + 1
    q = jnp.clip(q, 0, jnp.maximum(C - 2, 0))
    k_tail = jax.random.randint(key_k_tail, (num,), 1, q + 2)
    t = jnp.where(in_body, t_body, T - 1 - q)
    k = jnp.where(in_body, k_body, k_tail)
    return t, k


def sample_pairs(
    key: jax.Array, walks: jax.Array, C: jax.Array, num: int, *, symmetric: bool = False
) -> tuple[jax.Array, jax.Array]:
    """Positive pairs (y, x) ~ P(X, Y) from ``walks`` (eq. C.1).

    Args:
        key: PRNG key.
        walks: [N, T + 1] int32 cell indices.
        C: the look-ahead (traced int).
        num: how many pairs.
        symmetric: the undirected variant of section 3.4.2: each pair is reversed with
            probability 1/2, so X ranges over the C states on either side of Y.

    Returns:
        y, x: [num] int32 cell indices.
    """
    key_walk, key_offset, key_flip = jax.random.split(key, 3)
    num_walks, T = walks.shape[0], walks.shape[1] - 1
    walk = jax.random.randint(key_walk, (num,), 0, num_walks)
    t, k = sample_pair_offsets(key_offset, C, T, num)
    y, x = walks[walk, t], walks[walk, t + k]
    if symmetric:
        flip = jax.random.bernoulli(key_flip, 0.5, (num,))
        y, x = jnp.where(flip, x, y), jnp.where(flip, y, x)
    return y, x


def sample_negatives(
    key: jax.Array,
    walks: jax.Array,
    C: jax.Array,
    negative: jax.Array,
    num_free: jax.Array,
    shape: tuple[int, ...],
    *,
    symmetric: bool = False,
) -> jax.Array:
    """Negatives x^- ~ P_n(X), of the kind ``negative`` (traced index into
    ``NEGATIVE_DISTRIBUTIONS``: 0 = P_X, 1 = P_Y, 2 = U over the ``num_free`` free cells).

    Returns:
        [*shape] int32 cell indices.
    """
    key_pair, key_uniform = jax.random.split(key)
    size = 1
    for dim in shape:
        size *= dim
    y, x = sample_pairs(key_pair, walks, C, size, symmetric=symmetric)
    uniform = jax.random.randint(key_uniform, (size,), 0, num_free)
    cells = jnp.select([negative == 0, negative == 1], [x, y], uniform)
    return cells.reshape(shape)
