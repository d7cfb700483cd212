"""Every joint to a posture."""

from __future__ import annotations

from typing import cast

import casadi as ca
import numpy as np
import pinocchio as pin

from ..errors import ShapeError
from ..kinematics import Kinematics
from ..references import minimum_jerk_path
from ..robots import Robot
from ..symbolic import SymbolicKinematics
from .base import Task, gain


class PostureTask(Task):
    """Joint posture: ``A = I``, ``b = qdd_ref + Kd (qd_ref - qd) + Kp (q_ref (-) q)``.

    The reference value is the joint angles (nv,); the error is the angle difference, wrapped
    for continuous joints (:meth:`~softprio_qp.robots.Robot.angle_difference`).

    Args:
        target: Joint angles, shape (nv,) [rad], or a configuration, shape (nq,).
    """

    ref_size = 0  # the robot's nv, set at bind()

    def __init__(
        self,
        target: np.ndarray,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        duration: float | None = None,
        name: str | None = None,
    ) -> None:
        self._raw_target = np.asarray(target, dtype=float).reshape(-1)
        if not np.all(np.isfinite(self._raw_target)):
            raise ShapeError(f"{name or 'posture'}: target must be finite")
        # The dimension is the robot's nv, known at bind(); gains are checked there too.
        self._raw_gains = (kp, kd)
        self.dim = 1  # until bind()
        super().__init__(0.0, None, duration, name or "posture")
        self.target_q = np.zeros(0)

    def bind(self, robot: Robot) -> None:
        super().bind(robot)
        raw = self._raw_target
        if raw.size == robot.nq:
            self.target_q = raw.copy()
        elif raw.size == robot.nv:
            self.target_q = robot.configuration(raw)
        else:
            raise ShapeError(
                f"{self.name}: target must have nv = {robot.nv} joint angles or nq = {robot.nq} "
                f"configuration entries for {robot.name}, got {raw.size}"
            )
        self.dim = self.ref_size = robot.nv
        kp, kd = self._raw_gains
        self.kp = gain(kp, robot.nv, f"{self.name}: kp")
        self.kd = 2.0 * np.sqrt(self.kp) if kd is None else gain(kd, robot.nv, f"{self.name}: kd")
        self._identity = np.eye(robot.nv)
        self._zeros = np.zeros(robot.nv)

    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        robot = self._require_bound()
        delta = pin.difference(robot.model, kin.q, self.target_q)  # (nv,)
        return minimum_jerk_path(robot.joint_angles(kin.q), delta, times, self.duration)

    def jacobian(self, kin: Kinematics) -> np.ndarray:
        return self._identity

    def drift(self, kin: Kinematics) -> np.ndarray:
        return self._zeros

    def reset(self, kin: Kinematics, times: np.ndarray) -> None:
        super().reset(kin, times)
        robot = self._require_bound()
        self._q_ref = robot.configurations(self.ref[:, : robot.nv])  # (T, nq): pin.difference per step

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        # x_ref (-) q, wrapped for continuous joints, read as pin.difference from the step's
        # configuration (the same angles as x_ref; what the symbolic form computes directly)
        return cast("np.ndarray", pin.difference(kin.model, kin.q, self._q_ref[step]))

    def symbolic_jacobian(self, skin: SymbolicKinematics) -> ca.SX:
        return ca.SX.eye(self.dim)

    def symbolic_drift(self, skin: SymbolicKinematics) -> ca.SX:
        return ca.SX.zeros(self.dim)

    def symbolic_error_to(self, skin: SymbolicKinematics, x_ref: ca.SX) -> ca.SX:
        return self._require_bound().symbolic_angle_difference(skin.theta, x_ref)

    def error(self, kin: Kinematics) -> np.ndarray:
        return cast("np.ndarray", pin.difference(kin.model, kin.q, self.target_q))
