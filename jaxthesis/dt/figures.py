"""Figures 2.2 and B.1: normalised score through training, mean and one std over seeds."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def curves(path: Path, runs: list[tuple[list[dict], list]], *, title: str,
           unfinished: Sequence[bool] | None = None) -> list[str]:
    """Test (figure 2.2) and, when evaluated, training-task (figure B.1) score curves.

    Args:
        path: the PNG to write.
        runs: one ``(rows, members)`` per run drawn: its ``metrics.jsonl`` lines (each with
            ``iteration`` and ``<split>_score``) and its members (``method``, ``label``).
        title: the figure's title.
        unfinished: per run, whether it is still training (drawn dashed, its legend saying
            how far it got); default: none is.

    Returns:
        The legend labels, in drawing order (the test split's panel).
    """
    splits = [s for s in ("test", "train")
              if any(f"{s}_score" in row for rows, _ in runs for row in rows)]
    fig, axes = plt.subplots(1, len(splits), figsize=(5.5 * len(splits), 4), squeeze=False)
    legend = []
    for ax, split in zip(axes[0], splits):
        for (rows, members), partial in zip(runs, unfinished or [False] * len(runs)):
            rows = [r for r in rows if f"{split}_score" in r]  # train: maybe at fewer points
            if not rows:  # an unfinished run before its first point of this split
                continue
            x = np.array([r["iteration"] for r in rows])
            for method in dict.fromkeys(m.method for m in members):
                labels = [m.label for m in members if m.method == method]
                y = np.array([[r[f"{split}_score"][label] for label in labels] for r in rows])
                mean, std = y.mean(1), y.std(1)
                label = f"{method} (unfinished: {x[-1]:,})" if partial else method
                ax.plot(x, mean, label=label, marker="o" if len(x) == 1 else None,
                        linestyle="--" if partial else "-")
                ax.fill_between(x, mean - std, mean + std, alpha=0.2)
                if split == splits[0]:
                    legend.append(label)
        ax.set_xlabel("iteration")
        ax.set_ylabel("normalised score")
        ax.set_title(f"{'unseen test' if split == 'test' else 'seen training'} tasks")
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return legend
