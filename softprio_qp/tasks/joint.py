"""A subset of joints to their targets."""

from __future__ import annotations

from typing import cast, overload

import casadi as ca
import numpy as np

from ..errors import ShapeError, UnknownNameError
from ..forms import is_casadi
from ..kinematics import Kinematics
from ..references import minimum_jerk_path
from ..robots import Robot
from ..symbolic import SymbolicKinematics
from ..twins import Matrix
from .base import Task


class JointTask(Task):
    """Some joints to target angles (a posture on a subset: torso upright, neck still, ...):
    ``A`` = the rows of the identity for those joints, ``b`` the PD law on their angles.

    Args:
        joints: Joint names, in any order.
        target: Their target angles, shape (k,) [rad].
        kp, kd, duration, name: As for :class:`Task`.
    """

    ref_size = 0  # k, set in __init__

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
        self.joints = [str(j) for j in joints]
        target = np.asarray(target, dtype=float).reshape(-1)
        label = name or "joints " + ", ".join(self.joints)
        if not self.joints or target.shape != (len(self.joints),) or not np.all(np.isfinite(target)):
            raise ShapeError(f"{label}: need one finite target angle per joint ({len(self.joints)}), got {target}")
        self.dim = self.ref_size = len(self.joints)
        super().__init__(kp, kd, duration, label)
        self.target = target
        self.index = np.zeros(0, dtype=int)

    def structure(self) -> tuple[object, ...]:
        return (*super().structure(), tuple(self.joints))

    def bind(self, robot: Robot) -> None:
        super().bind(robot)
        names = robot.joint_names
        unknown = [j for j in self.joints if j not in names]
        if unknown:
            raise UnknownNameError("joint", unknown[0], names)
        self.index = np.array([names.index(j) for j in self.joints], dtype=int)
        self._selection = np.eye(robot.nv)[self.index]
        self._zeros = np.zeros(self.dim)
        self._continuous = robot.continuous[self.index]

    @overload
    def _wrap(self, d: np.ndarray) -> np.ndarray: ...
    @overload
    def _wrap(self, d: ca.SX) -> ca.SX: ...
    def _wrap(self, d: Matrix) -> Matrix:
        if not self._continuous.any():
            return d
        if is_casadi(d):
            parts = [ca.atan2(ca.sin(d[i]), ca.cos(d[i])) if c else d[i] for i, c in enumerate(self._continuous)]
            return ca.vertcat(*parts)
        wrapped = np.array(d, dtype=float)
        wrapped[self._continuous] = np.arctan2(np.sin(wrapped[self._continuous]), np.cos(wrapped[self._continuous]))
        return wrapped

    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        robot = self._require_bound()
        start = robot.joint_angles(kin.q)[self.index]
        delta = self._wrap(self.target - start)
        return minimum_jerk_path(start, delta, times, self.duration)

    def jacobian(self, kin: Kinematics) -> np.ndarray:
        return self._selection

    def drift(self, kin: Kinematics) -> np.ndarray:
        return self._zeros

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        return cast("np.ndarray", self._wrap(x_ref - self._require_bound().joint_angles(kin.q)[self.index]))

    def symbolic_jacobian(self, skin: SymbolicKinematics) -> ca.SX:
        return ca.SX(ca.DM(self._selection))

    def symbolic_drift(self, skin: SymbolicKinematics) -> ca.SX:
        return ca.SX.zeros(self.dim)

    def symbolic_error_to(self, skin: SymbolicKinematics, x_ref: ca.SX) -> ca.SX:
        return self._wrap(x_ref - skin.theta[self.index.tolist()])

    def error(self, kin: Kinematics) -> np.ndarray:
        return cast("np.ndarray", self._wrap(self.target - self._require_bound().joint_angles(kin.q)[self.index]))
