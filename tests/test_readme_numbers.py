"""The README's "results at a glance" are the committed runs' numbers.

Every number in a results row's two middle columns (ours, the dissertation's) is rebuilt here
from the committed runs and table files under ``docs/results/`` and from the dissertation's
tables in :mod:`jaxthesis.dt.paper_numbers`, at the precision the chapter docs quote, so a README
number that differs from its source, or a source that changes under the README, fails. The
README's shape is checked too: at most 250 lines, no table cell over 200 characters, one status
word per row and a link to the row's chapter doc whose anchor exists.
"""

from __future__ import annotations

import csv
import json
import re
from functools import cache
from pathlib import Path

import pytest

from jaxthesis.dt.paper_numbers import paper_table

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results"
LAYOUTS = ("four_rooms", "dumbbell", "wide_door", "flask", "nail")

# A number, but not the digits of a name (ML1, P_X) nor the hyphen of a range (0.6-0.8).
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:,\d{3})*(?:\.\d+)?")
STATUSES = {"reproduced", "partly", "differs", "not run"}
FIVE = ("Task-Learned-DT", "Task-DT", "Trajectory-DT", "Pure-Learned-DT", "DT")
SET_UP = (
    "python3 -m venv .venv && .venv/bin/pip install -e . && "
    ".venv/bin/jaxthesis reachability --out runs/four_rooms",
    'python3 -m venv .venv && .venv/bin/pip install -e ".[all]" && .venv/bin/python -m pytest',
)


def numbers(text: str) -> list[str]:
    """The numbers in ``text`` as written, in order: ``"1.6 ± 0.8 / 0.3"`` -> 1.6, 0.8, 0.3."""
    return NUMBER.findall(text)


# --- the sources ------------------------------------------------------------------------


@cache
def _metrics(run: str) -> dict:
    return json.loads((RESULTS / run / "metrics.json").read_text())


@cache
def _csv(folder: str, name: str) -> dict[str, dict[str, str]]:
    """A table file written by ``jaxthesis table``: {row: {column: cell}}."""
    with open(RESULTS / folder / name, newline="") as f:
        return {row["Problem"]: row for row in csv.DictReader(f)}


def _fixed(x: float, digits: int) -> str:
    return f"{x:.{digits}f}"


def _pm(run: str, reward: str, field: str, digits: int) -> list[str]:
    """An aggregate's mean and std over seeds (or configurations)."""
    a = _metrics(run)["aggregate"][reward][field]
    return [_fixed(a["mean"], digits), _fixed(a["std"], digits)]


def _mean(run: str, reward: str, field: str, digits: int) -> list[str]:
    return _pm(run, reward, field, digits)[:1]


def _members(run: str, reward: str) -> list[dict]:
    m = _metrics(run)
    return [m["members"][k] for k in m["member_order"] if k.split(",")[0] == reward]


def _range(values: list[float], digits: int) -> list[str]:
    return [_fixed(min(values), digits), _fixed(max(values), digits)]


def _cells(folder: str, name: str, row: str, columns, *, means_only: bool = False) -> list[str]:
    table = _csv(folder, name)[row]
    out = []
    for column in columns:
        cell = numbers(table[column])
        out += cell[:1] if means_only else cell
    return out


def _paper(table: str, cells, *, means_only: bool = True) -> list[str]:
    values = paper_table(table)
    out = []
    for cell in cells:
        found = numbers(values[cell])
        out += found[:1] if means_only else found
    return out


def _reach(T: int, member: str, field: str, digits: int, *, std: bool = True) -> list[str]:
    a = _metrics(f"reachability_T/T{T}")["aggregate"][member][field]
    return [_fixed(a["mean"], digits)] + ([_fixed(a["std"], digits)] if std else [])


def _five_layouts(C: int, negatives: str, field: str) -> list[str]:
    """Issue 52's table: the seeds' mean of ``field`` on each layout, in the README's order."""
    scores = json.loads((RESULTS / "subgoals_five_layouts" / "scores.json").read_text())
    results = scores["results"]["embeddings"]
    return [_fixed(sum(v) / len(v), 2) for layout in LAYOUTS
            for v in [results[f"{layout},C={C},{negatives}"][field]]]


def _reach_negatives(T: int, C: int, field: str, digits: int) -> list[str]:
    return [x for neg in ("px", "py", "uniform")
            for x in _reach(T, f"C={C},neg={neg},K=1,tau=1", field, digits, std=False)]


def _alpha_span(run: str, reward: str) -> list[str]:
    """Figure 1.4's row: how many successful episodes, and the histogram bins they fill."""
    h = _metrics(run)["histograms"][reward]
    counts, edges = h["alpha_success_counts"], h["alpha_edges"]
    filled = [i for i, c in enumerate(counts) if c]
    return [str(sum(counts)), _fixed(edges[filled[0]], 1), _fixed(edges[filled[-1] + 1], 1)]


def _light_box_agents(run: str) -> list[str]:
    physics = _members(run, "physics")
    return [str(sum(m["heavy_boxes"] == 0 for m in physics)), str(len(physics))]


