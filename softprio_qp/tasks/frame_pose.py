"""The pose of a frame: position and orientation."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from ..errors import ShapeError
from ..kinematics import Kinematics
from ..references import minimum_jerk_path
from ..symbolic import SymbolicKinematics
from .base import FrameTask
from .rotations import symbolic_log3


class FramePoseTask(FrameTask):
    """6-D pose of a frame: position and orientation (error ``log3(R* R^T)``, world frame).

    The position follows a minimum-jerk path; the orientation rotates about a fixed world
    axis with the same phase. The reference value of a step is ``[x* (3), R* (9, row-major)]``.

    Args:
        frame: Frame name in the robot model.
        position: Goal position, shape (3,) [m].
        rotation: Goal orientation, shape (3, 3).
        gains: ``kp``, ``kd``, ``duration``, ``name`` (:class:`FrameTask`).
    """

    dim = 6
    ref_size = 12

    def __init__(self, frame: str, position: np.ndarray, rotation: np.ndarray, *args: Any, **gains: Any) -> None:
        super().__init__(frame, "pose", *args, **gains)
        position = np.asarray(position, dtype=float)
        rotation = np.asarray(rotation, dtype=float)
        if position.shape != (3,):
            raise ShapeError(f"{self.name}: position must have 3 entries [m], got shape {position.shape}")
        if rotation.shape != (3, 3) or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
            raise ShapeError(f"{self.name}: rotation must be a 3x3 rotation matrix")
        self.position = position
        self.rotation = rotation

    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p0 = kin.frame_position(self.frame_id).copy()
        r0 = kin.frame_rotation(self.frame_id).copy()
        p, pd, pdd = minimum_jerk_path(p0, self.position - p0, times, self.duration)
        # the rotation turns about the world-frame axis from R0 to R* along the same phase
        phi, w, wd = minimum_jerk_path(np.zeros(3), pin.log3(self.rotation @ r0.T), times, self.duration)
        rotations = np.stack([(pin.exp3(angle) @ r0).ravel() for angle in phi])
        x, xd, xdd = np.hstack([p, rotations]), np.hstack([pd, w]), np.hstack([pdd, wd])
        return x, xd, xdd

    def jacobian(self, kin: Kinematics) -> np.ndarray:
        return kin.frame_jacobian(self.frame_id)

    def drift(self, kin: Kinematics) -> np.ndarray:
        return kin.frame_bias_acceleration(self.frame_id)

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        err = np.empty(6)
        err[:3] = x_ref[:3] - kin.frame_position(self.frame_id)
        err[3:] = pin.log3(x_ref[3:].reshape(3, 3) @ kin.frame_rotation(self.frame_id).T)
        return err

    def symbolic_jacobian(self, skin: SymbolicKinematics) -> ca.SX:
        return skin.frame_jacobian(self.frame_id)

    def symbolic_drift(self, skin: SymbolicKinematics) -> ca.SX:
        return skin.frame_bias_acceleration(self.frame_id)

    def symbolic_error_to(self, skin: SymbolicKinematics, x_ref: ca.SX) -> ca.SX:
        target = ca.reshape(x_ref[3:], 3, 3).T  # row-major back to the matrix
        return ca.vertcat(
            x_ref[:3] - skin.frame_position(self.frame_id),
            symbolic_log3(target @ skin.frame_rotation(self.frame_id).T),
        )

    def error(self, kin: Kinematics) -> np.ndarray:
        err = np.empty(6)
        err[:3] = self.position - kin.frame_position(self.frame_id)
        err[3:] = pin.log3(self.rotation @ kin.frame_rotation(self.frame_id).T)
        return err
