"""D4RL's waypoint expert for Maze2D as a pure jnp policy, usable inside a jitted rollout.

D4RL's ``WaypointController``: Q-iteration on the grid gives each cell's greedy successor; the
controller steers with ``a = clip(10 (waypoint - pos) - vel, -1, 1)`` and moves on within 0.1.
The successor table is computed in jnp from the goal, so it vmaps over tasks, and visits D4RL's
path; the departures are in docs/chapter2.md.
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
    """[R, C, 2] int32: the greedy next cell towards ``goal_cell`` from every cell (goal and
    walls map to themselves), by Q-iteration on ``wall`` [R, C] (D4RL: 50 sweeps, gamma 0.99).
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
    """One episode's bookkeeping: ``successor`` [R, C, 2], ``goal`` [2], the waypoint's ``cell``
    [2], ``waypoint`` [2] (cell + jitter, or the goal) and the jitter ``key``.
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
        """Plans towards ``goal`` [2] from ``obs`` [4]; first waypoint: the start's successor."""
        goal = jnp.asarray(goal, jnp.float32)
        succ = successor_cells(self._wall(), goal.astype(jnp.int32),
                               iterations=self.q_iterations, discount=self.discount)
        start = self._cell_of(obs[:2])
        cell = succ[start[0], start[1]]
        key, key_wp = jax.random.split(key)
        return WaypointState(successor=succ, goal=goal, cell=cell,
                             waypoint=self._waypoint(cell, goal, key_wp), key=key)

    def act(self, state: WaypointState, obs: jax.Array) -> tuple[jax.Array, WaypointState]:
        """([2] action, state): ``clip(10 (waypoint - pos) - vel, -1, 1)`` for ``obs`` [4] (x, y,
        vx, vy), then the next waypoint if within the threshold.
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
    """[R, C] BFS distance to ``goal``, -1 on walls: a reference for :func:`successor_cells`."""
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
