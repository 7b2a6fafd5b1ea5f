"""The GPU tables committed in ``docs/results/`` are what ``jaxthesis table`` writes from the
committed runs beside them: the README's numbers can be regenerated, and a change to how tables
are written shows here."""

import shutil
from pathlib import Path

import pytest

from jaxthesis.dt.tables import reproduce

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results"


@pytest.mark.parametrize("folder, table, score_reference", [
    ("table_2_1_cheetah_gpu", "2.1", "expert-mean"),
    ("table_2_1_cheetah_gpu", "2.2", "expert-mean"),
    ("table_2_1_cheetah_gpu", "B.4", "expert-mean"),
    ("table_B1_2000_gpu", "B.1", "expert-mean"),
    ("table_B1_2000_gpu", "B.1", "dataset-max"),
])
def test_committed_table_is_rewritten_from_its_runs(folder, table, score_reference, tmp_path):
    copy = tmp_path / folder
    shutil.copytree(RESULTS / folder, copy)
    stem = f"table_{table.replace('.', '_')}" + (
        "_dataset_max" if score_reference == "dataset-max" else "")
    for suffix in (".md", ".csv"):
        (copy / f"{stem}{suffix}").unlink()
    reproduce(table, out=copy, data_dir=str(tmp_path / "no-data"), progress_only=True,
              score_reference=score_reference)
    for suffix in (".md", ".csv"):
        written = (copy / f"{stem}{suffix}").read_text()
        assert written == (RESULTS / folder / f"{stem}{suffix}").read_text(), suffix
