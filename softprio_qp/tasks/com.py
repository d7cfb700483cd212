"""The robot's centre of mass in the world: what a balance controller keeps over the feet."""

from __future__ import annotations

from typing import TypeVar

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..references import Toward
from ..twins import StepKinematics, whole_body
from .base import Task

M = TypeVar("M", np.ndarray, ca.SX)


class CentreOfMassTask(Task):
    """3-D position of the whole body's centre of mass: ``e = c* - c``, ``A = J_com``, the drift
    ``Jdot_com qd``, all from the step's one pass of the dynamics
    (:meth:`~softprio_qp.kinematics.Kinematics.com_position`). On a floating base its Jacobian
    spans the base's columns too: moving the hips moves the centre of mass.

    Args:
        target: Where the centre of mass goes, shape (3,) [m].
        kp, kd: Gains (:class:`~softprio_qp.tasks.Task`); the authors' iCub balance controller on
            two feet uses ``kp = diag(40, 45, 40)``.
        duration: Time to get there along a minimum-jerk path [s]; ``None`` for a step.
        name: Label (``"centre of mass"`` by default).
    """

    dim = 3

    def __init__(
        self,
        target: np.ndarray,
        kp: float | np.ndarray = 40.0,
        kd: float | np.ndarray | None = None,
        *,
        duration: float | None = None,
        name: str | None = None,
    ) -> None:
        label = name or "centre of mass"
        target = np.asarray(target, dtype=float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ShapeError(f"{label}: target must have 3 entries [m], all finite, got {target}")
        super().__init__(Toward(target, "vector", duration), kp, kd, name=label)

    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> M:
        error: M = x_ref - whole_body(kin, self.name).com_position()
        return error

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        return whole_body(kin, self.name).com_jacobian()

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> M:
        return whole_body(kin, self.name).com_bias_acceleration()
