"""Gridworld layouts (section 3.8, figure 3.1) and their exact transitions.

ASCII maps: ``#`` wall, ``.`` free, ``S`` start, ``D`` annotated bottleneck, ``> < ^ v`` one-way
doors (entered only in the arrow's direction; bottlenecks too). The policy is uniform over
left, right, up, down, stay; a blocked move stays put. Four Rooms is Sutton, Precup and Singh's
(1999); the other maps are our drawings of section 3.8's names (docs/chapter3.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np

# (d_row, d_col) of each action, in the order used everywhere: left, right, up, down, stay.
ACTIONS = ((0, -1), (0, 1), (-1, 0), (1, 0), (0, 0))
NUM_ACTIONS = len(ACTIONS)
_ARROWS = {">": (0, 1), "<": (0, -1), "^": (-1, 0), "v": (1, 0)}
_FREE = set(".SD") | set(_ARROWS)

_MAPS = {
    "four_rooms": """
        #############
        #S....#.....#
        #.....#.....#
        #.....D.....#
        #.....#.....#
        #.....#.....#
        ##D####.....#
        #.....###D###
        #.....#.....#
        #.....#.....#
        #.....D.....#
        #.....#.....#
        #############
    """,
    "dumbbell": """
        #################
        #.....#####.....#
        #.....#####.....#
        #S....DDDDD.....#
        #.....#####.....#
        #.....#####.....#
        #################
    """,
    "wide_door": """
        #############
        #S....#.....#
        #.....#.....#
        #.....D.....#
        #.....D.....#
        #.....D.....#
        #.....#.....#
        #.....#.....#
        #############
    """,
    "flask": """
        ###########
        ####...####
        ####...####
        #####D#####
        #####D#####
        ##.......##
        #.........#
        #.........#
        #....S....#
        #.........#
        ###########
    """,
    "nail": """
        ###########
        #S........#
        #.........#
        #.........#
        #####D#####
        #####D#####
        #####D#####
        #####D#####
        #####D#####
        ###########
    """,
    "one_way": """
        #############
        #S....#.....#
        #.....>.....#
        #.....#.....#
        #.....#.....#
        #.....<.....#
        #.....#.....#
        #############
    """,
}

LAYOUT_NAMES = tuple(_MAPS)


class LayoutError(ValueError):
    """An unknown layout, a malformed map, or a start cell that is not free."""


@dataclasses.dataclass(frozen=True)
class Layout:
    """A parsed gridworld map: ``name``, ``rows``, ``start`` (row, col) and the annotated
    ``bottlenecks``, one-way doors included.
    """

    name: str
    rows: tuple[str, ...]
    start: tuple[int, int]
    bottlenecks: tuple[tuple[int, int], ...]

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.rows), len(self.rows[0])

    @property
    def free(self) -> np.ndarray:
        """[H, W] bool: True on free cells."""
        return np.array([[ch in _FREE for ch in row] for row in self.rows])

    @property
    def cells(self) -> np.ndarray:
        """[F, 2] int: the free cells as (row, col), row-major; the order used everywhere."""
        return np.argwhere(self.free)

    @property
    def directed(self) -> bool:
        return any(ch in _ARROWS for row in self.rows for ch in row)

    def with_start(self, start: tuple[int, int]) -> Layout:
        """The same layout started from ``start``; LayoutError if off the map or a wall."""
        r, c = start
        h, w = self.shape
        if not (0 <= r < h and 0 <= c < w) or not self.free[r, c]:
            raise LayoutError(f"start: {tuple(start)} is not a free cell of {self.name} "
                              f"(the map is {h}x{w}; walls are '#')")
        return dataclasses.replace(self, start=(int(r), int(c)))

    def step(self, r: int, c: int, action: int) -> tuple[int, int]:
        """The cell reached from (r, c) by ``action`` (deterministic)."""
        dr, dc = ACTIONS[action]
        nr, nc = r + dr, c + dc
        h, w = self.shape
        if not (0 <= nr < h and 0 <= nc < w):
            return r, c
        target = self.rows[nr][nc]
        if target not in _FREE:
            return r, c
        if target in _ARROWS and _ARROWS[target] != (dr, dc):
            return r, c
        return nr, nc


def parse_layout(name: str, text: str) -> Layout:
    """Parses an ASCII map (see the module docstring); LayoutError if not rectangular, with
    an unknown character, or without exactly one 'S'.
    """
    rows = tuple(line.strip() for line in text.strip().splitlines() if line.strip())
    if not rows or any(len(r) != len(rows[0]) for r in rows):
        raise LayoutError(f"layout {name}: rows must all have the same length")
    bad = sorted({ch for row in rows for ch in row} - _FREE - {"#"})
    if bad:
        raise LayoutError(f"layout {name}: unknown character {bad[0]!r}; use # . S D > < ^ v")
    starts = [(r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch == "S"]
    if len(starts) != 1:
        raise LayoutError(f"layout {name}: needs exactly one start 'S', found {len(starts)}")
    bottlenecks = tuple((r, c) for r, row in enumerate(rows) for c, ch in enumerate(row)
                        if ch == "D" or ch in _ARROWS)
    return Layout(name=name, rows=rows, start=starts[0], bottlenecks=bottlenecks)


def get_layout(name: str) -> Layout:
    """The registered layout ``name``; LayoutError naming the valid ones."""
    if name not in _MAPS:
        raise LayoutError(f"layout: {name!r} is unknown; expected one of {', '.join(_MAPS)}")
    return parse_layout(name, _MAPS[name])


def next_cell_table(layout: Layout) -> np.ndarray:
    """[F, A] int32: the free-cell index reached from each free cell by each action."""
    cells = layout.cells
    index = {tuple(cell): i for i, cell in enumerate(cells)}
    table = np.empty((len(cells), NUM_ACTIONS), np.int32)
    for i, (r, c) in enumerate(cells):
        for a in range(NUM_ACTIONS):
            table[i, a] = index[layout.step(int(r), int(c), a)]
    return table


def transition_matrix(layout: Layout) -> np.ndarray:
    """[F, F] float64: P(S_{t+1} = j | S_t = i) under the uniform policy (eq. 3.2)."""
    table = next_cell_table(layout)
    num = len(table)
    matrix = np.zeros((num, num))
    for i in range(num):
        for j in table[i]:
            matrix[i, j] += 1.0 / NUM_ACTIONS
    return matrix


def cell_index(layout: Layout, cell: tuple[int, int]) -> int:
    """The index of ``cell`` in :attr:`Layout.cells`."""
    matches = np.flatnonzero((layout.cells == np.asarray(cell)).all(axis=1))
    if len(matches) != 1:
        raise LayoutError(f"cell {tuple(cell)} is not a free cell of {layout.name}")
    return int(matches[0])


def shortest_path_lengths(layout: Layout) -> np.ndarray:
    """[F, F] float: the fewest moves from cell i to cell j (inf if unreachable), by BFS."""
    table = next_cell_table(layout)
    num = len(table)
    dist = np.full((num, num), np.inf)
    for source in range(num):
        dist[source, source] = 0
        frontier = [source]
        while frontier:
            nxt = []
            for i in frontier:
                for j in table[i]:
                    if dist[source, j] == np.inf:
                        dist[source, j] = dist[source, i] + 1
                        nxt.append(j)
            frontier = nxt
    return dist
