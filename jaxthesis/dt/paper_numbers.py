"""The dissertation's chapter-2 tables (2.1-2.4, B.1-B.4), so that every table we write shows
its numbers beside ours.

Rows and columns use :mod:`jaxthesis.dt.tables`' labels (suite names such as
``ml1-pick-place``, method names such as ``Task-Learned-DT``); each value is the text of the
dissertation's cell, a normalised score (eq. 2.2) as mean ± std over seeds 1, 6 and 8.
``tests/dt`` checks the copies against each other: table 2.2 is computed from 2.1, and the
cells that 2.3, B.2 and B.3 share with 2.1 are equal.
"""

from __future__ import annotations

_FIVE_METHODS = ("Task-Learned-DT", "Task-DT", "Trajectory-DT", "Pure-Learned-DT", "DT")
_THREE_METHODS = ("Task-Learned-DT", "Task-DT", "Trajectory-DT")

# table: (columns, {row: the row's cells in column order, space-separated, "mean±std"})
_TABLES: dict[str, tuple[tuple[str, ...], dict[str, str]]] = {
    "2.1": (_FIVE_METHODS, {
        "ml1-pick-place": "92.52±3.03 92.58±1.99 82.50±6.73 52.39±1.21 51.63±0.22",
        "ml1-reach": "98.58±1.02 98.25±1.04 96.24±2.42 68.33±4.49 63.35±10.86",
        "ml1-push": "159.88±18.23 142.42±4.89 132.91±50.58 88.50±25.90 113.39±21.96",
        "ant-direction": "110.35±9.10 89.96±4.41 89.04±4.43 36.00±2.28 37.55±1.36",
        "cheetah-velocity": "88.43±3.15 92.29±3.81 91.64±1.83 53.42±2.17 48.72±1.02",
    }),
    "2.2": (("max(Task-DT, Task-Learned-DT) - Trajectory-DT", "Task-Learned-DT - Task-DT"), {
        "ml1-pick-place": "10.08 -0.06",
        "ml1-reach": "2.34 0.33",
        "ml1-push": "26.97 17.46",
        "ant-direction": "21.31 20.39",
        "cheetah-velocity": "0.65 -3.86",
    }),
    "2.3": (("0", "3", "15", "30"), {
        "ml1-pick-place": "92.58±1.99 91.31±5.36 92.52±3.03 82.66±8.62",
        "ml1-push": "142.42±4.89 134.46±14.46 140.16±10.85 159.88±18.23",
        "ant-direction": "89.96±4.41 98.28±8.30 110.35±9.10 100.04±5.26",
    }),
    "2.4": (_THREE_METHODS, {"ml10": "74.56±4.11 57.85±0.91 63.14±5.65"}),
    "B.1": (_FIVE_METHODS, {
        "maze2d": "23.00±2.56 17.58±2.49 18.34±2.89 2.04±0.37 2.21±1.30",
    }),
    "B.2": (_THREE_METHODS, {
        "expert": "88.43±3.15 92.29±3.81 91.64±1.83",
        "medium": "20.04±0.16 19.30±1.74 16.58±3.72",
        "random": "21.95±4.22 17.41±8.46 19.86±3.47",
    }),
    "B.3": (("Task-Learned-DT dense", "Task-Learned-DT delayed", "Task-DT dense",
             "Task-DT delayed"), {
        "ml1-pick-place": "92.52±3.03 93.58±3.24 92.58±1.99 92.20±3.44",
        "ant-direction": "110.35±9.10 102.15±1.92 89.96±4.41 88.92±2.09",
        "cheetah-velocity": "88.43±3.15 89.63±1.28 92.29±3.81 91.41±3.70",
    }),
    "B.4": (_FIVE_METHODS, {
        "ml1-pick-place": "98.41±2.36 99.63±0.32 100.28±0.08 71.27±1.09 76.94±1.02",
        "ml1-reach": "99.76±0.23 99.81±0.06 98.24±2.68 72.13±5.87 62.69±3.92",
        "ml1-push": "142.97±6.77 133.30±7.41 136.65±3.06 99.57±6.35 101.94±3.48",
        "ant-direction": "89.57±2.48 84.96±2.05 92.76±0.10 26.36±1.48 29.53±1.21",
        "cheetah-velocity": "96.88±0.60 97.53±0.53 96.41±1.21 48.70±1.10 47.19±3.68",
    }),
}


def paper_table(table: str) -> dict[tuple[str, str], str]:
    """The dissertation's cells of ``table`` as {(row, column): "mean ± std"}; empty for a
    table it has no numbers for (``fig2.2``)."""
    if table not in _TABLES:
        return {}
    columns, rows = _TABLES[table]
    cells = {}
    for row, text in rows.items():
        values = [v.replace("±", " ± ") for v in text.split()]
        cells.update({(row, c): v for c, v in zip(columns, values, strict=True)})
    return cells
