"""D4RL's waypoint expert for Maze2D as a pure jnp policy, usable inside a jitted rollout.

D4RL's ``WaypointController`` (appendix B.2.3's Maze2D demonstrations): Q-iteration on the grid
(50 sweeps, discount 0.99, five moves: stay, -y, +y, -x, +x, ties in that order) gives each
cell's greedy successor on a shortest path; the controller steers to the current waypoint cell
with ``a = clip(10 (waypoint - pos) - vel, -1, 1)`` and moves on within 0.1 of it, and steers to
the goal itself within 0.1 of the goal. Here the plan is a [R, C, 2] successor table computed
in jnp from the goal (so it vmaps over tasks), and the bookkeeping a small
:class:`WaypointState`; following the table visits exactly D4RL's path. Its two departures
(a dropped velocity test, centred waypoint noise) are in docs/chapter2.md.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxthesis.control.maze2d import MEDIUM_MAZE, wall_mask

# gridcraft's move order in D4RL's q_iteration: noop, up (-y), down (+y), left (-x), right (+x)
MOVES = np.array([[0, 0], [0, -1], [0, 1], [-1, 0], [1, 0]], np.int32)


def successor_cells(wall: np.ndarray, goal_cell: jax.Array, *, iterations: int = 50,
                    discount: float = 0.99) -> jax.Array:
    """Q-iteration on the grid: the greedy next cell towards ``goal_cell`` from every cell.

    Args:
        wall: [R, C] bool wall mask (static).
        goal_cell: [2] int32 (row, col).
        iterations: value-iteration sweeps (D4RL: 50; the medium maze needs ~15).
        discount: gamma (D4RL: 0.99).

    Returns:
        [R, C, 2] int32: the cell that the greedy move leads to (the goal maps to itself,
        walls to themselves).
    """
    n_r, n_c = wall.shape
    rows, cols = np.meshgrid(np.arange(n_r), np.arange(n_c), indexing="ij")
    cells = np.stack([rows, cols], axis=-1)  # [R, C, 2]
    nbr = cells[None] + MOVES[:, None, None, :]  # [A, R, C, 2]
    inside = (nbr[..., 0] >= 0) & (nbr[..., 0] < n_r) & (nbr[..., 1] >= 0) & (nbr[..., 1] < n_c)
    nbr = np.where(inside[..., None], nbr, cells[None])
    blocked = wall[nbr[..., 0], nbr[..., 1]]
    nbr = np.where(blocked[..., None], cells[None], nbr)  # a move into a wall stays put
    nbr_r, nbr_c = jnp.asarray(nbr[..., 0]), jnp.asarray(nbr[..., 1])
    goal_cell = jnp.asarray(goal_cell, jnp.int32)
    reward = ((nbr_r == goal_cell[0]) & (nbr_c == goal_cell[1])).astype(jnp.float32)

    def sweep(_, value):  # value: [R, C]
        q = reward + discount * value[nbr_r, nbr_c]  # [A, R, C]
        return jnp.max(q, axis=0)

    value = jax.lax.fori_loop(0, iterations, sweep, jnp.zeros((n_r, n_c)))
    q = reward + discount * value[nbr_r, nbr_c]
    best = jnp.argmax(q, axis=0)  # [R, C], first maximum: the move order above
    succ = jnp.stack([jnp.take_along_axis(nbr_r, best[None], 0)[0],
                      jnp.take_along_axis(nbr_c, best[None], 0)[0]], axis=-1)
    free = jnp.asarray(~wall)[..., None]
    return jnp.where(free, succ, jnp.asarray(cells)).astype(jnp.int32)


@struct.dataclass
class WaypointState:
    """The controller's bookkeeping for one episode (batch dims lead under vmap).

    Attributes:
        successor: [R, C, 2] int32 greedy successor table for this goal.
        goal: [2] float32 goal cell.
        cell: [2] int32 the current waypoint's cell.
        waypoint: [2] float32 the current waypoint (cell + jitter, or the goal itself).
        key: PRNG key for the next waypoint's jitter.
    """

    successor: jax.Array
    goal: jax.Array
    cell: jax.Array
    waypoint: jax.Array
    key: jax.Array


@dataclasses.dataclass(frozen=True)
class WaypointExpert:
    """D4RL's waypoint controller with its defaults (p_gain 10, d_gain -1, threshold 0.1)."""

    layout: tuple[str, ...] = MEDIUM_MAZE
    p_gain: float = 10.0
    d_gain: float = -1.0
    solve_threshold: float = 0.1
    jitter: float = 0.1
    q_iterations: int = 50
    discount: float = 0.99

    def _wall(self) -> np.ndarray:
        return wall_mask(self.layout)

    def _waypoint(self, cell: jax.Array, goal: jax.Array, key: jax.Array) -> jax.Array:
        noise = jax.random.uniform(key, (2,), minval=-self.jitter, maxval=self.jitter)
        at_goal = jnp.all(cell == goal.astype(jnp.int32))
        return jnp.where(at_goal, goal, cell.astype(jnp.float32) + noise)

    def _cell_of(self, position: jax.Array) -> jax.Array:
        n_r, n_c = self._wall().shape
        cell = jnp.round(position).astype(jnp.int32)  # D4RL's gridify_state
        return jnp.clip(cell, 0, jnp.array([n_r - 1, n_c - 1]))

    def init(self, obs: jax.Array, goal: jax.Array, key: jax.Array) -> WaypointState:
        """Plans towards ``goal`` ([2] cell) from ``obs`` ([4]); the first waypoint is the
        successor of the start's cell (D4RL's first waypoint)."""
        goal = jnp.asarray(goal, jnp.float32)
        succ = successor_cells(self._wall(), goal.astype(jnp.int32),
                               iterations=self.q_iterations, discount=self.discount)
        start = self._cell_of(obs[:2])
        cell = succ[start[0], start[1]]
        key, key_wp = jax.random.split(key)
        return WaypointState(successor=succ, goal=goal, cell=cell,
                             waypoint=self._waypoint(cell, goal, key_wp), key=key)

    def act(self, state: WaypointState, obs: jax.Array) -> tuple[jax.Array, WaypointState]:
        """One control: ``a = clip(10 (waypoint - pos) - vel, -1, 1)``, then advance the
        waypoint if it is within the threshold.

        Args:
            state: the controller state from :meth:`init` or the previous call.
            obs: [4] (x, y, vx, vy).

        Returns:
            ([2] action in [-1, 1], the updated state).
        """
        pos, vel = obs[:2], obs[2:4]
        solved = jnp.linalg.norm(pos - state.goal) < self.solve_threshold
        target = jnp.where(solved, state.goal, state.waypoint)
        action = jnp.clip(self.p_gain * (target - pos) + self.d_gain * vel, -1.0, 1.0)
        reached = ~solved & (jnp.linalg.norm(pos - target) < self.solve_threshold)
        key, key_wp = jax.random.split(state.key)
        next_cell = state.successor[state.cell[0], state.cell[1]]
        advanced = state.replace(cell=next_cell, waypoint=self._waypoint(next_cell, state.goal,
                                                                         key_wp))
        new_state = jax.tree.map(lambda a, b: jnp.where(reached, a, b), advanced, state)
        return action, new_state.replace(key=key)


def shortest_path_lengths(layout: tuple[str, ...], goal: tuple[int, int]) -> np.ndarray:
    """[R, C] grid distance (moves) to ``goal`` by breadth-first search; -1 on walls.

    A plain reference for :func:`successor_cells` (tests) and for choosing far starts.
    """
    wall = wall_mask(layout)
    dist = np.full(wall.shape, -1, np.int64)
    dist[goal] = 0
    frontier = [goal]
    while frontier:
        nxt = []
        for r, c in frontier:
            for dr, dc in MOVES[1:]:
                rr, cc = r + dr, c + dc
                if 0 <= rr < wall.shape[0] and 0 <= cc < wall.shape[1] and not wall[rr, cc] \
                        and dist[rr, cc] < 0:
                    dist[rr, cc] = dist[r, c] + 1
                    nxt.append((rr, cc))
        frontier = nxt
    return dist
