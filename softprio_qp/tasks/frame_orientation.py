"""The orientation of a frame in the world (a hand held level, a tool pointing along an axis)."""

from __future__ import annotations

from typing import TypeVar

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..references import Toward
from ..twins import StepKinematics
from .base import Task
from .rotations import log3, matrix3

M = TypeVar("M", np.ndarray, ca.SX)


def check_rotation(rotation: np.ndarray, label: str) -> np.ndarray:
    """``rotation`` as a 3 x 3 rotation matrix, or a :class:`ShapeError` naming ``label``."""
    rotation = np.asarray(rotation, dtype=float)
    if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
        raise ShapeError(f"{label}: rotation must be a 3x3 rotation matrix")
    return rotation


class FrameOrientationTask(Task):
    """3-D orientation of a frame: error ``log3(R* R^T)`` in the world frame [rad].

    ``A = J_w`` (the angular rows of the frame's Jacobian), the drift ``(Jdot qd)_w``. The
    reference rotates from the start about one fixed world axis, with the minimum-jerk phase; the
    reference value of a step is ``R*`` (9, row-major).

    Args:
        frame: Frame name in the robot model.
        rotation: Goal orientation, shape (3, 3).
        kp, kd, duration, name: As for :class:`~softprio_qp.tasks.FramePositionTask`.
    """

    dim = 3

    def __init__(
        self,
        frame: str,
        rotation: np.ndarray,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        duration: float | None = None,
        name: str | None = None,
    ) -> None:
        label = name or f"{frame} orientation"
        rotation = check_rotation(rotation, label)
        super().__init__(Toward(rotation, "rotation", duration), kp, kd, name=label, frame=frame)

    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> M:
        error: M = log3(matrix3(x_ref) @ kin.frame_rotation(self.frame_id).T)
        return error

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        return kin.frame_jacobian(self.frame_id)[3:, :]

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> M:
        return kin.frame_bias_acceleration(self.frame_id)[3:]
