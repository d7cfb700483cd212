"""Generalized projectors of the GHC (Liu, Tan, Padois 2016; SPEC section 2).

For task ``i`` with priorities ``alpha_ij`` (how strictly task ``j`` dominates task ``i``;
``alpha_ii`` deactivates task ``i`` itself), stack the rows of every task, sort them by
``alpha_ij`` in decreasing order, orthonormalise them in that order (Gram-Schmidt, dropping rows
that depend on earlier ones) into ``U`` with the matching weights ``A~``, and

    P_i = I - U^T A~ U.

Rows of one task share one weight, so only the subspaces matter, not the basis. With ``Q_S``
the orthogonal projector onto the span of the rows of a set ``S`` of tasks, summing by parts
over the sorted weights gives a form with no sorting at all::

    P_i = I - sum_S c_iS Q_S,   c_iS = max(0, min_{j in S} alpha_ij - max_{j not in S} alpha_ij)

(the maximum over an empty set is 0): ``c_iS`` is positive only for the sets of the ``k``
highest-weighted tasks, where it is the drop ``alpha_(k) - alpha_(k+1)`` of the sorted weights,
and it is continuous across ties. The numeric form skips the sets whose coefficients are all
zero, found by sorting each task's weights (:func:`sorted_set_coefficients`, at most ``n``
sets per task instead of ``2^n - 1``); the symbolic form (for the compiled engine) writes every
set, so it is offered up to :data:`MAX_SYMBOLIC_TASKS` tasks.

The rank rule, the same in both forms: the rows of ``S`` are orthonormalised in task order by
modified Gram-Schmidt, and a row whose residual norm is at most ``rank_tol`` times its own
norm counts as dependent and is dropped.

The dynamically consistent variant works in the metric of ``M^-1 = L L^T``: it orthonormalises
``J L`` and maps back, ``P_i = L (I - ...) L^-1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations
from typing import Any

import casadi as ca
import numpy as np
from scipy.linalg import solve_triangular

from ..symbolic import solve_lower

#: Most tasks the symbolic projectors are written for (2^n - 1 task sets).
MAX_SYMBOLIC_TASKS = 6


def task_sets(n_tasks: int) -> list[tuple[int, ...]]:
    """Every non-empty set of task indices, smallest first."""
    return [s for k in range(1, n_tasks + 1) for s in combinations(range(n_tasks), k)]


def set_coefficients(priorities: np.ndarray, sets: Sequence[tuple[int, ...]]) -> np.ndarray:
    """``c[i, s] = max(0, min_{j in S_s} alpha_ij - max_{j not in S_s} alpha_ij)``, (nt, n_sets)."""
    nt = priorities.shape[0]
    mask = np.zeros((len(sets), nt), dtype=bool)
    for s, members in enumerate(sets):
        mask[s, list(members)] = True
    rows = priorities[:, None, :]  # (nt, 1, nt)
    low = np.where(mask, rows, np.inf).min(axis=-1)
    high = np.where(mask, -np.inf, rows).max(axis=-1, initial=0.0)
    return np.maximum(low - high, 0.0)


def sorted_set_coefficients(priorities: np.ndarray) -> list[list[tuple[tuple[int, ...], float]]]:
    """The positive ``c_iS`` of :func:`set_coefficients` found by sorting, not by enumerating the
    ``2^n - 1`` sets: for task ``i``, with its weights sorted ``a_(1) >= ... >= a_(n)`` (and
    ``a_(n+1) = 0``), ``S`` is the set of the ``k`` highest and ``c = a_(k) - a_(k+1)`` (the
    identity of the module note). Per task, the ``(members, c)`` with ``c > 0``, members sorted."""
    out = []
    for row in priorities:
        order = np.argsort(-row, kind="stable")
        sorted_row = np.append(row[order], 0.0)
        drops = []
        for k in range(len(row)):
            c = float(sorted_row[k] - sorted_row[k + 1])
            if c > 0.0:
                drops.append((tuple(sorted(int(j) for j in order[: k + 1])), c))
        out.append(drops)
    return out


def symbolic_set_coefficient(weights: Sequence[Any], members: Sequence[int]) -> Any:
    """One ``c_S`` of :func:`set_coefficients` for a row of symbolic weights."""
    low = weights[members[0]]
    for j in members[1:]:
        low = ca.fmin(low, weights[j])
    high: Any = 0.0
    for j in range(len(weights)):
        if j not in members:
            high = ca.fmax(high, weights[j])
    return ca.fmax(low - high, 0.0)


def span_projector(rows: np.ndarray, rank_tol: float = 1e-6) -> np.ndarray:
    """Orthogonal projector onto the row space of ``rows`` (k, n), with the Gram-Schmidt rank rule."""
    basis: list[np.ndarray] = []
    for row in rows:
        norm = float(np.linalg.norm(row))
        v = row.astype(float).copy()
        for u in basis:
            v -= (u @ v) * u
        residual = float(np.linalg.norm(v))
        if norm > 0.0 and residual > rank_tol * norm:
            basis.append(v / residual)
    if not basis:
        return np.zeros((rows.shape[1], rows.shape[1]))
    U = np.array(basis)
    return U.T @ U


def symbolic_span_projector(rows: ca.SX, rank_tol: float = 1e-6) -> ca.SX:
    """The same projector of symbolic ``rows`` (k, n): the rank decision is an ``if_else``."""
    n = rows.shape[1]
    basis: list[ca.SX] = []
    for r in range(rows.shape[0]):
        row = rows[r, :].T
        v = row
        for u in basis:
            v = v - ca.dot(u, v) * u
        residual = ca.norm_2(v)
        keep = residual > rank_tol * ca.norm_2(row)
        basis.append(ca.if_else(keep, v / ca.if_else(keep, residual, 1.0), ca.SX.zeros(n)))
    return sum((u @ u.T for u in basis), ca.SX.zeros(n, n))


def generalized_projectors(
    jacobians: Sequence[np.ndarray],
    priorities: np.ndarray,
    inertia_cholesky: np.ndarray | None = None,
    rank_tol: float = 1e-6,
) -> list[np.ndarray]:
    """The generalized projector of every task.

    Args:
        jacobians: Task matrices ``J_j``, each (m_j, n).
        priorities: ``alpha[i, j]`` in [0, 1], shape (nt, nt): priority of task ``j`` over task
            ``i`` (1: strictly higher), ``alpha[i, i]``: deactivation of task ``i``.
        inertia_cholesky: Upper Cholesky factor ``R`` of ``M = R^T R`` for the dynamically
            consistent metric (``L = R^-1``); ``None`` for the identity metric.
        rank_tol: Relative Gram-Schmidt residual below which a row counts as dependent.

    Returns:
        ``P_i``, each (n, n).
    """
    n = jacobians[0].shape[1]
    if inertia_cholesky is not None:
        # rows J L with L = R^-1:  (J R^-1)^T = R^-T J^T
        rows = [solve_triangular(inertia_cholesky, J.T, trans="T").T for J in jacobians]
    else:
        rows = list(jacobians)
    spans: dict[tuple[int, ...], np.ndarray] = {}
    # a task whose rows are the identity spans everything: every set holding it has Q_S = I
    # (the symbolic form's shortcut for constant rows of full rank, in the identity metric)
    whole = [inertia_cholesky is None and J.shape == (n, n) and np.array_equal(J, np.eye(n)) for J in jacobians]
    projectors = []
    for drops in sorted_set_coefficients(np.asarray(priorities, dtype=float)):
        projector = np.eye(n)
        for members, c in drops:
            span = spans.get(members)
            if span is None:
                if any(whole[k] for k in members):
                    span = np.eye(n)
                else:
                    span = span_projector(np.vstack([rows[k] for k in members]), rank_tol)
                spans[members] = span
            projector -= c * span
        if inertia_cholesky is not None:
            # P = L (I - ...) L^-1 = R^-1 (I - ...) R
            projector = solve_triangular(inertia_cholesky, projector @ inertia_cholesky)
        projectors.append(projector)
    return projectors


def symbolic_generalized_projectors(
    jacobians: Sequence[ca.SX],
    priorities: Sequence[Sequence[Any]],
    inertia_cholesky: ca.SX | None = None,
    rank_tol: float = 1e-6,
) -> list[ca.SX]:
    """:func:`generalized_projectors` as CasADi expressions (``priorities`` a nested list).

    A task whose rows are constant and of full column rank (a posture task's identity) spans
    everything: every set holding it has ``Q_S = I`` without a Gram-Schmidt.
    """
    n = jacobians[0].shape[1]
    nt = len(jacobians)
    if inertia_cholesky is not None:
        low = inertia_cholesky.T  # L_chol with M = L_chol L_chol^T; rows J R^-1 = (L_chol^-1 J^T)^T
        rows = [solve_lower(low, J.T).T for J in jacobians]
    else:
        rows = list(jacobians)
    full = [
        bool(J.is_constant() and np.linalg.matrix_rank(np.asarray(ca.DM(J))) == n) and inertia_cholesky is None
        for J in jacobians
    ]
    spans = {}
    for members in task_sets(nt):
        if any(full[k] for k in members):
            spans[members] = ca.SX.eye(n)
        else:
            spans[members] = symbolic_span_projector(ca.vertcat(*[rows[k] for k in members]), rank_tol)
    projectors = []
    for i in range(nt):
        projector = ca.SX.eye(n)
        for members, span in spans.items():
            projector = projector - symbolic_set_coefficient(priorities[i], members) * span
        if inertia_cholesky is not None:
            projector = solve_lower(inertia_cholesky.T, projector @ inertia_cholesky, transpose=True)
        projectors.append(projector)
    return projectors


def pair_priority_matrix(pair_values: np.ndarray, n_tasks: int, activations: np.ndarray | None = None) -> np.ndarray:
    """``alpha[i, j]`` from one value per pair ``i < j`` (``alpha_ij``; ``alpha_ji = 1 - alpha_ij``).

    Pairs are ordered ``(0, 1), (0, 2), ..., (1, 2), ...``. ``activations`` gives ``alpha_ii``
    (0 = fully active, the default).
    """
    alpha = np.zeros((n_tasks, n_tasks))
    p = 0
    for i in range(n_tasks):
        for j in range(i + 1, n_tasks):
            alpha[i, j] = pair_values[p]
            alpha[j, i] = 1.0 - pair_values[p]
            p += 1
    if activations is not None:
        alpha[np.diag_indices(n_tasks)] = activations
    return alpha


def ranked_pair_values(levels: Sequence[Any]) -> list[Any]:
    """Pair values ``alpha_ij`` (``i < j``, in :func:`pair_priority_matrix`'s order) from one level
    ``r_k`` in (0, 1) per task: ``alpha_ij = r_j (1 - r_i) / (r_j (1 - r_i) + r_i (1 - r_j))``,
    i.e. ``sigmoid(logit r_j - logit r_i)`` (a Bradley-Terry ranking: the higher level dominates,
    ``alpha_ji = 1 - alpha_ij``, equal levels give 1/2). Plain arithmetic: numeric or symbolic."""
    n = len(levels)
    values = []
    for i in range(n):
        for j in range(i + 1, n):
            over, under = levels[j] * (1.0 - levels[i]), levels[i] * (1.0 - levels[j])
            values.append(over / (over + under))
    return values


def symbolic_pair_priority_matrix(pair_values: Any, n_tasks: int, activations: Any = None) -> list[list[Any]]:
    """:func:`pair_priority_matrix` of symbolic values, as a nested list ``alpha[i][j]``."""
    alpha: list[list[Any]] = [[0.0] * n_tasks for _ in range(n_tasks)]
    p = 0
    for i in range(n_tasks):
        for j in range(i + 1, n_tasks):
            alpha[i][j] = pair_values[p]
            alpha[j][i] = 1.0 - pair_values[p]
            p += 1
    if activations is not None:
        for i in range(n_tasks):
            alpha[i][i] = activations[i]
    return alpha
