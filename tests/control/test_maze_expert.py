"""D4RL's waypoint expert: the Q-iteration plan against breadth-first search, the PD law on
hand-made states, and closed-loop episodes in MJX reaching their goals from random starts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxthesis.control import maze2d
from jaxthesis.control.maze_expert import (
    WaypointExpert,
    WaypointState,
    shortest_path_lengths,
    successor_cells,
)
from jaxthesis.datasets.maze2d import rollout_expert

WALL = maze2d.wall_mask(maze2d.MEDIUM_MAZE)
FREE = maze2d.free_cells()


def test_q_iteration_successors_follow_shortest_paths():
    succ = np.asarray(jax.jit(jax.vmap(lambda g: successor_cells(WALL, g)))(jnp.asarray(FREE)))
    assert succ.shape == (26, 8, 8, 2)
    for goal, table in zip(FREE, succ):
        dist = shortest_path_lengths(maze2d.MEDIUM_MAZE, tuple(goal))
        for cell in FREE:
            nxt = table[cell[0], cell[1]]
            if tuple(cell) == tuple(goal):
                assert tuple(nxt) == tuple(goal)  # stay at the goal
            else:
                assert abs(nxt - cell).sum() == 1  # one move to a neighbour...
                assert dist[nxt[0], nxt[1]] == dist[cell[0], cell[1]] - 1  # ...one step closer


def test_pd_law_and_waypoint_advance_on_hand_made_states():
    expert = WaypointExpert()
    goal = jnp.array([1.0, 6.0])
    succ = successor_cells(WALL, goal.astype(jnp.int32))
    state = WaypointState(successor=succ, goal=goal, cell=jnp.array([2, 5], jnp.int32),
                          waypoint=jnp.array([2.0, 5.0]), key=jax.random.PRNGKey(0))
    # far from the waypoint: 10 (0.3, -0.02) - (0.2, 0) = (2.8, -0.2), clipped to (1, -0.2)
    action, nxt = expert.act(state, jnp.array([1.7, 5.02, 0.2, 0.0]))
    np.testing.assert_allclose(action, [1.0, -0.2], atol=1e-6)
    np.testing.assert_array_equal(nxt.cell, [2, 5])  # not within 0.1: same waypoint
    # within 0.1: a = 10 (0.05, 0) - (0.2, 0) = (0.3, 0), then advance to (2, 5)'s successor
    action, nxt = expert.act(state, jnp.array([1.95, 5.0, 0.2, 0.0]))
    np.testing.assert_allclose(action, [0.3, 0.0], atol=1e-6)
    np.testing.assert_array_equal(nxt.cell, succ[2, 5])
    assert float(jnp.max(jnp.abs(nxt.waypoint - nxt.cell))) <= expert.jitter
    # within 0.1 of the goal: steer to the goal itself
    action, _ = expert.act(state, jnp.array([1.02, 5.96, 0.0, 0.0]))
    np.testing.assert_allclose(action, [-0.2, 0.4], atol=1e-5)


@pytest.fixture(scope="module")
def expert_episodes():
    goals = FREE[list(maze2d.TEST_TASKS) + [0, 3, 21]].astype(np.float32)  # 5 test + 3 train
    return goals, rollout_expert(goals, jax.random.PRNGKey(7))


def test_expert_reaches_every_goal_from_random_starts(expert_episodes):
    goals, ep = expert_episodes
    starts = np.round(ep.observations[:, 0, :2]).astype(int)
    grid_dist = [shortest_path_lengths(maze2d.MEDIUM_MAZE, tuple(g.astype(int)))[tuple(s)]
                 for g, s in zip(goals, starts)]
    assert np.mean(grid_dist) >= 3 and max(grid_dist) >= 6  # the starts are not trivial
    final_dist = np.linalg.norm(ep.final_observations[:, :2] - goals, axis=-1)
    assert np.all(final_dist < 0.1), final_dist  # settled on the goal at the end
    first_hit = np.argmax(ep.rewards > 0, axis=1)
    assert np.all(ep.rewards.max(axis=1) == 1.0)
    # having arrived it stays: every step after the first reward is rewarded
    stays = [ep.rewards[i, first_hit[i]:].min() for i in range(len(goals))]
    assert np.all(np.array(stays) == 1.0)
    assert np.all(ep.timeouts[:, -1]) and not ep.terminals.any()
