"""The orientation of a frame in the world (a hand held level, a tool pointing along an axis)."""

from __future__ import annotations

from typing import Any, cast

import casadi as ca
import numpy as np
import pinocchio as pin

from ..errors import ShapeError
from ..kinematics import Kinematics
from ..references import minimum_jerk_path
from ..symbolic import SymbolicKinematics
from .base import FrameTask
from .rotations import symbolic_log3


class FrameOrientationTask(FrameTask):
    """3-D orientation of a frame: error ``log3(R* R^T)`` in the world frame [rad].

    ``A = J_w`` (the angular rows of the frame's Jacobian), ``b = wd* + Kd (w* - J_w qd) + Kp
    log3(R* R^T) - (Jdot qd)_w``. The reference rotates from the start about one fixed world axis,
    with the minimum-jerk phase; the reference value of a step is ``R*`` (9, row-major).

    Args:
        frame: Frame name in the robot model.
        rotation: Goal orientation, shape (3, 3).
        gains: ``kp``, ``kd``, ``duration``, ``name`` (:class:`FrameTask`).
    """

    dim = 3
    ref_size = 9

    def __init__(self, frame: str, rotation: np.ndarray, *args: Any, **gains: Any) -> None:
        super().__init__(frame, "orientation", *args, **gains)
        rotation = np.asarray(rotation, dtype=float)
        if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
            raise ShapeError(f"{self.name}: rotation must be a 3x3 rotation matrix")
        self.rotation = rotation

    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r0 = kin.frame_rotation(self.frame_id).copy()
        # about the world-frame axis from R0 to R*, along the minimum-jerk phase
        phi, w, wd = minimum_jerk_path(np.zeros(3), pin.log3(self.rotation @ r0.T), times, self.duration)
        return np.stack([(pin.exp3(angle) @ r0).ravel() for angle in phi]), w, wd

    def jacobian(self, kin: Kinematics) -> np.ndarray:
        return kin.frame_jacobian(self.frame_id)[3:]

    def drift(self, kin: Kinematics) -> np.ndarray:
        return kin.frame_bias_acceleration(self.frame_id)[3:]

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        return cast("np.ndarray", pin.log3(x_ref.reshape(3, 3) @ kin.frame_rotation(self.frame_id).T))

    def error(self, kin: Kinematics) -> np.ndarray:
        return cast("np.ndarray", pin.log3(self.rotation @ kin.frame_rotation(self.frame_id).T))

    def symbolic_jacobian(self, skin: SymbolicKinematics) -> ca.SX:
        return skin.frame_jacobian(self.frame_id)[3:, :]

    def symbolic_drift(self, skin: SymbolicKinematics) -> ca.SX:
        return skin.frame_bias_acceleration(self.frame_id)[3:]

    def symbolic_error_to(self, skin: SymbolicKinematics, x_ref: ca.SX) -> ca.SX:
        target = ca.reshape(x_ref, 3, 3).T  # row-major back to the matrix
        return symbolic_log3(target @ skin.frame_rotation(self.frame_id).T)
