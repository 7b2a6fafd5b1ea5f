"""Prints finished ``jaxthesis reachability`` runs as one Markdown table, mean +- std over seeds.

    python scripts/reachability_table.py runs/paper/reachability-T*

One row per run and swept setting (C, P_n, K, tau), with the run's walk length T and walk count
N: the Spearman correlation with the setting's own optimum (eq. 3.14) and the subgoal F1 within
one cell and on the annotated cells exactly (README, chapter 3).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

COLUMNS = (("spearman", "Spearman", 3), ("subgoals.f1", "subgoal F1", 2),
           ("subgoals_exact.f1", "exact-cell F1", 2))


def rows(run: Path) -> list[str]:
    metrics_path, config_path = run / "metrics.json", run / "config.json"
    if not metrics_path.exists():
        raise SystemExit(f"reachability_table: {run} has not finished (no metrics.json)")
    metrics = json.loads(metrics_path.read_text())
    config = json.loads(config_path.read_text())
    if "layout" not in metrics:
        raise SystemExit(f"reachability_table: {run} is not a `jaxthesis reachability` run")
    lines = []
    for setting, scores in metrics["aggregate"].items():
        cells = [f"{scores[key]['mean']:.{digits}f} +- {scores[key]['std']:.{digits}f}"
                 for key, _, digits in COLUMNS]
        seeds = scores["spearman"]["seeds"]
        lines.append(f"| {metrics['layout']} | {config['T']} | {config['N']} | "
                     f"{setting.replace(',', ', ')} | {seeds} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished run directories")
    args = parser.parse_args(argv)
    header = ["layout", "T", "N", "setting", "seeds", *(name for _, name, _ in COLUMNS)]
    print("| " + " | ".join(header) + " |")
    print("|" + " --- |" * len(header))
    for run in args.runs:
        print("\n".join(rows(run)))


if __name__ == "__main__":
    sys.exit(main())
