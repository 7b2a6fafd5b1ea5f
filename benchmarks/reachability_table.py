"""Prints finished ``jaxthesis reachability`` runs as one Markdown table, mean +- std over seeds.

    python benchmarks/reachability_table.py runs/paper/reachability-T* [--stack-figures DIR]

One row per run and swept setting (C, P_n, K, tau), with the run's walk length T and walk count
N: the Spearman correlation with the setting's own optimum (eq. 3.14) and the subgoal F1 within
one cell and on the annotated cells exactly (docs/chapter3.md). ``--stack-figures`` also writes
each run's figures 3.5 and 3.6 one above the other, in the order given, as the dissertation's
figures are (a row per walk length T).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

STACKED = ("fig3_5_negatives_C16.png", "fig3_6_negatives_C1.png")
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


def stack_figures(runs: list[Path], out: Path) -> list[Path]:
    """Each of ``STACKED`` from every run, one above the other, into ``out``."""
    import matplotlib.image
    import numpy as np

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in STACKED:
        paths = [run / "figures" / name for run in runs]
        missing = [str(p) for p in paths if not p.exists()]
        if missing:
            raise SystemExit(f"reachability_table: no {name} in {', '.join(missing)}")
        images = [matplotlib.image.imread(p) for p in paths]
        width = max(image.shape[1] for image in images)
        padded = [np.pad(image, ((0, 0), (0, width - image.shape[1]), (0, 0)),
                         constant_values=1.0) for image in images]  # white on the right
        target = out / name.replace(".png", "_by_T.png")
        matplotlib.image.imsave(target, np.concatenate(padded, axis=0))
        written.append(target)
    return written


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished run directories")
    parser.add_argument("--stack-figures", type=Path, metavar="DIR",
                        help="also write the runs' figures 3.5 and 3.6 stacked, into DIR")
    args = parser.parse_args(argv)
    header = ["layout", "T", "N", "setting", "seeds", *(name for _, name, _ in COLUMNS)]
    print("| " + " | ".join(header) + " |")
    print("|" + " --- |" * len(header))
    for run in args.runs:
        print("\n".join(rows(run)))
    if args.stack_figures is not None:
        for path in stack_figures(args.runs, args.stack_figures):
            print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
