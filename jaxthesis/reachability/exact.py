"""Exact C-step reachability from the transition matrix (section 3.3.2, appendix C.1).

Matrices are float64 numpy indexed ``[y, x]`` (row y precedes column x). :func:`c_step_reachability`
is eq. (3.5)/(C.6), valid for C << T; :func:`finite_chain` is eq. (C.5)'s exact finite-T form for
chains from rho (counts n(S_t = y) become N (rho P^t)_y), with the marginals P_X, P_Y of eq. (C.2).
"""

from __future__ import annotations

import dataclasses

import numpy as np

NEGATIVE_DISTRIBUTIONS = ("px", "py", "uniform")


def c_step_reachability(transition: np.ndarray, C: int) -> np.ndarray:
    """Eq. (3.5): (1/C) sum_{t=1}^{C} P^t, as a [F, F] matrix indexed [y, x]."""
    power = np.eye(len(transition))
    total = np.zeros_like(transition)
    for _ in range(C):
        power = power @ transition
        total += power
    return total / C


@dataclasses.dataclass(frozen=True)
class FiniteChain:
    """The exact pair statistics of T-step chains with look-ahead C (appendix C.1):
    ``joint`` [F, F] (eq. C.4), ``conditional`` [F, F] (C.5; unvisited rows 0), ``p_x``, ``p_y``.
    """

    joint: np.ndarray
    conditional: np.ndarray
    p_x: np.ndarray
    p_y: np.ndarray


def finite_chain(transition: np.ndarray, rho: np.ndarray, C: int, T: int) -> FiniteChain:
    """Eq. (C.4)-(C.5) for chains S_0..S_T, S_0 ~ rho, in expectation; Y = S_t has min(C, T - t)
    partners.
    """
    if not 1 <= C < T:
        raise ValueError(f"C: {C} must satisfy 1 <= C < T = {T}")
    num = len(transition)
    # cumulative[m] = sum_{i=1}^{m} P^i for m = 0..C.
    cumulative = np.zeros((C + 1, num, num))
    power = np.eye(num)
    for m in range(1, C + 1):
        power = power @ transition
        cumulative[m] = cumulative[m - 1] + power
    # Occupancies o_t = rho P^t: their sum over the body t <= T - C, and each tail t > T - C.
    occupancy = np.asarray(rho, np.float64)
    body = np.zeros(num)
    tail = np.zeros((C, num))  # tail[m] = o_{T-m} for m = 1..C-1 (pairs left: m)
    for t in range(T):
        if t <= T - C:
            body += occupancy
        else:
            tail[T - t] = occupancy
        occupancy = occupancy @ transition
    joint = body[:, None] * cumulative[C]
    weight_y = C * body
    for m in range(1, C):
        joint += tail[m][:, None] * cumulative[m]
        weight_y += m * tail[m]
    normaliser = joint.sum()
    joint /= normaliser
    p_y = weight_y / normaliser
    with np.errstate(invalid="ignore", divide="ignore"):
        conditional = np.where(p_y[:, None] > 0, joint / p_y[:, None], 0.0)
    return FiniteChain(joint=joint, conditional=conditional, p_x=joint.sum(0), p_y=p_y)


def negative_distribution(chain: FiniteChain, kind: str) -> np.ndarray:
    """[F] P_n(X) for ``kind`` in ``NEGATIVE_DISTRIBUTIONS`` (section 3.4.3)."""
    if kind == "px":
        return chain.p_x
    if kind == "py":
        return chain.p_y
    if kind == "uniform":
        return np.full(len(chain.p_x), 1.0 / len(chain.p_x))
    raise ValueError(f"negative: {kind!r} is unknown; expected one of {NEGATIVE_DISTRIBUTIONS}")


def optimal_score(chain: FiniteChain, negative: np.ndarray, K: float) -> np.ndarray:
    """[F, F] the Bayes-optimal score log P(x|y) / (K P_n(x)) (eq. 3.7, 3.14); -inf if P = 0."""
    with np.errstate(divide="ignore"):
        return np.log(chain.conditional) - np.log(K * negative)[None, :]


def symmetrized(chain: FiniteChain) -> FiniteChain:
    """The pair statistics of the undirected variant (section 3.4.2, eq. 3.13): joint
    (J + J^T) / 2, both marginals (P_X + P_Y) / 2; the conditional is the weighted average that eq.
    (3.13) writes as a plain one.
    """
    joint = 0.5 * (chain.joint + chain.joint.T)
    marginal = joint.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        conditional = np.where(marginal[:, None] > 0, joint / marginal[:, None], 0.0)
    return FiniteChain(joint=joint, conditional=conditional, p_x=marginal, p_y=marginal)


def blocked(transition: np.ndarray, cell: int) -> np.ndarray:
    """[F-1, F-1] the chain with ``cell`` a wall: moves into it stay put (the diagonal)."""
    keep = np.arange(len(transition)) != cell
    out = transition[np.ix_(keep, keep)].copy()
    out[np.diag_indices(len(out))] += transition[keep, cell]
    return out


def crossing_drop(transition: np.ndarray, C: int) -> np.ndarray:
    """[F] the C-step reachability that crosses each cell (issue 52's check).

    For c: sum over u, v != c of max(R[u, v] - R_c[u, v], 0) / (F - 1), R_c with c a wall; large for
    doorways, small for room cells and dead ends.
    """
    base = c_step_reachability(transition, C)
    num = len(transition)
    out = np.zeros(num)
    for cell in range(num):
        keep = np.arange(num) != cell
        lost = base[np.ix_(keep, keep)] - c_step_reachability(blocked(transition, cell), C)
        out[cell] = np.clip(lost, 0.0, None).sum() / (num - 1)
    return out
