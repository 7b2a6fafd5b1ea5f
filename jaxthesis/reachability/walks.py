"""Random walks and the pair samplers of conditional binary NCE (sections 3.3.2, 3.4.1, 3.8).

Pairs are drawn from the walks on the fly (no T x T matrix): a positive (y, x) is uniform over
(S_t, S_j), t < j <= min(t + C, T), eq. (C.1). C is traced, so one sampler serves a sweep.
Negatives come from P_X, P_Y (eq. C.2's marginals) or U over the free cells.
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
    """[N, T + 1] int32 uniform-policy walks of ``length`` T from cell ``start`` (section 3.8);
    ``table`` [F, A] is the next free cell per cell and action.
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
    """``num`` (t in [0, T - 1], k in [1, C]) uniform over the pairs (S_t, S_{t+k}), t + k <= T."""
    key_part, key_t, key_k, key_row, key_k_tail = jax.random.split(key, 5)
    C = jnp.asarray(C, jnp.int32)
    body = (T - C + 1).astype(jnp.float32) * C.astype(jnp.float32)
    tail = C.astype(jnp.float32) * (C - 1).astype(jnp.float32) / 2
    in_body = jax.random.uniform(key_part, (num,)) * (body + tail) < body
    # Body: t uniform in [0, T - C], k uniform in [1, C].
    t_body = jax.random.randint(key_t, (num,), 0, T - C + 1)
    k_body = jax.random.randint(key_k, (num,), 1, C + 1)
    # Tail: row q = T - 1 - t holds q + 1 pairs; invert its triangular CDF.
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
    """Positive pairs (y, x), [num] int32 each, ~ P(X, Y) from ``walks`` [N, T + 1] (eq. C.1).

    ``symmetric``: section 3.4.2's undirected variant, each pair reversed with probability 1/2.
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
    """[*shape] negatives x^- ~ P_n(X); ``negative`` indexes ``NEGATIVE_DISTRIBUTIONS``."""
    key_pair, key_uniform = jax.random.split(key)
    size = 1
    for dim in shape:
        size *= dim
    y, x = sample_pairs(key_pair, walks, C, size, symmetric=symmetric)
    uniform = jax.random.randint(key_uniform, (size,), 0, num_free)
    cells = jnp.select([negative == 0, negative == 1], [x, y], uniform)
    return cells.reshape(shape)
