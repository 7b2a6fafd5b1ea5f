"""MJX's own harmless float32 overflow warning, silenced for the pushing tests (the
compilation cache is set suite-wide in tests/conftest.py)."""

import pytest


def pytest_collection_modifyitems(items):
    # mjx box_box casts float64 max to float32 (collision_convex.py): not ours, not a bug here
    for item in items:
        item.add_marker(pytest.mark.filterwarnings("ignore:overflow encountered in cast"))