F, M, A, C21 = "friction_gpu", "mass_gpu", "mass_ablations_gpu", "table_2_1_cheetah_gpu"
FIXED, ROBOT = "physics-fixed-bound", "robot-energy"
ML1_ANT = ("ml1-reach", "ml1-push", "ml1-pick-place", "ant-direction")

# row label -> (ours, the dissertation's): each a function giving the cell's numbers in order.
ROWS = {
    "Figure 1.3": (
        lambda: _pm(F, "basic", "episode_cost", 0) + _pm(F, "physics", "episode_cost", 0),
        lambda: []),
    "Figure 1.3, ablations": (
        lambda: _pm(F, FIXED, "episode_cost", 0) + _mean(F, FIXED, "success_rate", 2)
        + _pm(F, ROBOT, "episode_cost", 0) + _mean(F, ROBOT, "success_rate", 2),
        lambda: []),
    "Figure 1.4": (lambda: _alpha_span(F, "physics"), lambda: []),
    "Figure 1.5": (
        lambda: _pm(M, "basic", "episode_cost", 0) + _pm(M, "physics", "episode_cost", 0),
        lambda: ["40"]),  # "a successful episode physical cost of around 40"
    "Figure 1.5, ablations": (
        lambda: _pm(A, FIXED, "episode_cost", 0) + _mean(A, FIXED, "heavy_boxes", 1)
        + _mean(A, FIXED, "success_rate", 2) + _pm(A, ROBOT, "episode_cost", 0)
        + _mean(A, ROBOT, "heavy_boxes", 1) + _mean(A, ROBOT, "success_rate", 2),
        lambda: []),
    "Figure 1.6": (
        lambda: _pm(F, "basic", "alpha_success_mean", 2)
        + _pm(F, "physics", "alpha_success_mean", 2),
        lambda: ["0.5"]),  # basic agents' alpha "around 0.5"
    "Figure 1.7": (
        lambda: _pm(M, "basic", "heavy_boxes", 1) + _pm(M, "physics", "heavy_boxes", 1)
        + _light_box_agents(M),
        lambda: ["10"]),  # "favors pushing the light box in all 10 configurations"
    "Figure A.1": (
        lambda: _range([m["episode_cost"] for m in _members(F, "basic")], 0)
        + _range([m["episode_cost"] for m in _members(F, "physics")], 0),
        lambda: []),
    "Figure A.2": (
        lambda: _range([m["episode_cost"] for m in _members(M, "physics")
                        if m["heavy_boxes"] == 0], 0),
        lambda: ["40"]),
    "Table 2.1, Cheetah-Velocity": (
        lambda: _cells(C21, "table_2_1.csv", "cheetah-velocity", FIVE),
        lambda: _cells(C21, "table_2_1.csv", "cheetah-velocity",
                       [f"{m} (dissertation)" for m in FIVE])),
    # "not run" while the committed table's cells are empty: a filled cell fails this row
    "Table 2.1, ML1 and Ant": (
        lambda: [x for row in ML1_ANT
                 for x in _cells(C21, "table_2_1.csv", row, ["Task-Learned-DT"])],
        lambda: [x for row in ML1_ANT for x in _cells(
            C21, "table_2_1.csv", row, ["Task-Learned-DT (dissertation)"], means_only=True)]),
    "Table 2.2, Cheetah-Velocity": (
        lambda: _cells(C21, "table_2_2.csv", "cheetah-velocity", [
            "max(Task-DT, Task-Learned-DT) - Trajectory-DT", "Task-Learned-DT - Task-DT"]),
        lambda: _cells(C21, "table_2_2.csv", "cheetah-velocity", [
            "max(Task-DT, Task-Learned-DT) - Trajectory-DT (dissertation)",
            "Task-Learned-DT - Task-DT (dissertation)"])),
    "Table 2.3": (
        lambda: [],
        lambda: _paper("2.3", [("ml1-pick-place", n) for n in ("0", "3", "15", "30")])),
    "Table 2.4": (
        lambda: [],
        lambda: _paper("2.4", [("ml10", m) for m in FIVE[:3]])),
    "Figure 2.2": (lambda: [], lambda: []),
    "Table B.1": (
        lambda: _cells("table_B1_2000_gpu", "table_B_1.csv", "maze2d", FIVE),
        lambda: _cells("table_B1_2000_gpu", "table_B_1.csv", "maze2d",
                       [f"{m} (dissertation)" for m in FIVE])),
    "Table B.2": (
        lambda: [],
        lambda: _paper("B.2", [("medium", m) for m in FIVE[:3]])),
    "Table B.3": (
        lambda: [],
        lambda: _paper("B.3", [(row, "Task-Learned-DT delayed") for row in (
            "ml1-pick-place", "ant-direction", "cheetah-velocity")])),
    "Table B.4, Cheetah-Velocity": (
        lambda: _cells(C21, "table_B_4.csv", "cheetah-velocity", FIVE),
        lambda: _cells(C21, "table_B_4.csv", "cheetah-velocity",
                       [f"{m} (dissertation)" for m in FIVE])),
    "Table B.4, ML1 and Ant": (
        lambda: [x for row in ML1_ANT
                 for x in _cells(C21, "table_B_4.csv", row, ["Task-Learned-DT"])],
        lambda: [x for row in ML1_ANT for x in _cells(
            C21, "table_B_4.csv", row, ["Task-Learned-DT (dissertation)"], means_only=True)]),
    "Figure B.1": (lambda: [], lambda: []),
    "Figure 3.1": (lambda: [], lambda: []),
    "Figure 3.2": (lambda: _reach(153600, "C=16,neg=px,K=1,tau=1", "spearman", 3), lambda: []),
    "Figure 3.3": (lambda: _five_layouts(64, "px", "f1"), lambda: []),
    "Figure 3.4": (
        lambda: _reach(153600, "C=1,neg=px,K=1,tau=1", "spearman", 3)
        + _reach(153600, "C=16,neg=px,K=1,tau=1", "spearman", 3),
        lambda: []),
    "Figure 3.5": (
        lambda: _reach_negatives(150, 16, "subgoals.f1", 2)
        + _reach_negatives(153600, 16, "subgoals.f1", 2),
        lambda: []),
    "Figure 3.6": (
        lambda: _reach_negatives(150, 1, "spearman", 3)
        + _reach_negatives(153600, 1, "spearman", 3),
        lambda: []),
}


