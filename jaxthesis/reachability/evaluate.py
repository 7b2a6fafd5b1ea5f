"""Evaluates one trained member against the exact ground truth: every figure of metrics.json."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxthesis.reachability import analysis, exact, gridworld, metrics
from jaxthesis.reachability.config import ReachabilityConfig
from jaxthesis.reachability.train import Member


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """What one member's analysis produced.

    Attributes:
        scores: the member's metrics (JSON-ready floats).
        references: [R] reference cell indices.
        distances: [R, F, F] d_r for each reference.
        labels: [R, F] DBSCAN labels (-1 = subgoal) for each reference.
        subgoals: for each reference, the subgoal cell indices.
    """

    scores: dict
    references: np.ndarray
    distances: np.ndarray
    labels: np.ndarray
    subgoals: list[np.ndarray]


def ground_truth(config: ReachabilityConfig, layout: gridworld.Layout, C: int,
                 ) -> exact.FiniteChain:
    """The exact pair statistics of the training data's distribution (eq. C.5)."""
    transition = gridworld.transition_matrix(layout)
    rho = np.zeros(len(transition))
    rho[gridworld.cell_index(layout, layout.start)] = 1.0
    chain = exact.finite_chain(transition, rho, C, config.T)
    return exact.symmetrized(chain) if config.symmetric else chain


def evaluate_member(
    config: ReachabilityConfig,
    layout: gridworld.Layout,
    member: Member,
    phi: np.ndarray,
    psi: np.ndarray,
    temperature: float,
    *,
    chain: exact.FiniteChain | None = None,
    shortest: np.ndarray | None = None,
) -> Evaluation:
    """Scores embeddings (unit rows, [F, d]) of ``member`` trained on ``layout``."""
    chain = chain if chain is not None else ground_truth(config, layout, member.C)
    shortest = shortest if shortest is not None else gridworld.shortest_path_lengths(layout)
    sim = phi @ psi.T
    logits = sim / temperature
    negative = exact.negative_distribution(chain, member.negative)
    target = exact.optimal_score(chain, negative, member.K)
    reachable = chain.conditional > 0
    scores: dict = {
        "spearman": metrics.spearman(logits, target, reachable),
        "spearman_pairs": int(reachable.sum()),
        "temperature": temperature,
    }
    if layout.directed:
        agreement, pairs = metrics.asymmetry_sign_agreement(logits, target)
        scores["asymmetry_sign_agreement"] = agreement
        scores["asymmetric_pairs"] = pairs
    cells = layout.cells
    start = gridworld.cell_index(layout, layout.start)
    references = analysis.spread_cells(cells, start, config.references)
    distances, labels, subgoals = [], [], []
    annotated = np.array(layout.bottlenecks)
    min_samples, mads = analysis.dbscan_rule(member.C, min_samples=config.min_samples,
                                             mads=config.eps_mads, num_cells=len(cells))
    for reference in references:
        distance = analysis.reference_distance(sim, int(reference))
        label, found = analysis.find_subgoals(distance, min_samples=min_samples, mads=mads)
        distances.append(distance)
        labels.append(label)
        subgoals.append(found)
    baseline = metrics.betweenness_subgoals(layout, len(annotated))
    for suffix, tolerance in (("", 1), ("_exact", 0)):  # within one cell; the cells themselves
        per = [metrics.subgoal_scores(cells[found], annotated, tolerance=tolerance)
               for found in subgoals]
        scores["subgoals" + suffix] = {k: float(np.mean([s[k] for s in per]))
                                       for k in ("precision", "recall", "f1", "count")}
        scores["betweenness_baseline" + suffix] = metrics.subgoal_scores(
            baseline, annotated, tolerance=tolerance)
    goals = analysis.spread_cells(cells, start, config.plan_goals + 1)[1:]
    scores["planning"] = metrics.planning_scores(sim, logits, shortest, start, goals, member.C)
    return Evaluation(scores=scores, references=references, distances=np.stack(distances),
                      labels=np.stack(labels), subgoals=subgoals)
