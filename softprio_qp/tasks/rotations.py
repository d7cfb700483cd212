"""Rotation helpers of the frame tasks, numeric and symbolic side by side: ``log3``, a rotation
from its reference row, the cross-product matrix, the Jacobian and drift of a frame axis."""

from __future__ import annotations

from typing import overload

import casadi as ca
import numpy as np
import pinocchio as pin

from ..forms import is_casadi
from ..twins import Matrix, Twin


def symbolic_log3(rotation: ca.SX) -> ca.SX:
    """``log3`` of a symbolic rotation matrix: the rotation vector (3,) [rad], like ``pin.log3``.

    ``theta = atan2(|w|, (tr R - 1) / 2)`` with ``w`` the axial vector of ``(R - R^T) / 2``; the
    result is ``theta / sin(theta) w`` (its series ``1 + theta^2 / 6`` near 0). Accurate away
    from half turns, where ``w`` vanishes with the angle near pi.
    """
    r = rotation
    w = 0.5 * ca.vertcat(r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1])
    squared = ca.sumsqr(w)
    small = squared < 1e-16
    sine = ca.sqrt(ca.if_else(small, 1.0, squared))
    angle = ca.atan2(sine, 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0))
    return ca.if_else(small, 1.0 + squared / 6.0, angle / sine) * w


@overload
def log3(rotation: np.ndarray) -> np.ndarray: ...
@overload
def log3(rotation: ca.SX) -> ca.SX: ...
def log3(rotation: Matrix) -> Matrix:
    """The rotation vector (3,) [rad] of a rotation matrix, in its form: ``pin.log3`` numerically,
    :func:`symbolic_log3` symbolically."""
    if isinstance(rotation, ca.SX):
        return symbolic_log3(rotation)
    return np.asarray(pin.log3(np.asarray(rotation, dtype=float)), dtype=float)


@overload
def matrix3(values: np.ndarray) -> np.ndarray: ...
@overload
def matrix3(values: ca.SX) -> ca.SX: ...
def matrix3(values: Matrix) -> Matrix:
    """The 3 x 3 matrix of nine values in row-major order (a rotation kept as a reference row),
    in their form (CasADi reshapes column by column, so its reshape is transposed back)."""
    if isinstance(values, ca.SX):
        return ca.reshape(values, 3, 3).T
    return np.asarray(values, dtype=float).reshape(3, 3)


@overload
def skew(v: np.ndarray) -> np.ndarray: ...
@overload
def skew(v: ca.SX) -> ca.SX: ...
def skew(v: Matrix) -> Matrix:
    """The cross-product matrix ``[v]x`` (``[v]x w = v x w``), numeric or symbolic."""
    if is_casadi(v):
        return ca.vertcat(
            ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0)
        )  # fmt: skip
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def axis_jacobian(rotation: Twin, axis: np.ndarray, jac_angular: Twin) -> Twin:
    """The Jacobian of a frame axis in the world, ``v = R a``: ``A = -[v]x J_w`` (numeric or
    symbolic: one definition)."""
    v = rotation @ (ca.DM(axis) if is_casadi(rotation) else axis)
    rows: Twin = -skew(v) @ jac_angular
    return rows


def axis_drift(rotation: Twin, axis: np.ndarray, jac_angular: Twin, bias_angular: Twin, qd: Twin) -> Twin:
    """The drift of a frame axis ``v = R a`` (``vdd = A qdd + drift``):
    ``-[v]x (Jdot qd)_w + w x (w x v)``, ``w = J_w qd``."""
    v = rotation @ (ca.DM(axis) if is_casadi(rotation) else axis)
    w = jac_angular @ qd
    drift: Twin = -skew(v) @ bias_angular + skew(w) @ (skew(w) @ v)
    return drift
