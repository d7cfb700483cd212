"""Unrolled dense linear algebra in CasADi for the small matrices of a control step: Cholesky
factors and solves, symmetric products, the smallest eigenvalue by Jacobi rotations."""

from __future__ import annotations

import casadi as ca

__all__ = [
    "cholesky_lower", "cholesky_solve", "smallest_eigenvalue", "solve_factored", "solve_lower", "symmetric_product",
]  # fmt: skip


def cholesky_lower(matrix: ca.SX) -> ca.SX:
    """Lower Cholesky factor ``L`` of a symmetric positive definite ``matrix = L L^T``, unrolled
    column by column (each column one product of the ones before, built in CasADi's core)."""
    n = matrix.shape[0]
    done = ca.SX(n, 0)  # the columns so far
    for j in range(n):
        row = done[j, :]
        d = ca.sqrt(matrix[j, j] - row @ row.T)
        below = (matrix[j + 1 :, j] - done[j + 1 :, :] @ row.T) / d
        done = ca.horzcat(done, ca.vertcat(ca.SX(j, 1), d, below))
    return done


def symmetric_product(left: ca.SX, right: ca.SX) -> ca.SX:
    """``left @ right`` when the product is known to be symmetric (``P X P^T``, ``U C U^T``,
    ``M M``): its upper triangle computed once and mirrored, about half the arithmetic."""
    n = left.shape[0]
    product = ca.SX.zeros(n, n)
    for a in range(n):
        row = left[a, :]
        for b in range(a, n):
            entry = ca.dot(row.T, right[:, b])
            product[a, b] = entry
            if b != a:
                product[b, a] = entry
    return product


def solve_lower(low: ca.SX, rhs: ca.SX, transpose: bool = False) -> ca.SX:
    """``L^-1 rhs`` (or ``L^-T rhs``) for a lower triangular ``L``, by substitution, a row of
    every column at a time."""
    n = low.shape[0]
    rows: list[ca.SX] = [ca.SX()] * n
    for i in range(n - 1, -1, -1) if transpose else range(n):
        s = rhs[i, :]
        if transpose and i + 1 < n:
            s = s - low[i + 1 :, i].T @ ca.vertcat(*rows[i + 1 :])
        elif not transpose and i:
            s = s - low[i, :i] @ ca.vertcat(*rows[:i])
        rows[i] = s / low[i, i]
    return ca.vertcat(*rows)


def solve_factored(low: ca.SX, rhs: ca.SX) -> ca.SX:
    """``(L L^T)^-1 rhs`` from the lower Cholesky factor ``L``: two substitutions."""
    return solve_lower(low, solve_lower(low, rhs), transpose=True)


def cholesky_solve(matrix: ca.SX, rhs: ca.SX) -> ca.SX:
    """``matrix^-1 rhs`` for a symmetric positive definite ``matrix`` by an unrolled Cholesky."""
    return solve_factored(cholesky_lower(matrix), rhs)


def smallest_eigenvalue(matrix: ca.SX, sweeps: int | None = None) -> ca.SX:
    """Smallest eigenvalue of a symmetric ``matrix`` by cyclic Jacobi rotations, unrolled.

    Each rotation zeroes one off-diagonal entry (Golub & Van Loan, alg. 8.5.2, the smaller
    rotation angle); the off-diagonal mass falls quadratically, so a few sweeps reach machine
    precision on the small matrices of a control step (``sweeps``: 6, 8 beyond 4 x 4, 10 beyond
    8 x 8). The result is the smallest diagonal entry after the sweeps.
    """
    n = matrix.shape[0]
    if sweeps is None:
        sweeps = 6 if n <= 4 else (8 if n <= 8 else 10)
    a = [[matrix[i, j] for j in range(n)] for i in range(n)]
    for _ in range(sweeps):
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = a[p][q]
                zero = ca.fabs(apq) < 1e-300
                tau = (a[q][q] - a[p][p]) / (2 * ca.if_else(zero, 1.0, apq))
                t = ca.if_else(zero, 0.0, ca.sign(tau) / (ca.fabs(tau) + ca.sqrt(1 + tau * tau)))
                t = ca.if_else(tau == 0, ca.if_else(zero, 0.0, 1.0), t)
                c = 1 / ca.sqrt(1 + t * t)
                s = t * c
                for k in range(n):  # columns p, q of A J
                    akp, akq = a[k][p], a[k][q]
                    a[k][p] = c * akp - s * akq
                    a[k][q] = s * akp + c * akq
                for k in range(n):  # rows p, q of J^T (A J)
                    apk, aqk = a[p][k], a[q][k]
                    a[p][k] = c * apk - s * aqk
                    a[q][k] = s * apk + c * aqk
    smallest = a[0][0]
    for i in range(1, n):
        smallest = ca.fmin(smallest, a[i][i])
    return smallest
