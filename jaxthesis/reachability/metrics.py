"""Scores of the learned embeddings against the exact ground truth (``metrics.json``).

Matrices are indexed [y, x] as in :mod:`jaxthesis.reachability.exact`.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import scipy.stats

from jaxthesis.reachability import analysis, gridworld


def spearman(learned: np.ndarray, target: np.ndarray, mask: np.ndarray) -> float:
    """Spearman correlation of learned f(x, y) and the exact target over ``mask`` (P > 0)."""
    return float(scipy.stats.spearmanr(learned[mask], target[mask]).statistic)


def asymmetry_sign_agreement(
    learned: np.ndarray, target: np.ndarray, *, threshold: float = 1.0
) -> tuple[float, int]:
    """(share, count) of clearly asymmetric pairs whose learned asymmetry has the true sign:
    |target[u, v] - target[v, u]| >= ``threshold`` nats; pairs unreachable both ways skipped."""
    upper = np.triu(np.ones_like(target, bool), k=1)
    forward, backward = target, target.T
    both_impossible = ~np.isfinite(forward) & ~np.isfinite(backward)
    with np.errstate(invalid="ignore"):
        gap = forward - backward
    clear = upper & ~both_impossible & (np.abs(gap) >= threshold)
    if not clear.any():
        return float("nan"), 0
    learned_gap = learned - learned.T
    agree = np.sign(learned_gap[clear]) == np.sign(gap[clear])
    return float(agree.mean()), int(clear.sum())


def subgoal_scores(
    predicted: np.ndarray, annotated: np.ndarray, *, tolerance: int = 1
) -> dict[str, float]:
    """Precision, recall and F1 of ``predicted`` [P, 2] against ``annotated`` [A, 2] cells.

    A match lies within ``tolerance`` cells (Chebyshev): at 1 a cell beside a doorway counts as it.
    """
    predicted = np.asarray(predicted).reshape(-1, 2)
    annotated = np.asarray(annotated).reshape(-1, 2)
    if len(predicted) == 0 or len(annotated) == 0:
        return {"precision": 0.0, "recall": 0.0, "f1": 0.0, "count": len(predicted)}
    gap = np.abs(predicted[:, None, :] - annotated[None, :, :]).max(-1) <= tolerance
    precision = float(gap.any(1).mean())
    recall = float(gap.any(0).mean())
    f1 = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    return {"precision": precision, "recall": recall, "f1": f1, "count": len(predicted)}


def betweenness_subgoals(layout: gridworld.Layout, count: int) -> np.ndarray:
    """The baseline: the ``count`` cells of highest betweenness on the true directed
    graph, [count, 2]; it is told how many bottlenecks to find.
    """
    table = gridworld.next_cell_table(layout)
    graph = nx.DiGraph()
    graph.add_nodes_from(range(len(table)))
    graph.add_edges_from((i, int(j)) for i in range(len(table)) for j in table[i] if j != i)
    centrality = nx.betweenness_centrality(graph)
    order = sorted(centrality, key=lambda n: (-centrality[n], n))[:count]
    return layout.cells[order]


def planning_scores(
    sim: np.ndarray, logits: np.ndarray, shortest: np.ndarray, start: int, goals: np.ndarray,
    C: int,
) -> dict[str, float]:
    """Plans from ``start`` to each goal with :func:`analysis.plan` and checks every hop.

    A hop is feasible if its true shortest path takes at most C moves; ``length_ratio`` is the
    plans' true length over the shortest (>= 1, nan if none). ``direct_success`` is the share of
    goals within C moves of the start, which a planner that knows nothing reaches too.
    """
    ratios, successes = [], 0
    for goal in goals:
        if goal == start or not np.isfinite(shortest[start, goal]):
            continue
        path = analysis.plan(sim, logits, start, int(goal))
        if path is None:
            continue
        hops = shortest[path[:-1], path[1:]]
        if np.all(hops <= C):
            successes += 1
            ratios.append(hops.sum() / shortest[start, goal])
    attempted = [g for g in goals if g != start and np.isfinite(shortest[start, g])]
    direct = sum(1 for g in attempted if shortest[start, g] <= C)
    return {"success": successes / max(len(attempted), 1),
            "length_ratio": float(np.mean(ratios)) if ratios else float("nan"),
            "direct_success": direct / max(len(attempted), 1)}
