"""Without Meta-World the project still imports, and using a Meta-World suite says how to
install it (this module runs with or without Meta-World)."""

import sys

import pytest

from jaxthesis.datasets import registry
from jaxthesis.metaworld import tasks


def test_without_metaworld(monkeypatch):
    monkeypatch.setitem(sys.modules, "metaworld", None)  # `import metaworld` now fails
    assert {"ml1-reach", "ml1-push", "ml1-pick-place", "ml10"} <= set(registry.SUITE_NAMES)
    assert len(tasks.split("ml10")[1]) == 50  # splits need no Meta-World
    with pytest.raises(ImportError, match=r"pip install 'jaxthesis\[metaworld\]'"):
        tasks.import_metaworld()
