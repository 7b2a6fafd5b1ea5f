"""The figures of chapter 1 from a run's curves and evaluation arrays (matplotlib, Agg).

- :func:`training_curves`: figures 1.3 / 1.5, successful-episode physical cost and success
  rate against env steps, mean and one standard deviation over seeds or configurations;
- :func:`member_curves`: figures A.1 / A.2, the cost curve of each seed or configuration;
- :func:`box_paths`: figure 1.4, evaluation box paths over the two bands and the goal;
- :func:`alpha_histogram`: figure 1.6; :func:`heavy_histogram`: figure 1.7;
- :func:`episode_frames`: one evaluation episode rendered top-down, frame by frame (robot and
  box footprints at their simulated poses; MuJoCo's OpenGL renderer needs a display or EGL,
  which CPU machines often lack, so this draws from the recorded MJX states instead).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402
from matplotlib.transforms import Affine2D  # noqa: E402

from jaxthesis.pushing import friction as friction_lib  # noqa: E402
from jaxthesis.pushing import mass as mass_lib  # noqa: E402
from jaxthesis.pushing import scene as scene_lib  # noqa: E402

# The dissertation's colours: red basic, blue ours, magenta fixed bounds, green robot energy.
VARIANT_COLORS = {"basic": "tab:red", "physics": "tab:blue",
                  "physics-fixed-bound": "m", "robot-energy": "tab:green"}
VARIANT_LABELS = {"basic": "No-physical-cost", "physics": "Push-physics-running-bound (ours)",
                  "physics-fixed-bound": "Push-physics-fix-bound",
                  "robot-energy": "Robot-physics-running-bound"}


def _variant(group: str) -> str:
    return group.split(",", 1)[0]


def _label(group: str, groups: Sequence[str]) -> str:
    variant = _variant(group)
    same_variant = [g for g in groups if _variant(g) == variant]
    label = VARIANT_LABELS.get(variant, variant)
    return label if len(same_variant) == 1 else f"{label} [{group.split(',', 1)[1]}]"


def _color(group: str, index: int) -> str:
    return VARIANT_COLORS.get(_variant(group), f"C{index}")


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def _curve_arrays(rows: list[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-chunk env steps [C, M] and ``key`` values [C, M] (NaN where missing)."""
    steps = np.array([r["env_steps"] for r in rows], np.float64)
    values = np.array([[np.nan if v is None else v for v in r[key]] for r in rows], np.float64)
    return steps, values


def training_curves(path: Path, rows: list[dict], groups: list[str], *, title: str) -> None:
    """Figures 1.3 / 1.5 from ``metrics.jsonl`` rows; ``groups[i]`` is member i's setting."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    names = list(dict.fromkeys(groups))
    for panel, (key, ylabel) in zip(axes, [("episode_cost", "successful episode cost E(tau) [J]"),
                                           ("success_rate", "success rate")]):
        steps, values = _curve_arrays(rows, key)
        for i, group in enumerate(names):
            cols = [j for j, g in enumerate(groups) if g == group]
            x = steps[:, cols[0]]
            with warnings.catch_warnings():  # all-NaN chunks: no success yet
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(values[:, cols], axis=1)
                std = np.nanstd(values[:, cols], axis=1)
            color = _color(group, i)
            panel.plot(x, mean, color=color, label=f"{_label(group, names)} (n={len(cols)})")
            panel.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)
        if not np.isfinite(values).any():
            panel.text(0.5, 0.5, "no successful episode yet", ha="center",
                       transform=panel.transAxes)
        panel.set_xlabel("env steps per agent")
        panel.set_ylabel(ylabel)
        panel.grid(alpha=0.3)
    axes[1].set_ylim(-0.02, 1.02)
    axes[1].legend(fontsize=7, loc="lower right")
    fig.suptitle(title)
    _save(fig, path)


def member_curves(path: Path, rows: list[dict], labels: list[str], groups: list[str], *,
                  split_by: str, title: str) -> None:
    """Figures A.1 / A.2: each member's successful-episode cost, one panel per seed or
    configuration (``split_by`` is the label part that names the panel, e.g. ``"seed"``)."""
    panels = list(dict.fromkeys(_part(label, split_by) for label in labels))
    columns = min(len(panels), 5)
    nrows = int(np.ceil(len(panels) / columns))
    fig, axes = plt.subplots(nrows, columns, figsize=(3.2 * columns, 2.8 * nrows), squeeze=False)
    steps, values = _curve_arrays(rows, "episode_cost")
    names = list(dict.fromkeys(groups))
    for p, name in enumerate(panels):
        ax = axes.flat[p]
        for j, label in enumerate(labels):
            if _part(label, split_by) == name:
                k = names.index(groups[j])
                ax.plot(steps[:, j], values[:, j], color=_color(groups[j], k),
                        label=_label(groups[j], names))
        ax.set_title(f"{split_by} {name}", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    axes.flat[0].set_ylabel("successful episode cost [J]")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle(title)
    _save(fig, path)


def _part(label: str, key: str) -> str:
    for item in label.split(","):
        if item.startswith(key + "="):
            return item.split("=", 1)[1]
    return ""


def _room(ax, *, task: str, box_start: bool = True) -> None:
    x0, x1 = scene_lib.ROOM_X
    y0, y1 = scene_lib.ROOM_Y
    if task == "friction":
        boundary = friction_lib.BAND_BOUNDARY_Y
        ax.add_patch(Rectangle((x0, y0), x1 - x0, boundary - y0, color="pink", alpha=0.5))
        ax.add_patch(Rectangle((x0, boundary), x1 - x0, y1 - boundary, color="lightblue",
                               alpha=0.5))
        gx, gy = friction_lib.GOAL_X, friction_lib.GOAL_Y
        ax.add_patch(Rectangle((gx[0], gy[0]), gx[1] - gx[0], gy[1] - gy[0], color="green",
                               alpha=0.35))
        if box_start:
            bx, by = friction_lib.BOX_START
            half = friction_lib.BOX_SIZE[0] / 2
            ax.add_patch(Rectangle((bx - half, by - half), 2 * half, 2 * half, color="blue",
                                   alpha=0.6))
    else:
        ax.add_patch(Circle((0, 0), mass_lib.CIRCLE_RADIUS, color="green", alpha=0.2))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")


def box_paths(path: Path, panels: list[dict], *, task: str, title: str) -> None:
    """Figure 1.4: ``panels`` of {"title", "paths" [E, H + 1, K, 2], "steps" [E],
    "success" [E]}; solid lines succeeded, dotted ones did not."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.4), squeeze=False)
    for ax, panel in zip(axes.flat, panels):
        _room(ax, task=task)
        paths, steps, success = panel["paths"], panel["steps"], panel["success"]
        for e in range(paths.shape[0]):
            for k in range(paths.shape[2]):
                xy = paths[e, : int(steps[e]) + 1, k]
                ax.plot(xy[:, 0], xy[:, 1], color=f"C{k}", linewidth=0.9, alpha=0.8, zorder=3,
                        linestyle="-" if success[e] > 0 else ":")
                ax.plot(*xy[-1], marker=".", color=f"C{k}", zorder=4)
        ax.set_title(panel["title"], fontsize=9)
        if paths.shape[2] == 2:
            ax.text(0.02, 0.02, "blue: light box, orange: heavy box", fontsize=7,
                    transform=ax.transAxes)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.suptitle(title)
    _save(fig, path)


