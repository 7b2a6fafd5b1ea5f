"""Inference with the learned similarity: d_r, subgoals, t-SNE and planning (sections 3.5-3.7).

Every function takes ``sim[y, x] = s(phi(y), psi(x))`` over the free cells (numpy [F, F]).
"""

from __future__ import annotations

import heapq

import numpy as np
from sklearn.cluster import DBSCAN
from sklearn.manifold import TSNE


def reference_distance(sim: np.ndarray, reference: int) -> np.ndarray:
    """d_r(u, v) of eq. (3.15)-(3.16) for all pairs, [F, F], symmetric with a zero diagonal.

    The pair starts at the state closer to r; ties go to the lower cell index, so that d_r is
    exactly symmetric.
    """
    closeness = sim[reference]
    num = len(sim)
    index = np.arange(num)
    u_first = (closeness[:, None] > closeness[None, :]) | (
        (closeness[:, None] == closeness[None, :]) & (index[:, None] <= index[None, :]))
    distance = np.where(u_first, 1.0 - sim, 1.0 - sim.T)
    np.fill_diagonal(distance, 0.0)
    return np.maximum(distance, 0.0)


def dbscan_rule(C: int, *, min_samples: int | None = None, mads: float | None = None,
                num_cells: int | None = None) -> tuple[int, float]:
    """The DBSCAN rule (min_samples, eps mads) at look-ahead C; given values win.

    min_samples = min(2C(C+1), 12): the cells within C moves in an open grid, capped above any
    passage and below half the smallest room; mads 1.5 at 12 samples or more, else 2 (the
    measurements: docs/chapter3.md, docs/results/subgoals_five_layouts). ``num_cells`` caps
    min_samples at the map's size.
    """
    if min_samples is None:
        min_samples = min(2 * C * (C + 1), 12)
    if num_cells is not None:
        min_samples = min(min_samples, num_cells)
    if mads is None:
        mads = 1.5 if min_samples >= 12 else 2.0
    return min_samples, mads


def dbscan_eps(distance: np.ndarray, *, min_samples: int, mads: float) -> float:
    """eps = median(k-NN distance) + mads * 1.4826 * MAD(k-NN distance), k = ``min_samples``.

    A robust outlier cut: cells whose neighbourhood is wider than the rooms' become noise
    (subgoals), without presuming how many bottleneck cells a map has.
    """
    kth = np.sort(distance, axis=1)[:, min_samples - 1]
    median = np.median(kth)
    return float(median + mads * 1.4826 * np.median(np.abs(kth - median)))


def find_subgoals(
    distance: np.ndarray, *, min_samples: int, mads: float
) -> tuple[np.ndarray, np.ndarray]:
    """DBSCAN under d_r (section 3.7): (labels [F], -1 for noise; the noise cells, the subgoals)."""
    eps = dbscan_eps(distance, min_samples=min_samples, mads=mads)
    labels = DBSCAN(eps=max(eps, 1e-9), min_samples=min_samples,
                    metric="precomputed").fit_predict(distance)
    return labels, np.flatnonzero(labels == -1)


def dbscan_margins(
    distance: np.ndarray, *, min_samples: int, mads: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """Why each cell is or is not a subgoal: (eps, core [F] bool, reach [F]).

    ``reach``: distance to the nearest other core point over eps (inf if none); a cell is a
    subgoal exactly when it is not core and ``reach > 1``.
    """
    eps = max(dbscan_eps(distance, min_samples=min_samples, mads=mads), 1e-9)
    core = (distance <= eps).sum(axis=1) >= min_samples
    others = np.where(core[None, :] & ~np.eye(len(distance), dtype=bool), distance, np.inf)
    return eps, core, others.min(axis=1) / eps


def tsne(distance: np.ndarray, *, seed: int = 0) -> np.ndarray:
    """[F, 2] t-SNE of the cells under a precomputed distance (figure 3.2)."""
    perplexity = min(30.0, (len(distance) - 1) / 3)
    return TSNE(n_components=2, metric="precomputed", init="random", perplexity=perplexity,
                random_state=seed).fit_transform(distance)


def spread_cells(cells: np.ndarray, first: int, count: int) -> np.ndarray:
    """``count`` cell indices spread over the map: farthest-point sampling from ``first``."""
    chosen = [first]
    gap = np.linalg.norm(cells - cells[first], axis=1)
    while len(chosen) < count:
        nxt = int(np.argmax(gap))
        chosen.append(nxt)
        gap = np.minimum(gap, np.linalg.norm(cells - cells[nxt], axis=1))
    return np.array(chosen)


def plan(sim: np.ndarray, logits: np.ndarray, start: int, goal: int) -> list[int] | None:
    """A shortest path in the graph of the learned similarity (section 3.5), or None.

    Edge u -> v where f(v, u) > 0 (the Bayes threshold of eq. 3.7), weighted 1 - s(phi(u), psi(v));
    Dijkstra from ``start`` to ``goal``. ``sim``, ``logits`` (sim / tau): [F, F], indexed [y, x].
    """
    num = len(sim)
    weight = np.maximum(1.0 - sim, 1e-6)
    edges = logits > 0
    best = np.full(num, np.inf)
    parent = np.full(num, -1)
    best[start] = 0.0
    queue = [(0.0, start)]
    while queue:
        cost, u = heapq.heappop(queue)
        if u == goal:
            break
        if cost > best[u]:
            continue
        for v in np.flatnonzero(edges[u]):
            candidate = cost + weight[u, v]
            if v != u and candidate < best[v]:
                best[v], parent[v] = candidate, u
                heapq.heappush(queue, (candidate, int(v)))
    if not np.isfinite(best[goal]):
        return None
    path = [goal]
    while path[-1] != start:
        path.append(int(parent[path[-1]]))
    return path[::-1]
