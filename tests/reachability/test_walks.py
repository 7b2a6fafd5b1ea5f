import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.reachability import exact, gridworld, walks
from jaxthesis.reachability.train import make_task

LAYOUT = gridworld.get_layout("one_way")


@pytest.fixture(scope="module")
def many_walks():
    task = make_task(LAYOUT)
    sample = jax.jit(walks.sample_walks, static_argnames=("num_walks", "length"))
    return sample(jax.random.PRNGKey(0), task.table, task.start, num_walks=20_000, length=12)


def _exact(C, T=12):
    transition = gridworld.transition_matrix(LAYOUT)
    rho = np.eye(len(transition))[gridworld.cell_index(LAYOUT, LAYOUT.start)]
    return exact.finite_chain(transition, rho, C, T)


def test_walks_follow_the_transitions(many_walks):
    table = gridworld.next_cell_table(LAYOUT)
    states = np.asarray(many_walks)
    assert states.shape == (20_000, 13)
    assert (states[:, 0] == gridworld.cell_index(LAYOUT, LAYOUT.start)).all()
    legal = np.zeros((len(table), len(table)), bool)
    legal[np.arange(len(table))[:, None], table] = True
    assert legal[states[:, :-1], states[:, 1:]].all()


@pytest.mark.parametrize("C", [1, 3, 8])
def test_pair_sampler_matches_exact_joint(many_walks, C):
    """Monte Carlo: pairs drawn from many walks follow the exact P(X, Y) of eq. (C.4)."""
    sample = jax.jit(walks.sample_pairs, static_argnums=(3,))
    y, x = sample(jax.random.PRNGKey(1), many_walks, jnp.int32(C), 1_000_000)
    num = len(LAYOUT.cells)
    sampled = np.zeros((num, num))
    np.add.at(sampled, (np.asarray(y), np.asarray(x)), 1)
    sampled /= sampled.sum()
    # Every pair actually present in these walks, counted exactly (eq. C.1).
    states = np.asarray(many_walks)
    counted = np.zeros((num, num))
    for k in range(1, C + 1):
        np.add.at(counted, (states[:, :-k].ravel(), states[:, k:].ravel()), 1)
    counted /= counted.sum()
    assert 0.5 * np.abs(sampled - counted).sum() < 0.01  # the sampler: uniform over pairs
    chain = _exact(C)
    assert 0.5 * np.abs(sampled - chain.joint).sum() < 0.02  # and the walks: eq. (C.4)
    assert (sampled[chain.joint == 0] == 0).all()  # never an impossible pair


def test_pair_offsets_are_uniform_over_the_pair_set():
    T, C = 10, 4
    t, k = jax.jit(walks.sample_pair_offsets, static_argnums=(2, 3))(
        jax.random.PRNGKey(2), jnp.int32(C), T, 200_000)
    t, k = np.asarray(t), np.asarray(k)
    assert (k >= 1).all() and (k <= C).all() and (t + k <= T).all()
    counts = np.zeros((T, C + 1))
    np.add.at(counts, (t, k), 1)
    valid = counts[counts > 0]
    assert len(valid) == (T - C + 1) * C + C * (C - 1) // 2  # eq. (C.1)'s denominator
    assert valid.min() / valid.mean() > 0.9 and valid.max() / valid.mean() < 1.1


@pytest.mark.parametrize("kind", exact.NEGATIVE_DISTRIBUTIONS)
def test_negatives_follow_their_distribution(many_walks, kind):
    C = 3
    sample = jax.jit(walks.sample_negatives, static_argnums=(5,))
    cells = sample(jax.random.PRNGKey(3), many_walks, jnp.int32(C),
                   jnp.int32(walks.NEGATIVE_INDEX[kind]), jnp.int32(len(LAYOUT.cells)),
                   (200_000,))
    freq = np.bincount(np.asarray(cells), minlength=len(LAYOUT.cells)) / 200_000
    expected = exact.negative_distribution(_exact(C), kind)
    assert 0.5 * np.abs(freq - expected).sum() < 0.02


def test_symmetric_pairs_cover_both_directions(many_walks):
    sample = jax.jit(walks.sample_pairs, static_argnums=(3,), static_argnames=("symmetric",))
    y, x = sample(jax.random.PRNGKey(4), many_walks, jnp.int32(2), 200_000, symmetric=True)
    num = len(LAYOUT.cells)
    empirical = np.zeros((num, num))
    np.add.at(empirical, (np.asarray(y), np.asarray(x)), 1)
    empirical /= empirical.sum()
    assert 0.5 * np.abs(empirical - exact.symmetrized(_exact(2)).joint).sum() < 0.02
