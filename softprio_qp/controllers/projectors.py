"""Generalized projectors of the GHC (Liu, Tan, Padois 2016; SPEC section 2), in both forms.

For task ``i`` with priorities ``alpha_ij`` (how strictly task ``j`` dominates task ``i``;
``alpha_ii`` deactivates task ``i`` itself), sort the tasks by ``alpha_ij`` in decreasing order
(ties by task index), orthonormalise their rows in that order (Gram-Schmidt, dropping a
row whose residual is at most ``rank_tol`` times its own norm) into ``U``, give each row the
weight of its task (``A~``), and

    P_i = I - U^T A~ U.

A task whose rows span the whole space (a posture task's identity rows: :func:`spans_everything`)
ends the orthonormalisation: every direction the tasks above it left gets its weight ``a_F``.
With ``a_F`` the largest weight of such a task (0 when there is none) and ``U`` from the other
tasks alone, the same projector reads

    P_i = (1 - a_F) I - U^T max(A~ - a_F, 0) U,

which is the form both the numeric and the symbolic code compute: rows of the tasks below the
first spanning one get a zero coefficient, and the spanning tasks' ``n`` rows are never
orthonormalised. With all priorities in {0, 1} this is the ordinary null-space projector of the
strictly higher tasks; it is continuous in the priorities across ties (a tie's rows enter with
equal weights in either order).

The symbolic form (for the compiled engine) cannot branch on the order: it finds each task's
rank among the others by comparisons, gathers the rows rank by rank (each task's rows padded to
the longest with zero rows, which the rank rule drops) and orthonormalises them in that order,
so it is written for any number of tasks. Past a few tasks it is written as loops (a sparse
gather product, folds of one Gram-Schmidt step, one weighted product): unrolled, a dozen tasks
made a megabyte of machine code per call (``docs/speed.md``).

The dynamically consistent variant works in the metric of ``M^-1 = L L^T``: it orthonormalises
``J L`` and maps back, ``P_i = L (...) L^-1``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
from scipy.linalg import solve_triangular

from ..symbolic_linalg import solve_lower
from ..twins import Matrix, Scalar


def spans_everything(jacobian: Matrix | ca.DM) -> bool:
    """Whether a task's rows span the whole space whatever the state: numerically the identity
    (a posture task), symbolically a constant matrix of full column rank."""
    if isinstance(jacobian, (ca.SX, ca.DM)):
        n = jacobian.shape[1]
        constant = bool(jacobian.is_constant())
        return constant and int(np.linalg.matrix_rank(np.asarray(ca.DM(jacobian)))) == n
    n = jacobian.shape[1]
    return jacobian.shape == (n, n) and bool(np.array_equal(jacobian, np.eye(n)))


def orthonormalised(rows: Sequence[np.ndarray], rank_tol: float, limit: int) -> tuple[np.ndarray, list[int]]:
    """Gram-Schmidt of ``rows`` in order, with the rank rule: the basis (k, n) and, for each basis
    vector, the index of the row it came from (at most ``limit`` vectors).

    Each row is projected off the basis so far as a whole, twice (classical Gram-Schmidt with
    one reorthogonalisation, "twice is enough": Giraud, Langou and Rozloznik 2005): the same
    span and vectors as modified Gram-Schmidt up to rounding, in four matrix-vector products
    per row instead of a Python loop over the basis (2.6x faster on icub-table's ghc). The
    generated step's kernel (``ghc_kernel.c``) is modified Gram-Schmidt; the two agree to
    rounding."""
    n = len(rows[0]) if len(rows) else 0
    basis = np.zeros((min(limit, len(rows)), n))
    origin: list[int] = []
    for k, row in enumerate(rows):
        norm = math.sqrt(float(row @ row))
        done = basis[: len(origin)]
        v = np.array(row, dtype=float)
        for _ in range(2):
            v -= (done @ v) @ done
        residual = math.sqrt(float(v @ v))
        if norm > 0.0 and residual > rank_tol * norm:
            basis[len(origin)] = v / residual
            origin.append(k)
            if len(origin) == limit:
                break
    return basis[: len(origin)].copy(), origin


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
    full = [spans_everything(J) for J in jacobians]
    if inertia_cholesky is not None:
        # rows J L with L = R^-1:  (J R^-1)^T = R^-T J^T
        rows = [solve_triangular(inertia_cholesky, J.T, trans="T").T for J in jacobians]
    else:
        rows = list(jacobians)
    alpha = np.asarray(priorities, dtype=float)
    projectors = []
    done: dict[tuple[int, ...], tuple[np.ndarray, list[int], list[int]]] = {}  # one Gram-Schmidt per order
    for i in range(len(jacobians)):
        weights = alpha[i]
        a_full = max([float(weights[j]) for j in range(len(rows)) if full[j]], default=0.0)
        order = tuple(sorted((j for j in range(len(rows)) if not full[j]), key=lambda j: (-weights[j], j)))
        if order not in done:
            stacked = [row for j in order for row in rows[j]]
            owner = [j for j in order for _ in range(rows[j].shape[0])]
            done[order] = (*orthonormalised(stacked, rank_tol, n), owner)
        basis, origin, owner = done[order]
        coefficients = np.array([max(float(weights[owner[k]]) - a_full, 0.0) for k in origin])
        projector = (1.0 - a_full) * np.eye(n)
        if len(origin):
            projector -= basis.T @ (coefficients[:, None] * basis)
        if inertia_cholesky is not None:
            # P = L (...) L^-1 = R^-1 (...) R
            projector = solve_triangular(inertia_cholesky, projector @ inertia_cholesky)
        projectors.append(projector)
    return projectors


def symbolic_orthonormalised(basis: Sequence[ca.SX], rows: Sequence[ca.SX], rank_tol: float) -> list[ca.SX]:
    """The new basis vectors of ``rows`` (columns (n, 1)) orthonormalised against ``basis`` and
    each other, in order, by modified Gram-Schmidt with the rank rule of :func:`orthonormalised`:
    a dependent row gives a zero vector (symbolic code cannot drop it). The steps of
    :func:`_gram_schmidt_step_function`, inlined."""
    if not rows:
        return []
    n = rows[0].shape[0]
    before = ca.horzcat(*basis) if basis else ca.SX(n, 0)
    step = _gram_schmidt_step_function(n, len(basis), len(rows), rank_tol)
    units = ca.DM.eye(len(rows))
    block = ca.SX.zeros(n, len(rows))
    for c, row in enumerate(rows):
        block = step(block, row, units[:, c], before)
    return [block[:, c] for c in range(len(rows))]


def _symbolic_ranks(weights: ca.SX) -> list[list[ca.SX]]:
    """For each entry of ``weights``, its 0/1 indicators of holding rank 0, 1, ... in decreasing
    weight (ties by index), as symbolic expressions."""
    count = weights.shape[0]
    indicators = []
    for j in range(count):
        rank: ca.SX | float = 0.0
        for k in range(count):
            if k != j:
                above = weights[k] > weights[j] if k > j else weights[k] >= weights[j]
                rank = rank + ca.if_else(above, 1.0, 0.0)
        indicators.append([ca.if_else(rank == r, 1.0, 0.0) for r in range(count)])
    return indicators


def _rank_selection_function(heights: Sequence[int]) -> ca.Function:
    """``(weights, a_F) -> (S, c)``: the 0/1 matrix ``S`` (sum heights, tasks x max height) that
    gathers the rows rank by rank (``rows @ S``: rank ``r``'s task's rows in columns ``r h .. r h
    + h_j``, zero columns below a shorter task) and each column's coefficient ``max(w - a_F, 0)``."""
    weights = ca.SX.sym("weights", len(heights))
    a_full = ca.SX.sym("a_full")
    offsets = np.concatenate([[0], np.cumsum(heights)]).astype(int)
    height = max(heights)
    indicators = _symbolic_ranks(weights) if len(heights) > 1 else [[ca.SX(1.0)]]
    selection = ca.SX(int(offsets[-1]), len(heights) * height)
    coefficients = []
    for r in range(len(heights)):  # the task of rank r: its rows and its weight
        weight: ca.SX | float = 0.0
        for j in range(len(heights)):
            weight = weight + indicators[j][r] * weights[j]
            for k in range(heights[j]):
                selection[int(offsets[j]) + k, r * height + k] = indicators[j][r]
        coefficients += [ca.fmax(weight - a_full, 0.0)] * height
    return ca.Function("softprio_ghc_ranks", [weights, a_full], [selection, ca.vertcat(*coefficients)])


#: Gathered rows orthonormalised per loop (:func:`_orthonormalised_columns`).
GRAM_SCHMIDT_BLOCK = 6


def _gram_schmidt_step_function(n: int, done: int, width: int, rank_tol: float) -> ca.Function:
    """``(U, v, e, D) -> U + u e^T``: ``v`` orthonormalised against the ``done`` columns of ``D``
    and then the columns of ``U`` (n, width), in order (modified Gram-Schmidt; columns not yet
    filled are zero and change nothing), with the rank rule of :func:`orthonormalised` (a
    dependent ``v`` gives ``u = 0``), written into the column of ``U`` that the unit vector ``e``
    selects. One step of a loop over a block of rows."""
    block = ca.SX.sym("block", n, width)
    row = ca.SX.sym("row", n)
    unit = ca.SX.sym("unit", width)
    before = ca.SX.sym("before", n, done)
    v = row
    for c in range(done):
        v = v - ca.dot(before[:, c], v) * before[:, c]
    for c in range(width):
        v = v - ca.dot(block[:, c], v) * block[:, c]
    residual = ca.norm_2(v)
    keep = residual > rank_tol * ca.norm_2(row)
    u = ca.if_else(keep, v / ca.if_else(keep, residual, 1.0), ca.SX.zeros(n))
    return ca.Function("softprio_ghc_gram_schmidt", [block, row, unit, before], [block + u @ unit.T])


def gram_schmidt_loop(before: ca.MX, columns: ca.MX, rank_tol: float) -> ca.MX:
    """The columns of ``columns`` (n, k) orthonormalised against the orthonormal (or zero)
    columns of ``before`` (n, m) and each other, in order, as :func:`symbolic_orthonormalised`
    (a dependent one gives a zero column): a ``fold`` of the Gram-Schmidt step, a loop in the
    generated code."""
    n, k = columns.shape
    step = _gram_schmidt_step_function(n, int(before.shape[1]), k, rank_tol).fold(k)
    result: ca.MX = step(ca.MX.zeros(n, k), columns, ca.DM.eye(k), before)
    return result


@functools.lru_cache(maxsize=64)
def rows_into_basis_function(n: int, height: int, width: int, first: int, rank_tol: float) -> ca.Function:
    """``(U, A) -> U'``: the rows of ``A`` (height, n) orthonormalised against the columns
    ``0 .. first`` of ``U`` (n, width; orthonormal or zero) and each other, in order
    (:func:`symbolic_orthonormalised`'s rank rule: a dependent row gives a zero column), written
    into columns ``first ..``: how a strict hierarchy's symbolic levels hold the rows above.
    Never inlined, its Gram-Schmidt steps a loop (:func:`gram_schmidt_loop`)."""
    U, A = ca.MX.sym("U", n, width), ca.MX.sym("A", height, n)
    new = gram_schmidt_loop(U[:, :first], A.T, rank_tol)
    columns = ca.horzcat(U[:, :first], new, U[:, first + height :])
    return ca.Function(f"softprio_rows_into_basis_{first}", [U, A], [columns], {"never_inline": True})


def _orthonormalised_columns(rows: ca.SX | ca.MX, rank_tol: float) -> ca.SX | ca.MX:
    """The columns of ``rows`` (n, k) orthonormalised in order, as :func:`symbolic_orthonormalised`
    (a dependent one gives a zero column), by blocks of :data:`GRAM_SCHMIDT_BLOCK` columns, each
    orthonormalised against the blocks before it, one step per column. ``rows`` of ``ca.MX``: a
    ``fold`` of the step over each block (a loop in the generated code); of ``ca.SX``: the steps
    inlined one after the other (straight-line code, the work against still-empty columns
    simplified away)."""
    n, k = rows.shape
    blocks: list[Any] = []  # of the kind of ``rows`` (CasADi's SX and MX do not mix)
    for first in range(0, k, GRAM_SCHMIDT_BLOCK):
        width = min(GRAM_SCHMIDT_BLOCK, k - first)
        if isinstance(rows, ca.MX):
            before_mx = ca.horzcat(*blocks) if blocks else ca.MX(n, 0)
            blocks.append(gram_schmidt_loop(before_mx, rows[:, first : first + width], rank_tol))
        else:
            before = ca.horzcat(*blocks) if blocks else ca.SX(n, 0)
            done = [before[:, c] for c in range(before.shape[1])]
            columns = rows[:, first : first + width]
            new = symbolic_orthonormalised(done, [columns[:, c] for c in range(width)], rank_tol)
            blocks.append(ca.horzcat(*new))
    result: ca.SX | ca.MX = ca.horzcat(*blocks)
    return result


def _sorted_projector_function(n: int, heights: Sequence[int], rank_tol: float) -> ca.Function:
    """``(rows, weights, a_F) -> (1 - a_F) I - U^T max(A~ - a_F, 0) U`` as one CasADi function
    (called once per task, never inlined: its code is written once). ``rows`` (n, sum heights)
    holds each task's rows as columns, ``weights`` one weight per task.

    The gather is one (sparse) matrix product, the orthonormalisation blocks of Gram-Schmidt steps
    (:func:`_orthonormalised_columns`), the weighted sum one product. Past one block of rows
    they are written as loops (CasADi ``MX``: its products and folds are loops in the generated
    code): at a dozen tasks the unrolled form was 1.2 MB of machine code per call, and a control
    step streamed its instructions from L3 (``docs/speed.md``); the loops run 3.2x faster there.
    Within one block (the arms' two or three tasks) the same steps are unrolled (``SX``), which
    is faster at that size."""
    kind: Any = ca.MX if len(heights) * max(heights) > GRAM_SCHMIDT_BLOCK else ca.SX  # SX or MX
    rows = kind.sym("rows", n, int(sum(heights)))
    weights = kind.sym("weights", len(heights))
    a_full = kind.sym("a_full")
    selection, coefficients = _rank_selection_function(heights)(weights, a_full)
    gathered = ca.mtimes(rows, selection)  # (n, tasks x max height): the rows rank by rank
    basis = _orthonormalised_columns(gathered, rank_tol)  # U^T
    weighted = basis * ca.repmat(coefficients.T, n, 1)
    projector = (1.0 - a_full) * kind.eye(n) - ca.mtimes(weighted, basis.T)
    return ca.Function("softprio_ghc_projector", [rows, weights, a_full], [projector], {"never_inline": True})


def symbolic_generalized_projectors(
    jacobians: Sequence[ca.SX],
    priorities: Sequence[Sequence[ca.SX | float]],
    inertia_cholesky: ca.SX | None = None,
    rank_tol: float = 1e-6,
) -> list[ca.SX]:
    """:func:`generalized_projectors` as CasADi expressions (``priorities`` a nested list), for
    any number of tasks: the order is found by comparisons (see the module note)."""
    n = jacobians[0].shape[1]
    full = [spans_everything(J) for J in jacobians]
    if inertia_cholesky is not None:
        low = inertia_cholesky.T  # L_chol with M = L_chol L_chol^T; rows J R^-1 = (L_chol^-1 J^T)^T
        rows = [solve_lower(low, J.T).T for J in jacobians]
    else:
        rows = [ca.SX(J) for J in jacobians]
    members = [j for j in range(len(rows)) if not full[j]]
    function = None
    if members:
        function = _sorted_projector_function(n, [rows[j].shape[0] for j in members], rank_tol)
        columns = ca.horzcat(*[rows[j].T for j in members])
    projectors = []
    for i in range(len(jacobians)):
        weights = [ca.SX(w) for w in priorities[i]]
        a_full: ca.SX | float = 0.0
        for j in range(len(rows)):
            if full[j]:
                a_full = ca.fmax(a_full, weights[j])
        if function is None:
            projector = (1.0 - a_full) * ca.SX.eye(n)
        else:
            projector = function(columns, ca.vertcat(*[weights[j] for j in members]), a_full)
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


def ranked_pair_values(levels: Sequence[Scalar]) -> list[Scalar]:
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


def symbolic_pair_priority_matrix(
    pair_values: ca.SX | Sequence[ca.SX], n_tasks: int, activations: ca.SX | None = None
) -> list[list[ca.SX | float]]:
    """:func:`pair_priority_matrix` of symbolic values, as a nested list ``alpha[i][j]``."""
    alpha: list[list[ca.SX | float]] = [[0.0] * n_tasks for _ in range(n_tasks)]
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