def alpha_histogram(path: Path, alphas: dict[str, np.ndarray], *, title: str) -> None:
    """Figure 1.6: ``alphas`` maps a group to its evaluation episodes' alpha(tau)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    bins = np.linspace(0, 1, 11)
    names = list(alphas)
    for i, (group, values) in enumerate(alphas.items()):
        ax.hist(values, bins=bins, alpha=0.5, color=_color(group, i),
                label=f"{_label(group, names)} (n={len(values)})")
    ax.set_xlabel("alpha(tau): share of the box path on the low-friction band")
    ax.set_ylabel("successful evaluation episodes")
    ax.legend(fontsize=7)
    ax.set_title(title)
    _save(fig, path)


def heavy_histogram(path: Path, counts: dict[str, list[int]], *, title: str) -> None:
    """Figure 1.7: ``counts`` maps a group to its members' heavy-box counts (0-4 each)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    names = list(counts)
    width = 0.8 / max(len(names), 1)
    for i, (group, values) in enumerate(counts.items()):
        freq = np.bincount(np.asarray(values, int), minlength=5)[:5]
        ax.bar(np.arange(5) + (i - (len(names) - 1) / 2) * width, freq, width=width,
               color=_color(group, i), alpha=0.8, label=_label(group, names))
    ax.set_xticks(range(5))
    ax.set_xlabel("heavy boxes pushed over the four directions")
    ax.set_ylabel("agents (configurations x seeds)")
    ax.legend(fontsize=7)
    ax.set_title(title)
    _save(fig, path)


def _footprint(ax, x: float, y: float, yaw: float, size: tuple[float, float], **style) -> None:
    """A length x width rectangle centred at (x, y), turned by yaw (its length along yaw)."""
    length, width = size
    patch = Rectangle((-length / 2, -width / 2), length, width, **style)
    patch.set_transform(Affine2D().rotate(yaw).translate(x, y) + ax.transData)
    ax.add_patch(patch)


def episode_frames(path: Path, poses: np.ndarray, steps: int, *, task: str, title: str,
                   action_dt: float, frames: int = 6) -> None:
    """One evaluation episode, ``frames`` snapshots from start to end.

    Args:
        poses: [H + 1, K + 1, 3] planar poses (x, y, yaw) of the robot (index 0), then the boxes
            (:class:`jaxthesis.pushing.evaluate.Episodes`).
        steps: actions the episode took (later poses are frozen copies).
        action_dt: seconds between actions.
    """
    box_size = (friction_lib.BOX_SIZE if task == "friction" else mass_lib.BOX_SIZE)[:2]
    box_colors = ["tab:blue"] if task == "friction" else ["tab:orange", "tab:gray"]
    times = np.unique(np.linspace(0, steps, frames).round().astype(int))
    fig, axes = plt.subplots(1, len(times), figsize=(3.2 * len(times), 3.0), squeeze=False)
    for ax, t in zip(axes.flat, times):
        _room(ax, task=task, box_start=False)
        for k, color in enumerate(box_colors):
            ax.plot(poses[: t + 1, k + 1, 0], poses[: t + 1, k + 1, 1], color=color,
                    linewidth=0.8)
            _footprint(ax, *poses[t, k + 1], box_size, color=color, alpha=0.9, zorder=4)
        _footprint(ax, *poses[t, 0], scene_lib.ROBOT_SIZE[:2], color="black", alpha=0.8,
                   zorder=5)
        x, y, yaw = poses[t, 0]
        ax.arrow(x, y, 0.4 * np.cos(yaw), 0.4 * np.sin(yaw), color="white", width=0.03,
                 zorder=6)
        ax.set_title(f"t = {t * action_dt:.1f} s (action {t})", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=9)
    _save(fig, path)
