"""The position of a frame's origin in the world."""

from __future__ import annotations

from typing import TypeVar

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..references import Toward
from ..twins import StepKinematics
from .base import Task

M = TypeVar("M", np.ndarray, ca.SX)


class FramePositionTask(Task):
    """3-D position of a frame's origin in the world (end-effector or any link).

    ``e = x* - x``, ``A = J_p``, the drift ``(Jdot qd)_p``; the reference goes from the start
    along the minimum-jerk path to ``target`` over ``duration``.

    Args:
        frame: Frame name in the robot model.
        target: Goal position, shape (3,) [m].
        kp, kd: Gains (:class:`~softprio_qp.tasks.Task`; ``kp`` 10 by default).
        duration: Time to reach the target [s]; ``None`` for a step.
        name: Label (``"<frame> position"`` by default).
    """

    dim = 3

    def __init__(
        self,
        frame: str,
        target: np.ndarray,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        duration: float | None = None,
        name: str | None = None,
    ) -> None:
        label = name or f"{frame} position"
        target = np.asarray(target, dtype=float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ShapeError(f"{label}: target must have 3 entries [m], all finite, got {target}")
        super().__init__(Toward(target, "vector", duration), kp, kd, name=label, frame=frame)

    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> M:
        error: M = x_ref - kin.frame_position(self.frame_id)
        return error

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        return kin.frame_jacobian(self.frame_id)[:3, :]

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> M:
        return kin.frame_bias_acceleration(self.frame_id)[:3]
