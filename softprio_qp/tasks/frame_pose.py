"""The pose of a frame: position and orientation."""

from __future__ import annotations

from typing import TypeVar

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..forms import stack
from ..references import Toward
from ..twins import StepKinematics
from .base import Task
from .frame_orientation import check_rotation
from .rotations import log3, matrix3

M = TypeVar("M", np.ndarray, ca.SX)


class FramePoseTask(Task):
    """6-D pose of a frame: position and orientation (error ``[x* - x, log3(R* R^T)]``, world frame).

    The position follows a minimum-jerk path; the orientation rotates about a fixed world axis
    with the same phase. The reference value of a step is ``[x* (3), R* (9, row-major)]``.

    Args:
        frame: Frame name in the robot model.
        position: Goal position, shape (3,) [m].
        rotation: Goal orientation, shape (3, 3).
        kp, kd, duration, name: As for :class:`~softprio_qp.tasks.FramePositionTask`.
    """

    dim = 6

    def __init__(
        self,
        frame: str,
        position: np.ndarray,
        rotation: np.ndarray,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        duration: float | None = None,
        name: str | None = None,
    ) -> None:
        label = name or f"{frame} pose"
        position = np.asarray(position, dtype=float)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise ShapeError(f"{label}: position must have 3 entries [m], all finite, got {position}")
        target = np.concatenate([position, check_rotation(rotation, label).ravel()])
        super().__init__(Toward(target, "pose", duration), kp, kd, name=label, frame=frame)

    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> M:
        position = x_ref[:3] - kin.frame_position(self.frame_id)
        error: M = stack(position, log3(matrix3(x_ref[3:]) @ kin.frame_rotation(self.frame_id).T))
        return error

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        return kin.frame_jacobian(self.frame_id)

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> M:
        return kin.frame_bias_acceleration(self.frame_id)
