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


CORRIDOR = gridworld.parse_layout("corridor", """
    #####
    #S..#
    #####
""")


def test_blocking_a_cell_turns_moves_into_it_into_stays():
    transition = gridworld.transition_matrix(CORRIDOR)
    # Blocking the middle cell: each end keeps only its stays, 5/5.
    np.testing.assert_allclose(exact.blocked(transition, 1), np.eye(2))
    # Blocking the left end: the middle cell now stays with 4/5, moves right with 1/5.
    np.testing.assert_allclose(exact.blocked(transition, 0), [[0.8, 0.2], [0.2, 0.8]])


def test_crossing_drop_is_the_reachability_through_the_cell_by_hand():
    transition = gridworld.transition_matrix(CORRIDOR)
    drop = exact.crossing_drop(transition, 2)
    # C = 2: R = (P + P^2) / 2. Only the middle cell joins the ends: R[a, c] = P[a, b] P[b, c] / 2
    # = (1/5)(1/5)/2 = 1/50 each way, lost when b is a wall; over F - 1 = 2 starts: 1/50.
    # Blocking an end only adds stays, so no pair of the others loses reachability.
    np.testing.assert_allclose(drop, [0.0, 1 / 50, 0.0], atol=1e-12)


def test_crossing_drop_matches_a_removal_by_hand_on_four_rooms_door():
    layout = gridworld.get_layout("four_rooms")
    transition = gridworld.transition_matrix(layout)
    door = gridworld.cell_index(layout, (3, 6))
    keep = np.arange(len(transition)) != door
    # The reference: rebuild the blocked map's own transition matrix from its ASCII map.
    rows = [list(r) for r in layout.rows]
    rows[3][6] = "#"
    walled = gridworld.parse_layout("walled", "\n".join("".join(r) for r in rows))
    lost = (exact.c_step_reachability(transition, 8)[np.ix_(keep, keep)]
            - exact.c_step_reachability(gridworld.transition_matrix(walled), 8))
    expected = np.clip(lost, 0, None).sum() / (len(transition) - 1)
    assert exact.crossing_drop(transition, 8)[door] == pytest.approx(expected)
