"""Orthonormal bases of a strict hierarchy's null spaces, in both forms.

Level ``k`` of a strict hierarchy moves ``qdd = x_k + Z_k z`` with the columns of ``Z_k`` an
orthonormal basis of the null space of every row above it. Both forms start from the rows
above, orthonormalised in order by the projectors' modified Gram-Schmidt with its rank rule
(:func:`~.projectors.orthonormalised`: a row that depends on the ones before it is dropped),
``U`` (r, nv); the null space is the orthogonal complement of its rows, whatever the rank of the
rows above: at a singular state (an arm stretched out, as kuka-table starts) the levels below get
the directions the singularity frees, as a pseudo-inverse hierarchy gives them.

The numeric form takes ``Z_k`` as the last ``nv - r`` columns of the complete QR of ``U^T``
(LAPACK's Householder; of the rows themselves when none is dropped, one QR in all), so
``Z_k`` (nv, d_k) has full column rank and each level's QP has
``d_k`` variables. The symbolic form cannot change a QP's size with the state, so it writes the
same level over ``y`` in R^nv with ``qdd = x_k + N_k y`` and ``N_k = Z_k Z_k^T = I - U^T U``:
``y = Z_k z + y_perp``, where ``y_perp`` enters no constraint and only the regularisation, so it
is 0 at the optimum and ``z`` solves the numeric QP; DAQP's dual problem (``C H^-1 C^T``) is the
reduced one.
"""

from __future__ import annotations

from typing import overload

import casadi as ca
import numpy as np

from .projectors import orthonormalised


def null_basis(rows: np.ndarray, rank_tol: float) -> np.ndarray:
    """An orthonormal basis (nv, d) of the null space of ``rows`` (m, nv) (numeric).

    When the rows are independent by the rank rule (each row's distance from the span of the
    ones before it, ``|R_kk|`` of the QR of ``rows^T``, above ``rank_tol`` times its norm: the
    Gram-Schmidt residual, so no row would be dropped), one complete QR of ``rows^T`` gives the
    basis; otherwise the rows are orthonormalised in order first and the dependent ones dropped.
    Both give the same null space up to rounding."""
    m, nv = rows.shape
    if m == 0:
        return np.eye(nv)
    if m <= nv:
        q, r = np.linalg.qr(rows.T, mode="complete")
        if np.all(np.abs(np.diag(r)) > rank_tol * np.linalg.norm(rows, axis=1)):
            return np.ascontiguousarray(q[:, m:])
    basis = orthonormalised(list(rows), rank_tol, nv)[0]
    rank = basis.shape[0]
    if rank == nv:
        return np.zeros((nv, 0))
    return np.ascontiguousarray(np.linalg.qr(basis.T, mode="complete")[0][:, rank:])


@overload
def symbolic_null_projector(row_basis: ca.SX) -> ca.SX: ...
@overload
def symbolic_null_projector(row_basis: ca.MX) -> ca.MX: ...
def symbolic_null_projector(row_basis: ca.SX | ca.MX) -> ca.SX | ca.MX:
    """``N = I - U^T U`` (nv, nv), ``Z Z^T`` of :func:`null_basis`, from the rows above already
    orthonormalised: ``row_basis`` (nv, r) holds them as columns, zero ones for dropped rows
    (symbolic, SX or MX)."""
    nv = row_basis.shape[0]
    if isinstance(row_basis, ca.MX):
        return ca.MX.eye(nv) - ca.mtimes(row_basis, row_basis.T)
    return ca.SX.eye(nv) - ca.mtimes(row_basis, row_basis.T)
