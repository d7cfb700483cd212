"""The whole body's angular momentum about its centre of mass, damped toward zero."""

from __future__ import annotations

from typing import TypeVar

import casadi as ca
import numpy as np

from ..references import Toward
from ..twins import StepKinematics, whole_body
from .base import Task, TaskError

M = TypeVar("M", np.ndarray, ca.SX)


class AngularMomentumTask(Task):
    """Centroidal angular momentum ``k = A_g,ang qd`` damped to zero: ``A = A_g,ang`` (the lower
    three rows of the centroidal momentum matrix), no position error (the momentum is a rate:
    the task's "velocity" is ``k`` itself), the drift ``Adot_g,ang qd``, so that
    ``b = -Kd k - Adot qd`` asks ``kdot = -Kd k``. What momentum-based balance controllers damp
    (the authors' iCub controller on two feet: ``diag(1, 5, 1)``). Its unit is kg m^2/s, not a
    rate of a position: ``kp`` plays no part.

    Args:
        kd: Damping [1/s], scalar or one per axis (world x, y, z).
        name: Label (``"angular momentum"`` by default).
    """

    dim = 3

    def __init__(self, kd: float | np.ndarray = 5.0, *, name: str | None = None) -> None:
        super().__init__(Toward(np.zeros(3), "vector", None), 0.0, kd, name=name or "angular momentum")

    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> TaskError:
        momentum = whole_body(kin, self.name).centroidal_map()[3:, :] @ kin.qd
        return TaskError(0.0 * momentum, momentum)

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        rows: M = whole_body(kin, self.name).centroidal_map()[3:, :]
        return rows

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> M:
        drift: M = whole_body(kin, self.name).centroidal_bias()[3:]
        return drift
