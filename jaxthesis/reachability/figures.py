"""The chapter-3 figures: t-SNE under d_r (3.2, 3.4-3.6), subgoals (3.3), curves, fit."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jaxthesis.reachability.gridworld import Layout  # noqa: E402


def position_colors(cells: np.ndarray) -> np.ndarray:
    """[F, 3] RGB that vary smoothly with (row, col), so both panels share a legend."""
    span = np.maximum(cells.max(0) - cells.min(0), 1)
    unit = (cells - cells.min(0)) / span
    return np.stack([unit[:, 1], 0.35 + 0.3 * unit[:, 0], 1 - unit[:, 0]], axis=1)


def label_colors(labels: np.ndarray) -> np.ndarray:
    """[F, 4] RGBA: one colour per DBSCAN cluster, grey for noise (the subgoals)."""
    palette = plt.get_cmap("tab10")
    colors = np.array([palette(int(label) % 10) for label in labels])
    colors[labels == -1] = (0.6, 0.6, 0.6, 1.0)
    return colors


def draw_grid(ax, layout: Layout, colors: np.ndarray, reference: int | None = None) -> None:
    """The map: walls dark, each free cell filled with its colour, the reference starred."""
    height, width = layout.shape
    image = np.ones((height, width, 3)) * 0.15
    cells = layout.cells
    image[cells[:, 0], cells[:, 1]] = np.asarray(colors)[:, :3]
    ax.imshow(image, interpolation="nearest")
    for (r, c) in layout.bottlenecks:
        ax.add_patch(plt.Rectangle((c - 0.5, r - 0.5), 1, 1, fill=False, ec="k", lw=0.8, ls=":"))
    if reference is not None:
        r, c = cells[reference]
        ax.plot(c, r, marker="*", color="red", markersize=12, markeredgecolor="k")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_embedding(ax, points: np.ndarray, colors: np.ndarray, reference: int | None = None,
                   ) -> None:
    """A 2-D projection of the cells, each dot in its cell's colour."""
    ax.scatter(points[:, 0], points[:, 1], c=np.asarray(colors)[:, :3], s=22, edgecolors="none")
    if reference is not None:
        ax.plot(*points[reference], marker="*", color="red", markersize=12, markeredgecolor="k")
    ax.set_xticks([])
    ax.set_yticks([])


def grid_and_embedding(
    path: Path, layout: Layout, panels: list[dict], *, title: str, columns: int = 2
) -> None:
    """Figure of (map, t-SNE) pairs; each panel dict has points, colors, reference, title."""
    rows = int(np.ceil(len(panels) / columns))
    fig, axes = plt.subplots(rows, 2 * columns, figsize=(4.2 * columns, 2.2 * rows + 0.4),
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, panel in enumerate(panels):
        ax_grid, ax_embed = axes[i // columns, 2 * (i % columns)], axes[i // columns,
                                                                          2 * (i % columns) + 1]
        ax_grid.axis("on")
        ax_embed.axis("on")
        draw_grid(ax_grid, layout, panel["colors"], panel.get("reference"))
        draw_embedding(ax_embed, panel["points"], panel["colors"], panel.get("reference"))
        ax_grid.set_title(panel["title"], fontsize=8, loc="left")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def training_curves(path: Path, curves: list[dict], labels: list[str]) -> None:
    """Loss and accuracy per chunk for every member (from metrics.jsonl)."""
    fig, (ax_loss, ax_acc) = plt.subplots(1, 2, figsize=(10, 3.5))
    chunks = [row["chunk"] for row in curves]
    for m, label in enumerate(labels):
        ax_loss.plot(chunks, [row["loss"][m] for row in curves], label=label, lw=1)
        ax_acc.plot(chunks, [row["accuracy"][m] for row in curves], lw=1)
    ax_loss.set_xlabel("chunk")
    ax_loss.set_ylabel("binary NCE loss (eq. 3.6)")
    ax_acc.set_xlabel("chunk")
    ax_acc.set_ylabel("classifier accuracy")
    if len(labels) <= 12:
        ax_loss.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def score_fit(path: Path, learned: np.ndarray, target: np.ndarray, *, title: str) -> None:
    """Learned score f(x, y) against the exact log P(x|y) / (K P_n(x)) over reachable pairs."""
    fig, ax = plt.subplots(figsize=(4, 4))
    ax.scatter(target, learned, s=2, alpha=0.3)
    ax.set_xlabel("exact log P(x|y) / (K P_n(x))  (eq. 3.14)")
    ax.set_ylabel("learned f(x, y)")
    ax.set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def layouts(path: Path, maps: list[Layout]) -> None:
    """Figure 3.1: every layout, walls dark, the start starred, bottlenecks outlined."""
    fig, axes = plt.subplots(1, len(maps), figsize=(2.6 * len(maps), 2.8), squeeze=False)
    for ax, layout in zip(axes[0], maps):
        draw_grid(ax, layout, np.ones((len(layout.cells), 3)) * 0.95)
        r, c = layout.start
        ax.plot(c, r, marker="*", color="gold", markersize=12, markeredgecolor="k")
        for (row, col) in layout.bottlenecks:
            arrow = layout.rows[row][col]
            if arrow in "<>^v":
                ax.text(col, row, arrow, ha="center", va="center", fontsize=9)
        ax.set_title(layout.name, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def cell_maps(path: Path, panels: list[dict], *, title: str, columns: int = 5) -> None:
    """Maps of one value per free cell (a colour scale from white to dark red), the annotated
    bottlenecks outlined dotted and each panel's ``marked`` cells outlined solid blue.

    Each panel dict has layout, values [F] (shown relative to their maximum), marked [M, 2]
    (row, col) and title.
    """
    rows = int(np.ceil(len(panels) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(2.7 * columns, 2.6 * rows + 0.5),
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    cmap = plt.get_cmap("Reds")
    for ax, panel in zip(axes.ravel(), panels):
        ax.axis("on")
        values = np.asarray(panel["values"], np.float64)
        scaled = values / max(values.max(), 1e-12)
        draw_grid(ax, panel["layout"], cmap(0.05 + 0.9 * scaled))
        for (r, c) in np.asarray(panel.get("marked", [])).reshape(-1, 2):
            ax.add_patch(plt.Rectangle((c - 0.42, r - 0.42), 0.84, 0.84, fill=False, ec="tab:blue",
                                       lw=1.4))
        ax.set_title(panel["title"], fontsize=8, loc="left")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
