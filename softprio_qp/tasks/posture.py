"""Every joint to a posture."""

from __future__ import annotations

from typing import TypeVar

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..references import Toward
from ..twins import StepKinematics
from .base import Task

M = TypeVar("M", np.ndarray, ca.SX)


class PostureTask(Task):
    """Joint posture: ``A = I``, the error ``q_ref (-) q`` of the joint angles, wrapped for
    continuous joints (:meth:`~softprio_qp.robots.Robot.angle_difference`, what ``pin.difference``
    gives), no drift. Its rows are the robot's ``nv``, known at bind.

    Args:
        target: Joint angles, shape (nv,) [rad], or a configuration, shape (nq,).
        kp, kd, duration, name: As for :class:`~softprio_qp.tasks.FramePositionTask`.
    """

    def __init__(
        self,
        target: np.ndarray,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        duration: float | None = None,
        name: str | None = None,
    ) -> None:
        label = name or "posture"
        target = np.asarray(target, dtype=float).reshape(-1)
        if not np.all(np.isfinite(target)):
            raise ShapeError(f"{label}: target must be finite")
        super().__init__(Toward(target, "joints", duration), kp, kd, name=label)

    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> M:
        return self._require_bound().angle_difference(kin.joint_angles, x_ref)

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        return kin.joint_selection()

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> float:
        return 0.0
