import numpy as np
import pytest

from jaxthesis.reachability import gridworld
from jaxthesis.reachability.gridworld import LayoutError


def test_four_rooms_is_the_standard_map():
    layout = gridworld.get_layout("four_rooms")
    assert layout.shape == (13, 13)
    assert len(layout.cells) == 104  # Sutton, Precup & Singh's 104 states
    assert layout.bottlenecks == ((3, 6), (6, 2), (7, 9), (10, 6))
    free = layout.free
    assert not free[0].any() and not free[-1].any() and not free[:, 0].any()
    # each doorway joins two rooms: its two wall neighbours are walls
    assert not free[2, 6] and not free[4, 6] and not free[6, 1] and not free[6, 3]


@pytest.mark.parametrize("name", gridworld.LAYOUT_NAMES)
def test_transitions_are_stochastic_and_connected(name):
    layout = gridworld.get_layout(name)
    matrix = gridworld.transition_matrix(layout)
    np.testing.assert_allclose(matrix.sum(1), 1.0)
    assert np.isfinite(gridworld.shortest_path_lengths(layout)).all()  # strongly connected
    symmetric = np.allclose(matrix, matrix.T)
    assert symmetric != layout.directed  # undirected maps are reversible, one_way is not


def test_moves_bumps_and_one_way_doors():
    layout = gridworld.get_layout("one_way")
    assert layout.step(1, 1, 0) == (1, 1)  # left into the wall: stay
    assert layout.step(1, 1, 2) == (1, 1)  # up into the wall: stay
    assert layout.step(1, 1, 1) == (1, 2)
    assert layout.step(1, 1, 4) == (1, 1)  # stay
    assert layout.rows[2][6] == ">"
    assert layout.step(2, 5, 1) == (2, 6)  # through the '>' door moving right
    assert layout.step(2, 7, 0) == (2, 7)  # but not back into it moving left
    assert layout.step(2, 6, 0) == (2, 5)  # it can be left in any direction
    assert layout.step(5, 7, 0) == (5, 6)  # the '<' door lets the walk back


def test_bad_layouts_and_starts_are_refused():
    with pytest.raises(LayoutError, match="expected one of four_rooms"):
        gridworld.get_layout("five_rooms")
    layout = gridworld.get_layout("four_rooms")
    with pytest.raises(LayoutError, match=r"start: \(0, 0\) is not a free cell"):
        layout.with_start((0, 0))
    with pytest.raises(LayoutError, match="start"):
        layout.with_start((40, 1))
    with pytest.raises(LayoutError, match="same length"):
        gridworld.parse_layout("bad", "####\n#S#\n####")
    with pytest.raises(LayoutError, match="unknown character"):
        gridworld.parse_layout("bad", "###\n#S?\n###")
