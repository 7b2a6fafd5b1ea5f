import numpy as np
import pytest

from jaxthesis.reachability import analysis, exact, gridworld, metrics


def _random_sim(num=9, seed=0):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(num, 4)), rng.normal(size=(num, 4))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    return a @ b.T


def test_reference_distance_is_symmetric_and_follows_eq_3_15():
    sim = _random_sim()
    for r in range(len(sim)):
        d = analysis.reference_distance(sim, r)
        np.testing.assert_array_equal(d, d.T)
        assert (np.diag(d) == 0).all()
    d = analysis.reference_distance(sim, 0)
    u, v = 3, 5
    start, end = (u, v) if sim[0, u] >= sim[0, v] else (v, u)
    assert d[u, v] == pytest.approx(1 - sim[start, end])


def test_reference_distance_equals_eq_3_15_3_16_written_as_a_loop():
    rng = np.random.default_rng(1)
    phi, psi = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    phi /= np.linalg.norm(phi, axis=1, keepdims=True)
    psi /= np.linalg.norm(psi, axis=1, keepdims=True)

    def s(a, b):  # eq. (3.11) on unit vectors
        return float(a @ b)

    sim = phi @ psi.T  # sim[y, x] = s(phi(y), psi(x))
    for r in range(7):
        d = analysis.reference_distance(sim, r)
        for u in range(7):
            for v in range(7):
                if u == v:
                    continue
                if s(phi[r], psi[u]) >= s(phi[r], psi[v]):  # u is closer to r: eq. (3.15)
                    expected = 1 - s(phi[u], psi[v])
                else:  # eq. (3.16)
                    expected = 1 - s(phi[v], psi[u])
                assert d[u, v] == pytest.approx(expected)


def test_ties_keep_it_symmetric():
    sim = np.array([[1.0, 0.2, 0.2], [0.3, 1.0, 0.9], [0.1, 0.4, 1.0]])  # r = 0 ties 1 and 2
    d = analysis.reference_distance(sim, 0)
    np.testing.assert_array_equal(d, d.T)
    assert d[1, 2] == pytest.approx(1 - 0.9)  # the lower index starts the pair


def test_dbscan_marks_the_sparse_point_between_two_blobs():
    # two tight clusters on a line and one point half way between them
    points = np.concatenate([np.linspace(0, 0.1, 8), [0.5], np.linspace(0.9, 1.0, 8)])
    distance = np.abs(points[:, None] - points[None, :])
    labels, subgoals = analysis.find_subgoals(distance, min_samples=4, mads=2.0)
    assert list(subgoals) == [8]
    assert len(set(labels[labels >= 0])) == 2


def test_subgoal_scores_with_tolerance():
    annotated = np.array([[3, 6], [10, 6]])
    predicted = np.array([[3, 7], [1, 1]])  # one within a cell of (3, 6), one wrong
    s = metrics.subgoal_scores(predicted, annotated)
    assert s["precision"] == 0.5 and s["recall"] == 0.5 and s["f1"] == pytest.approx(0.5)
    assert metrics.subgoal_scores(predicted, annotated, tolerance=0)["f1"] == 0.0
    exact = metrics.subgoal_scores(np.array([[3, 6], [1, 1]]), annotated, tolerance=0)
    assert exact["precision"] == 0.5 and exact["recall"] == 0.5
    assert metrics.subgoal_scores(np.zeros((0, 2)), annotated)["f1"] == 0.0


def test_asymmetry_sign_agreement_on_a_toy():
    target = np.log(np.array([[0.5, 0.4, 0.1], [0.01, 0.5, 0.49], [0.2, 0.3, 0.5]]))
    learned = target.copy()
    learned[0, 2], learned[2, 0] = 1.0, -1.0  # flip one clearly asymmetric pair
    agree, pairs = metrics.asymmetry_sign_agreement(learned, target, threshold=0.5)
    # clear pairs: (0,1) gap log(.4/.01), (0,2) gap log(.1/.2) = -0.69, (1,2) log(.49/.3)=0.49 no
    assert pairs == 2 and agree == 0.5


