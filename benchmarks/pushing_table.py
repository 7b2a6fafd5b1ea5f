"""Prints finished ``jaxthesis pushing`` runs as one Markdown table, a row per agent.

    python benchmarks/pushing_table.py docs/results/friction_repeat/run_a runs/friction

The runs must be of one task. Evaluation (``metrics.json``): success rate, E(tau) of the
successful episodes (mean +- std) and alpha over them (friction) or the heavy boxes of the four
directions (mass). Training (``metrics.jsonl``, the mean over the last ``--last`` chunks that
logged a value): success, E(tau), alpha (friction) or the heavy share (mass), the value fit's
explained variance, and the shares of steps with a box at a wall and with a box tipped. A
column a run did not log reads "-"; so does a mean over no successful episodes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jaxthesis.core import config as config_lib
from jaxthesis.pushing.train import PushingConfig


def load(run: Path) -> tuple[PushingConfig, dict, list[dict]]:
    """``run``'s config, metrics and curve rows; SystemExit if it is not a finished pushing run."""
    metrics_path = run / "metrics.json"
    if not metrics_path.exists():
        raise SystemExit(f"pushing_table: {run} has not finished (no metrics.json)")
    metrics = json.loads(metrics_path.read_text())
    if metrics.get("task") not in ("friction", "mass"):
        raise SystemExit(f"pushing_table: {run} is not a `jaxthesis pushing` run")
    # as --resume reads it: a field added since the run was written reads as its default
    config = config_lib.from_dict(PushingConfig, json.loads((run / "config.json").read_text()))
    curves = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()
              if line.strip()]
    return config, metrics, curves


def training_columns(task: str) -> tuple[tuple[str, str, int], ...]:
    """(``metrics.jsonl`` key, header, digits) of the training columns of ``task``."""
    preference = (("alpha", "train alpha") if task == "friction"
                  else ("heavy_share", "train heavy share"))
    return (("success_rate", "train success", 2), ("episode_cost", "train E(tau), J", 0),
            (*preference, 2), ("vf_explained_var", "value expl. var.", 2),
            ("box_at_wall", "box at wall", 3), ("box_tipped", "box tipped", 3))


def number(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def training_mean(curves: list[dict], key: str, member: int, last: int) -> float | None:
    """The mean of ``key`` for one member over the last ``last`` chunks that logged a value."""
    values = [row[key][member] for row in curves if key in row]
    values = [v for v in values[-last:] if v is not None]
    return sum(values) / len(values) if values else None


def rows(run: Path, task: str, last: int) -> list[str]:
    config, metrics, curves = load(run)
    if metrics["task"] != task:
        raise SystemExit(f"pushing_table: {run} is a {metrics['task']} run, the first was {task}")
    lines = []
    for i, label in enumerate(metrics["member_order"]):
        scores = metrics["members"][label]
        cost = scores["episode_cost"]
        cells = [str(run), label, config.value_clip, number(scores["success_rate"], 2),
                 "-" if cost is None else f"{cost:.0f} +- {scores['episode_cost_std']:.0f}",
                 number(scores.get("alpha_success_mean") if task == "friction"
                        else scores.get("heavy_boxes"), 2)]
        cells += [number(training_mean(curves, key, i, last), digits)
                  for key, _, digits in training_columns(task)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished run directories, one task")
    parser.add_argument("--last", type=int, default=5,
                        help="training columns: the mean over this many last chunks (default 5)")
    args = parser.parse_args(argv)
    if args.last < 1:
        parser.error(f"--last: {args.last} is out of range; allowed: 1 or more chunks")
    task = load(args.runs[0])[1]["task"]
    evaluation = ["alpha (successes)" if task == "friction" else "heavy boxes of 4"]
    header = ["run", "agent", "value loss", "success", "E(tau), J", *evaluation,
              *(name for _, name, _ in training_columns(task))]
    print("| " + " | ".join(header) + " |")
    print("|" + " --- |" * len(header))
    for run in args.runs:
        print("\n".join(rows(run, task, args.last)))


if __name__ == "__main__":
    main()
