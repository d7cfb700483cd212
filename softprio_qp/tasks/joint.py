"""A subset of joints to their targets."""

from __future__ import annotations

from typing import TypeVar

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..references import Toward
from ..robots import wrap_angles
from ..twins import StepKinematics
from .base import Task

M = TypeVar("M", np.ndarray, ca.SX)


class JointTask(Task):
    """Some joints to target angles (a posture on a subset: torso upright, neck still, ...):
    ``A`` = the rows of the identity for those joints, the error their angle differences
    (wrapped for continuous joints), no drift.

    Args:
        joints: Joint names, in any order.
        target: Their target angles, shape (k,) [rad].
        kp, kd, duration, name: As for :class:`~softprio_qp.tasks.FramePositionTask`.
    """

    def __init__(
        self,
        joints: list[str] | tuple[str, ...],
        target: np.ndarray,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        duration: float | None = None,
        name: str | None = None,
    ) -> None:
        names = [str(j) for j in joints]
        target = np.asarray(target, dtype=float).reshape(-1)
        label = name or "joints " + ", ".join(names)
        if not names or target.shape != (len(names),) or not np.all(np.isfinite(target)):
            raise ShapeError(f"{label}: need one finite target angle per joint ({len(names)}), got {target}")
        self.dim = len(names)
        super().__init__(Toward(target, "vector", duration), kp, kd, name=label, joints=names)

    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> M:
        robot = self._require_bound()
        index = self.joint_index
        error: M = wrap_angles(x_ref - kin.joint_angles[index.tolist()], robot.continuous[index])
        return error

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        return kin.joint_selection(self.joint_index.tolist())

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> float:
        return 0.0
