"""The position of a frame's origin in the world."""

from __future__ import annotations

from typing import Any, cast

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..kinematics import Kinematics
from ..references import minimum_jerk_path
from ..symbolic import SymbolicKinematics
from .base import FrameTask


class FramePositionTask(FrameTask):
    """3-D position of a frame's origin in the world (end-effector or any link).

    ``A = J_p``, ``b = xdd* + Kd (xd* - J_p qd) + Kp (x* - x) - (Jdot qd)_p``.

    Args:
        frame: Frame name in the robot model.
        target: Goal position, shape (3,) [m].
        gains: ``kp``, ``kd``, ``duration``, ``name`` (:class:`FrameTask`).
    """

    dim = 3
    ref_size = 3

    def __init__(self, frame: str, target: np.ndarray, *args: Any, **gains: Any) -> None:
        super().__init__(frame, "position", *args, **gains)
        target = np.asarray(target, dtype=float)
        if target.shape != (3,):
            raise ShapeError(f"{self.name}: target must have 3 entries [m], got shape {target.shape}")
        if not np.all(np.isfinite(target)):
            raise ShapeError(f"{self.name}: target must be finite, got {target}")
        self.target = target

    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        start = kin.frame_position(self.frame_id).copy()
        return minimum_jerk_path(start, self.target - start, times, self.duration)

    @property
    def reference_path(self) -> np.ndarray:
        """The sampled position reference (T, 3) [m] of the last reset."""
        return self.ref[:, :3]

    def jacobian(self, kin: Kinematics) -> np.ndarray:
        return kin.frame_jacobian(self.frame_id)[:3]

    def drift(self, kin: Kinematics) -> np.ndarray:
        return kin.frame_bias_acceleration(self.frame_id)[:3]

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        return cast("np.ndarray", x_ref - kin.frame_position(self.frame_id))

    def symbolic_jacobian(self, skin: SymbolicKinematics) -> ca.SX:
        return skin.frame_jacobian(self.frame_id)[:3, :]

    def symbolic_drift(self, skin: SymbolicKinematics) -> ca.SX:
        return skin.frame_bias_acceleration(self.frame_id)[:3]

    def symbolic_error_to(self, skin: SymbolicKinematics, x_ref: ca.SX) -> ca.SX:
        return x_ref - skin.frame_position(self.frame_id)

    def error(self, kin: Kinematics) -> np.ndarray:
        return cast("np.ndarray", self.target - kin.frame_position(self.frame_id))
