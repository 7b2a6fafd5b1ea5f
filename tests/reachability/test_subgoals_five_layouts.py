"""benchmarks/subgoals_five_layouts.py's directed-layout helpers, on maps small enough to check
by hand."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from jaxthesis.reachability import gridworld

SCRIPT = Path(__file__).parents[2] / "benchmarks" / "subgoals_five_layouts.py"


@pytest.fixture(scope="module")
def five():
    spec = importlib.util.spec_from_file_location("subgoals_five_layouts", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_rooms_and_the_room_a_one_way_door_is_entered_from(five):
    # two 2-cell rooms joined by a one-way door '>' at (1, 3): (1, 2) enters it moving right,
    # (1, 4) cannot (moving left into '>' is blocked)
    layout = gridworld.parse_layout("tiny", """
        #######
        #S.>..#
        #######
    """)
    left, right = five.room_of(layout, (1, 1)), five.room_of(layout, (1, 5))
    assert left == {(1, 1), (1, 2)} and right == {(1, 4), (1, 5)}
    assert five.entered_from(layout, left, (1, 3))
    assert not five.entered_from(layout, right, (1, 3))


def test_predecessor_shares_of_a_one_way_door(five):
    # the walk from S can never come back from the right room, so no C-step pair that ends at the
    # door starts there: that share is exactly 0; the rest is the left room's but for the pairs
    # that start at the door itself (it may stay put)
    layout = gridworld.parse_layout("tiny", """
        #######
        #S.>..#
        #######
    """)
    shares = five.predecessor_shares(layout, C=2)["1,3"]
    assert shares["not_entered_from"] == [0.0]
    (left,) = shares["entered_from"]
    joint = five.ground_truth(five.ReachabilityConfig(), layout, 2).joint
    door = gridworld.cell_index(layout, (1, 3))
    assert 0.0 < left < 1.0
    assert left == pytest.approx(1.0 - joint[door, door] / joint[:, door].sum(), abs=1e-3)


def test_a_two_way_doorway_is_entered_from_both_rooms(five):
    layout = gridworld.get_layout("four_rooms")
    rooms = [five.room_of(layout, cell) for cell in ((3, 5), (3, 7))]  # beside doorway (3, 6)
    assert rooms[0] != rooms[1]
    assert all(five.entered_from(layout, room, (3, 6)) for room in rooms)
    assert len(rooms[0]) == 25 and len(rooms[1]) == 30  # rows 1-5 x cols 1-5; 1-6 x 7-11
    shares = five.predecessor_shares(layout, C=16)["3,6"]
    assert shares["not_entered_from"] == [] and len(shares["entered_from"]) == 2
    assert np.isclose(sum(shares["entered_from"]), 0.82, atol=0.01)