def test_spearman_and_planning_with_the_exact_similarity():
    layout = gridworld.get_layout("four_rooms")
    transition = gridworld.transition_matrix(layout)
    reach = exact.c_step_reachability(transition, 1)
    learned = np.where(reach > 0, np.log(np.maximum(reach, 1e-12)) + 5, -5.0)
    target = np.log(np.maximum(reach, 1e-300))
    assert metrics.spearman(learned, target, reach > 0) == pytest.approx(1.0)
    # one-step reachability as the similarity: edges are exactly the legal moves
    sim = np.where(reach > 0, 0.9, -0.5)
    shortest = gridworld.shortest_path_lengths(layout)
    start = gridworld.cell_index(layout, (1, 1))
    goals = np.array([gridworld.cell_index(layout, cell) for cell in ((11, 11), (1, 11))])
    score = metrics.planning_scores(sim, sim, shortest, start, goals, C=1)
    assert score["success"] == 1.0 and score["length_ratio"] == 1.0
    # at C = 1 no goal is one move from the start, so jumping straight there never succeeds
    assert score["direct_success"] == 0.0
    far = max(shortest[start, g] for g in goals)
    assert metrics.planning_scores(sim, sim, shortest, start, goals, C=int(far))[
        "direct_success"] == 1.0
    # a planner that believes every pair is one step apart jumps through walls: it fails
    score = metrics.planning_scores(np.full_like(sim, 0.9), np.ones_like(sim), shortest, start,
                                    goals, C=1)
    assert score["success"] == 0.0


def test_betweenness_baseline_finds_four_rooms_doorway_region():
    layout = gridworld.get_layout("four_rooms")
    found = metrics.betweenness_subgoals(layout, 4)
    assert metrics.subgoal_scores(found, np.array(layout.bottlenecks))["precision"] == 1.0


def _open_grid_neighbourhood(C):
    """Cells within C moves of the centre of an open grid, the centre aside, by BFS."""
    side = 2 * C + 3
    layout = gridworld.parse_layout("open", "\n".join(
        ["#" * side] + ["#" + "." * (side - 2) + "#" for _ in range(side - 2)] + ["#" * side]
    ).replace(".", "S", 1))
    centre = gridworld.cell_index(layout, (side // 2, side // 2))
    return int((gridworld.shortest_path_lengths(layout)[centre] <= C).sum()) - 1


def test_default_dbscan_rule_is_the_open_c_step_neighbourhood_capped_at_12():
    assert [_open_grid_neighbourhood(C) for C in (1, 2, 3)] == [4, 12, 24]  # 2C(C+1)
    assert analysis.dbscan_rule(1) == (4, 2.0)  # the move neighbourhood: the earlier rule
    assert analysis.dbscan_rule(2) == (12, 1.5)
    assert analysis.dbscan_rule(16) == analysis.dbscan_rule(64) == (12, 1.5)
    assert analysis.dbscan_rule(64, min_samples=6) == (6, 2.0)
    assert analysis.dbscan_rule(64, mads=3.0) == (12, 3.0)
    assert analysis.dbscan_rule(64, num_cells=9) == (9, 2.0)


def test_dbscan_margins_on_five_points_by_hand():
    # points on a line; min_samples 3, mads 0.5. Each point's 3rd nearest distance (itself
    # counted): 0.2, 0.1, 0.15, 0.25, 0.6, median 0.2, MAD 0.05, so eps = 0.2 + 0.5 * 1.4826 *
    # 0.05. Within eps: 0 -> {0, .1, .2}, .1 -> {0, .1, .2}, .2 -> {0, .1, .2, .35}: core;
    # .35 -> {.2, .35} and .8 -> {.8}: not. .35 is 0.15 from the core .2 (a border point), .8 is
    # 0.6 from it (noise, the only subgoal).
    points = np.array([0.0, 0.1, 0.2, 0.35, 0.8])
    distance = np.abs(points[:, None] - points[None, :])
    eps, core, reach = analysis.dbscan_margins(distance, min_samples=3, mads=0.5)
    assert eps == pytest.approx(0.2 + 0.5 * 1.4826 * 0.05)
    assert core.tolist() == [True, True, True, False, False]
    np.testing.assert_allclose(reach, np.array([0.1, 0.1, 0.1, 0.15, 0.6]) / eps)
    _, subgoals = analysis.find_subgoals(distance, min_samples=3, mads=0.5)
    assert subgoals.tolist() == np.flatnonzero(~core & (reach > 1)).tolist() == [4]


def test_dbscan_margins_agree_with_dbscan_on_random_distances():
    for seed in range(5):
        distance = analysis.reference_distance(_random_sim(num=30, seed=seed), 0)
        for min_samples in (3, 6):
            _, core, reach = analysis.dbscan_margins(distance, min_samples=min_samples, mads=1.0)
            _, subgoals = analysis.find_subgoals(distance, min_samples=min_samples, mads=1.0)
            assert subgoals.tolist() == np.flatnonzero(~core & (reach > 1)).tolist()