# --- the README -------------------------------------------------------------------------


def _table_rows(lines: list[str]) -> list[list[str]]:
    return [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in lines if line.startswith("|")]


def results_rows(text: str) -> dict[str, list[str]]:
    """The results-at-a-glance table's rows, {first cell: cells}, below its header."""
    lines = text.splitlines()
    start = lines.index("## Results at a glance")
    header = next(i for i in range(start, len(lines)) if lines[i].startswith("| dissertation |"))
    end = next(i for i in range(header, len(lines)) if not lines[i].startswith("|"))
    rows = _table_rows(lines[header + 2:end])
    assert all(len(r) == 6 for r in rows), [r[0] for r in rows if len(r) != 6]
    labels = [r[0] for r in rows]
    assert len(set(labels)) == len(labels), "a results row appears twice"
    return {r[0]: r for r in rows}


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def chapter_of(label: str) -> int:
    """Table 2.1 -> 2; Figure A.1 -> 1 (appendix A goes with chapter 1, B with 2, C with 3)."""
    number = label.split()[1]
    return int(number[0]) if number[0].isdigit() else "ABC".index(number[0]) + 1


@pytest.fixture(scope="module")
def readme() -> str:
    return README.read_text()


def test_every_row_has_its_source_and_every_source_its_row(readme):
    assert sorted(results_rows(readme)) == sorted(ROWS)


@pytest.mark.parametrize("label", sorted(ROWS))
def test_results_row_numbers_are_the_committed_ones(readme, label):
    _, _, ours, paper, _, _ = results_rows(readme)[label]
    expect_ours, expect_paper = ROWS[label]
    assert numbers(ours) == expect_ours(), f"{label}: ours"
    assert numbers(paper) == expect_paper(), f"{label}: the dissertation's"


@pytest.mark.parametrize("label", sorted(ROWS))
def test_results_row_has_a_status_and_links_its_chapter_doc(readme, label):
    row = results_rows(readme)[label]
    assert row[4] in STATUSES, row[4]
    assert (row[2] == "not run") == (row[4] == "not run"), label
    links = re.findall(r"\]\((docs/chapter(\d)\.md)(?:#([\w-]+))?\)", row[5])
    assert links, f"{label}: no link to a chapter doc"
    for path, chapter, anchor in links:
        assert int(chapter) == chapter_of(label), f"{label} links chapter {chapter}"
        if anchor:
            headings = [line.lstrip("#").strip() for line in (ROOT / path).read_text()
                        .splitlines() if line.startswith("#")]
            assert anchor in {slug(h) for h in headings}, f"{label}: no heading #{anchor}"


def test_readme_is_short_and_its_cells_are_too(readme):
    lines = readme.splitlines()
    assert len(lines) <= 250
    in_code = False
    for number, line in enumerate(lines, 1):
        in_code ^= line.startswith("```")
        if in_code or not line.startswith("|"):
            continue
        for cell in _table_rows([line])[0]:
            assert len(cell) <= 200, f"README line {number}: a cell of {len(cell)} characters"
    assert not in_code, "an unclosed code block"


def test_set_up_commands_are_the_ones_ci_runs(readme):
    for command in SET_UP:
        assert f"\n{command}\n" in readme, command
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert SET_UP[1].split(" && ")[-1] in ci  # .ci/run ends with the README's test command


def test_numbers_reads_ranges_signs_and_names():
    assert numbers("0.6-0.8, ML1 -3.43 ± 0.88; 1,289 P_X") == ["0.6", "0.8", "-3.43", "0.88",
                                                               "1,289"]
    assert slug("Results at paper scale, at today's defaults") == (
        "results-at-paper-scale-at-todays-defaults")
    assert slug("Table B.1: Maze2D, at a third of its training") == (
        "table-b1-maze2d-at-a-third-of-its-training")
