"""A frame's axis pointing at a point (a head looking at a hand)."""

from __future__ import annotations

from typing import Any, overload

import casadi as ca
import numpy as np

from ..errors import ShapeError
from ..forms import is_casadi
from ..kinematics import Kinematics
from ..references import minimum_jerk_path
from ..robots import Robot
from ..symbolic import SymbolicKinematics
from ..twins import Matrix
from .base import FrameTask
from .rotations import axis_rows


@overload
def gaze_error(point: np.ndarray, origin: np.ndarray, rotation: np.ndarray, axis: np.ndarray) -> np.ndarray: ...
@overload
def gaze_error(point: ca.SX, origin: ca.SX, rotation: ca.SX, axis: np.ndarray) -> ca.SX: ...
def gaze_error(point: Matrix, origin: Matrix, rotation: Matrix, axis: np.ndarray) -> Matrix:
    """Unit direction from ``origin`` to ``point`` minus the frame axis ``R a`` in the world."""
    symbolic = is_casadi(origin) or is_casadi(point)
    d = point - origin
    u = d / (ca.norm_2(d) if symbolic else np.linalg.norm(d))
    return u - rotation @ (ca.DM(axis) if symbolic else axis)


class GazeTask(FrameTask):
    """A frame's axis pointing at a point: a head looking at where a hand is going.

    The error is ``u - R a``: the unit direction ``u`` from the frame's origin to the point minus
    the frame axis ``a`` in the world (3 rows, rank 2: turning about the gaze line does not
    change it). The point follows the minimum-jerk path from ``follow``'s initial position to
    ``target`` over ``duration`` (the path a position task on ``follow`` with the same target
    and duration tracks), or stays at ``target`` when ``follow`` is ``None``. The direction's
    reference rates are zero: the PD law damps the axis' motion, and ``u`` is recomputed every
    step from the current origin (its change with the origin's motion is not differentiated).

    Args:
        frame: The looking frame (e.g. ``"head"``).
        axis: Its gaze axis in its own frame, shape (3,) (normalised).
        target: The point looked at in the end, shape (3,) [m].
        follow: A frame whose initial position the point starts from, or ``None``.
        gains: ``kp``, ``kd``, ``duration``, ``name`` (:class:`FrameTask`).
    """

    dim = 3
    ref_size = 3

    def __init__(
        self, frame: str, axis: np.ndarray, target: np.ndarray, *args: Any, follow: str | None = None, **gains: Any
    ) -> None:
        super().__init__(frame, "gaze", *args, **gains)
        axis = np.asarray(axis, dtype=float)
        target = np.asarray(target, dtype=float)
        if axis.shape != (3,) or not np.linalg.norm(axis) > 0:
            raise ShapeError(f"{self.name}: axis must be a non-zero 3-vector, got {axis}")
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ShapeError(f"{self.name}: target must have 3 finite entries [m], got {target}")
        self.axis = axis / np.linalg.norm(axis)
        self.target = target
        self.follow = follow
        self.follow_id = -1

    def structure(self) -> tuple[object, ...]:
        return (*super().structure(), tuple(self.axis.tolist()), self.follow)

    def bind(self, robot: Robot) -> None:
        super().bind(robot)
        if self.follow is not None:
            self.follow_id = robot.frame_id(self.follow)

    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        start = self.target if self.follow is None else kin.frame_position(self.follow_id).copy()
        zeros = np.zeros((len(times), 3))
        return minimum_jerk_path(start, self.target - start, times, self.duration)[0], zeros, zeros

    def _rows(self, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
        jac = kin.frame_jacobian(self.frame_id)
        bias = kin.frame_bias_acceleration(self.frame_id)
        return axis_rows(kin.frame_rotation(self.frame_id), self.axis, jac[3:], bias[3:], kin.qd)

    def jacobian(self, kin: Kinematics) -> np.ndarray:
        return self._rows(kin)[0]

    def drift(self, kin: Kinematics) -> np.ndarray:
        return self._rows(kin)[1]

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        fid = self.frame_id
        return gaze_error(x_ref, kin.frame_position(fid), kin.frame_rotation(fid), self.axis)

    def _symbolic_rows(self, skin: SymbolicKinematics) -> tuple[ca.SX, ca.SX]:
        jac = skin.frame_jacobian(self.frame_id)
        bias = skin.frame_bias_acceleration(self.frame_id)
        return axis_rows(skin.frame_rotation(self.frame_id), self.axis, jac[3:, :], bias[3:], skin.qd)

    def symbolic_jacobian(self, skin: SymbolicKinematics) -> ca.SX:
        return self._symbolic_rows(skin)[0]

    def symbolic_drift(self, skin: SymbolicKinematics) -> ca.SX:
        return self._symbolic_rows(skin)[1]

    def symbolic_error_to(self, skin: SymbolicKinematics, x_ref: ca.SX) -> ca.SX:
        fid = self.frame_id
        return gaze_error(x_ref, skin.frame_position(fid), skin.frame_rotation(fid), self.axis)

    def error(self, kin: Kinematics) -> np.ndarray:
        fid = self.frame_id
        return gaze_error(self.target, kin.frame_position(fid), kin.frame_rotation(fid), self.axis)
