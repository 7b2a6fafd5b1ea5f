import itertools

import numpy as np
import pytest

from jaxthesis.reachability import exact, gridworld

TINY = gridworld.parse_layout("tiny", """
    #####
    #S..#
    #.#>#
    #####
""")


def _enumerated_pairs(layout, C, T):
    """Expected pair counts by enumerating every action sequence of a T-step walk."""
    table = gridworld.next_cell_table(layout)
    start = gridworld.cell_index(layout, layout.start)
    num = len(table)
    joint = np.zeros((num, num))
    for actions in itertools.product(range(gridworld.NUM_ACTIONS), repeat=T):
        walk = [start]
        for a in actions:
            walk.append(table[walk[-1], a])
        for t in range(T):
            for j in range(t + 1, min(t + C, T) + 1):
                joint[walk[t], walk[j]] += 1
    return joint / joint.sum()


@pytest.mark.parametrize("C, T", [(1, 4), (2, 5), (4, 5)])
def test_finite_chain_equals_enumeration(C, T):
    transition = gridworld.transition_matrix(TINY)
    rho = np.eye(len(transition))[gridworld.cell_index(TINY, TINY.start)]
    chain = exact.finite_chain(transition, rho, C, T)
    np.testing.assert_allclose(chain.joint, _enumerated_pairs(TINY, C, T), atol=1e-12)
    np.testing.assert_allclose(chain.p_x, chain.joint.sum(0))
    np.testing.assert_allclose(chain.p_y, chain.joint.sum(1))
    visited = chain.p_y > 0
    np.testing.assert_allclose(chain.conditional[visited].sum(1), 1.0)


def test_c_step_reachability_is_the_mean_of_matrix_powers():
    transition = gridworld.transition_matrix(TINY)
    expected = sum(np.linalg.matrix_power(transition, t) for t in range(1, 4)) / 3
    np.testing.assert_allclose(exact.c_step_reachability(transition, 3), expected)


def test_finite_chain_tends_to_eq_3_5_when_c_much_smaller_than_t():
    layout = gridworld.get_layout("one_way")
    transition = gridworld.transition_matrix(layout)
    rho = np.eye(len(transition))[0]
    chain = exact.finite_chain(transition, rho, 4, 20_000)
    np.testing.assert_allclose(chain.conditional, exact.c_step_reachability(transition, 4),
                               atol=2e-3)


def test_targets_and_symmetrized_chain():
    transition = gridworld.transition_matrix(TINY)
    rho = np.eye(len(transition))[0]
    chain = exact.finite_chain(transition, rho, 2, 30)
    score = exact.optimal_score(chain, chain.p_x, 2.0)
    i, j = 0, 1
    assert score[i, j] == pytest.approx(np.log(chain.conditional[i, j] / (2 * chain.p_x[j])))
    sym = exact.symmetrized(chain)
    np.testing.assert_allclose(sym.joint, sym.joint.T)
    np.testing.assert_allclose(sym.joint.sum(), 1.0)
    uniform = exact.negative_distribution(chain, "uniform")
    np.testing.assert_allclose(uniform, 1 / len(uniform))
    with pytest.raises(ValueError, match="C: 30"):
        exact.finite_chain(transition, rho, 30, 30)
