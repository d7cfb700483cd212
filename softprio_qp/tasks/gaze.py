"""A frame's axis pointing at a point (a head looking at a hand)."""

from __future__ import annotations

from typing import TypeVar, overload

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..forms import is_casadi
from ..references import FramePath, Reference
from ..twins import Matrix, StepKinematics
from .base import Task
from .rotations import axis_drift, axis_jacobian

M = TypeVar("M", np.ndarray, ca.SX)


@overload
def gaze_error(point: np.ndarray, origin: np.ndarray, rotation: np.ndarray, axis: np.ndarray) -> np.ndarray: ...
@overload
def gaze_error(point: ca.SX, origin: ca.SX, rotation: ca.SX, axis: np.ndarray) -> ca.SX: ...
def gaze_error(point: Matrix, origin: Matrix, rotation: Matrix, axis: np.ndarray) -> Matrix:
    """Unit direction from ``origin`` to ``point`` minus the frame axis ``R a`` in the world."""
    symbolic = is_casadi(origin) or is_casadi(point)
    d = point - origin
    u = d / (ca.norm_2(d) if symbolic else np.linalg.norm(d))
    return u - rotation @ (ca.DM(axis) if symbolic else axis)


class GazeTask(Task):
    """A frame's axis pointing at a point: a head looking at where a hand is going.

    The error is ``u - R a``: the unit direction ``u`` from the frame's origin to the point minus
    the frame axis ``a`` in the world (3 rows, rank 2: turning about the gaze line does not
    change it). The rows are those of the axis ``v = R a`` (:func:`~softprio_qp.tasks.rotations.axis_jacobian`).
    The point follows the minimum-jerk path from ``follow``'s initial position to ``target``
    over ``duration`` (the path a position task on ``follow`` with the same target and duration
    tracks), or stays at ``target`` when ``follow`` is ``None``. The direction's reference rates
    are zero: the PD law damps the axis' motion, and ``u`` is recomputed every step from the
    current origin (its change with the origin's motion is not differentiated).

    Args:
        frame: The looking frame (e.g. ``"head"``).
        axis: Its gaze axis in its own frame, shape (3,) (normalised).
        target: The point looked at in the end, shape (3,) [m].
        follow: A frame whose initial position the point starts from, or ``None``.
        kp, kd, duration, name: As for :class:`~softprio_qp.tasks.FramePositionTask`.
    """

    dim = 3
    constants = ("axis",)

    def __init__(
        self,
        frame: str,
        axis: np.ndarray,
        target: np.ndarray,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        follow: str | None = None,
        duration: float | None = None,
        name: str | None = None,
    ) -> None:
        label = name or f"{frame} gaze"
        axis = np.asarray(axis, dtype=float)
        target = np.asarray(target, dtype=float)
        if axis.shape != (3,) or not np.linalg.norm(axis) > 0:
            raise ShapeError(f"{label}: axis must be a non-zero 3-vector, got {axis}")
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ShapeError(f"{label}: target must have 3 entries [m], all finite, got {target}")
        self.axis = axis / np.linalg.norm(axis)
        reference = Reference(target) if follow is None else FramePath(follow, target, duration)
        super().__init__(reference, kp, kd, name=label, frame=frame)

    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> M:
        return gaze_error(x_ref, kin.frame_position(self.frame_id), kin.frame_rotation(self.frame_id), self.axis)

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        return axis_jacobian(kin.frame_rotation(self.frame_id), self.axis, kin.frame_jacobian(self.frame_id)[3:, :])

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> M:
        fid = self.frame_id
        jac, bias = kin.frame_jacobian(fid)[3:, :], kin.frame_bias_acceleration(fid)[3:]
        return axis_drift(kin.frame_rotation(fid), self.axis, jac, bias, kin.qd)
