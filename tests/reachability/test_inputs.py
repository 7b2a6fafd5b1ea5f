import numpy as np
import pytest

from jaxthesis.reachability import gridworld
from jaxthesis.reachability.train import cell_inputs, make_task

# A 3 x 4 map with free cells (1, 1) and (1, 2): rows scale by 2 / (3 - 1), cols by 2 / (4 - 1).
STRIP = gridworld.parse_layout("strip", """
    ####
    #S.#
    ####
""")


def test_coords_are_row_col_scaled_to_minus_one_one_by_hand():
    # (1, 1) -> (2*1/2 - 1, 2*1/3 - 1) = (0, -1/3); (1, 2) -> (0, 1/3).
    np.testing.assert_allclose(cell_inputs(STRIP), [[0, -1 / 3], [0, 1 / 3]], rtol=1e-6)


def test_fourier_features_are_sin_and_cos_of_doubling_frequencies_by_hand():
    features = cell_inputs(STRIP, inputs="fourier", bands=2)
    assert features.shape == (2, 2 + 4 * 2)
    x = np.array([0.0, -1 / 3])  # cell (1, 1)
    # Layout: x, then sin for (band 0: row, col; band 1: row, col), then cos likewise.
    expected = [x[0], x[1],
                np.sin(np.pi * x[0]), np.sin(np.pi * x[1]),
                np.sin(2 * np.pi * x[0]), np.sin(2 * np.pi * x[1]),
                np.cos(np.pi * x[0]), np.cos(np.pi * x[1]),
                np.cos(2 * np.pi * x[0]), np.cos(2 * np.pi * x[1])]
    np.testing.assert_allclose(features[0], expected, atol=1e-6)
    # sin(-pi/3) = -sqrt(3)/2 and cos(-2 pi/3) = -1/2, the two least trivial entries.
    assert features[0, 3] == pytest.approx(-np.sqrt(3) / 2, abs=1e-6)
    assert features[0, 9] == pytest.approx(-0.5, abs=1e-6)


def test_onehot_is_the_identity_and_padding_rows_are_zero():
    np.testing.assert_array_equal(cell_inputs(STRIP, inputs="onehot", num_cells=4),
                                  np.eye(2, 4).tolist() + [[0] * 4] * 2)
    padded = cell_inputs(STRIP, inputs="fourier", bands=1, num_cells=3)
    assert padded.shape == (3, 6) and not padded[2].any()


def test_task_carries_the_chosen_inputs():
    layout = gridworld.get_layout("four_rooms")
    assert make_task(layout).inputs.shape == (104, 2)
    assert make_task(layout, inputs="onehot", num_cells=110).inputs.shape == (110, 110)
    assert make_task(layout, inputs="fourier", bands=4).inputs.shape == (104, 18)


def test_unknown_inputs_are_refused():
    with pytest.raises(ValueError, match="inputs"):
        cell_inputs(STRIP, inputs="pixels")
