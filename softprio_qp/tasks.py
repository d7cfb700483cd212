"""Elementary tasks ``A_i(q, qd, t) qdd = b_i(q, qd, t)`` (paper eq. 2, SPEC section 1).

A task is bound to a robot (frame names resolved, target sizes checked), reset at the start of
a rollout (its reference is sampled over the whole time grid, starting from the initial
state), then asked every step for its rows ``(A, b)``. It reads the per-step
:class:`~softprio_qp.kinematics.Kinematics` and never calls the dynamics itself.

Every task is written the way pink's ``Task`` is: it gives its error to a reference, its
Jacobian and its drift ``Jdot qd``, each in a numeric form (NumPy, from a
:class:`~softprio_qp.kinematics.Kinematics`) and a symbolic one (CasADi, from a
:class:`~softprio_qp.symbolic.SymbolicKinematics`, same method names with ``symbolic_``); the
rows ``A = J`` and the PD law ``b = xdd* + Kd (xd* - J qd) + Kp e - Jdot qd`` are written once,
in :func:`pd_law` and the base class, for both forms. The reference over the horizon is one
array (:meth:`Task.reference`) that the numeric form indexes per step and the compiled engine
feeds to the symbolic form as per-step data.

The references are smooth: a target with a ``duration`` is approached along a minimum-jerk
path from the initial value, which keeps joint speeds of a stiff task near what a real arm
does; ``duration=None`` gives a step target.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import casadi as ca
import numpy as np
import pinocchio as pin

from .errors import ConfigurationError, ShapeError
from .forms import missing_symbolic
from .kinematics import Kinematics
from .references import minimum_jerk
from .robots import Robot


class TaskTerms(NamedTuple):
    """The rows of one task: ``A qdd = b``.

    Attributes:
        A: Task matrix, shape (m, nv).
        b: Desired task acceleration, shape (m,).
    """

    A: np.ndarray
    b: np.ndarray


def _gain(value: float | np.ndarray, dim: int, what: str) -> np.ndarray:
    gain = np.asarray(value, dtype=float)
    if gain.ndim == 0:
        gain = np.full(dim, float(gain))
    if gain.shape != (dim,):
        raise ShapeError(f"{what} must be a scalar or have {dim} entries, got shape {gain.shape}")
    if not np.all(np.isfinite(gain)) or np.any(gain < 0.0):
        raise ConfigurationError(f"{what} must be finite and non-negative, got {gain}")
    return gain


def pd_law(kp: Any, kd: Any, xdd_ref: Any, xd_ref: Any, error: Any, velocity: Any, drift: Any) -> Any:
    """The desired task acceleration ``b = xdd* + Kd (xd* - v) + Kp e - Jdot qd`` (SPEC section 1).

    Plain arithmetic, so the one definition serves NumPy arrays and CasADi expressions alike.
    """
    return xdd_ref + kd * (xd_ref - velocity) + kp * error - drift


def symbolic_log3(rotation: ca.SX) -> ca.SX:
    """``log3`` of a symbolic rotation matrix: the rotation vector (3,) [rad], like ``pin.log3``.

    ``theta = atan2(|w|, (tr R - 1) / 2)`` with ``w`` the axial vector of ``(R - R^T) / 2``; the
    result is ``theta / sin(theta) w`` (its series ``1 + theta^2 / 6`` near 0). Accurate away
    from half turns, where ``w`` vanishes with the angle near pi.
    """
    r = rotation
    w = 0.5 * ca.vertcat(r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1])
    squared = ca.sumsqr(w)
    small = squared < 1e-16
    sine = ca.sqrt(ca.if_else(small, 1.0, squared))
    angle = ca.atan2(sine, 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0))
    return ca.if_else(small, 1.0 + squared / 6.0, angle / sine) * w


class Task(ABC):
    """Base class of elementary tasks.

    A subclass gives ``dim``, ``ref_size`` (entries of the reference *value* per step), the
    reference over the horizon (:meth:`reference_values`), and its error, Jacobian and drift
    in both forms. The rows and the PD law are the base class's.

    Args:
        kp: Proportional gain [1/s^2], scalar or one per row.
        kd: Derivative gain [1/s]; ``2 sqrt(kp)`` (critical damping) when omitted.
        duration: Time to reach the target along a minimum-jerk path [s]; ``None`` for a step.
        name: Label used in tables and plots.
    """

    dim: int
    ref_size: int

    def __init__(
        self,
        kp: float | np.ndarray,
        kd: float | np.ndarray | None,
        duration: float | None,
        name: str,
    ) -> None:
        self.kp = _gain(kp, self.dim, f"{name}: kp")
        self.kd = 2.0 * np.sqrt(self.kp) if kd is None else _gain(kd, self.dim, f"{name}: kd")
        if duration is not None and not (np.isfinite(duration) and duration >= 0.0):
            raise ConfigurationError(f"{name}: duration must be a non-negative time, got {duration}")
        self.duration = duration
        self.name = name
        self.robot: Robot | None = None
        self.ref = np.zeros((0, 0))

    def bind(self, robot: Robot) -> None:
        """Resolve names and check sizes against ``robot``.

        Raises:
            UnknownNameError: If a frame is not in the model.
            ShapeError: If the target does not fit.
        """
        self.robot = robot

    # -- the reference ---------------------------------------------------------------------
    @abstractmethod
    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x*, xd*, xdd*)`` over ``times`` from the state in ``kin``: shapes (T, ref_size),
        (T, dim), (T, dim)."""

    def reference(self, kin: Kinematics, times: np.ndarray) -> np.ndarray:
        """The reference over ``times`` as one array (T, ref_size + 2 dim): ``[x*, xd*, xdd*]``."""
        self._require_bound()
        return np.hstack(self.reference_values(kin, np.asarray(times, dtype=float)))

    def split_reference(self, ref: Any) -> tuple[Any, Any, Any]:
        """``(x*, xd*, xdd*)`` of one step's reference row (numeric or symbolic)."""
        n, d = self.ref_size, self.dim
        return ref[:n], ref[n : n + d], ref[n + d : n + 2 * d]

    def reset(self, kin: Kinematics, times: np.ndarray) -> None:
        """Sample the reference over ``times`` [s], starting from the state in ``kin``."""
        self.ref = self.reference(kin, times)

    # -- what a task is: numeric form ------------------------------------------------------
    @abstractmethod
    def jacobian(self, kin: Kinematics) -> np.ndarray:
        """Task Jacobian ``J`` (dim, nv)."""

    @abstractmethod
    def drift(self, kin: Kinematics) -> np.ndarray:
        """``Jdot qd`` (dim,)."""

    @abstractmethod
    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        """Error ``x* (-) x`` to the reference value ``x_ref`` (ref_size,) of control step
        ``step`` (a task may read its own per-step data instead), shape (dim,)."""

    @abstractmethod
    def error(self, kin: Kinematics) -> np.ndarray:
        """Error to the final target at the state in ``kin`` (dim,) [m or rad]."""

    # -- ... and symbolic form ---------------------------------------------------------------
    def symbolic_jacobian(self, skin: Any) -> Any:
        """``J`` as a CasADi expression of a :class:`~softprio_qp.symbolic.SymbolicKinematics`."""
        raise NotImplementedError(f"task {type(self).__name__} has no symbolic form")

    def symbolic_drift(self, skin: Any) -> Any:
        """``Jdot qd``, symbolic."""
        raise NotImplementedError(f"task {type(self).__name__} has no symbolic form")

    def symbolic_error_to(self, skin: Any, x_ref: Any) -> Any:
        """``x* (-) x``, symbolic."""
        raise NotImplementedError(f"task {type(self).__name__} has no symbolic form")

    def structure(self) -> tuple[Any, ...]:
        """What of this task the compiled code holds as constants (its type, frames, selected
        joints, ...): two tasks of equal structure run on one compiled library, their targets,
        references and gains being its inputs."""
        return (type(self).__name__,)

    def symbolic_form(self) -> str | None:
        """Why this task cannot be compiled (``None`` when every part has a symbolic form)."""
        methods = ["symbolic_jacobian", "symbolic_drift", "symbolic_error_to"]
        return missing_symbolic(self, Task, methods, f"task {self.name!r} ({type(self).__name__})")

    # -- the rows, written once ---------------------------------------------------------------
    def write_terms(self, kin: Kinematics, step: int, A: np.ndarray, b: np.ndarray) -> None:
        """Write this task's rows for control step ``step`` into ``A`` (m, nv) and ``b`` (m,)."""
        x_ref, xd_ref, xdd_ref = self.split_reference(self.ref[step])
        A[:] = self.jacobian(kin)
        error = self.error_to(kin, x_ref, step)
        b[:] = pd_law(self.kp, self.kd, xdd_ref, xd_ref, error, A @ kin.qd, self.drift(kin))

    def symbolic_terms(self, skin: Any, ref: Any, kp: Any, kd: Any) -> tuple[Any, Any]:
        """``(A, b)`` as CasADi expressions, from the step's reference row and the gains."""
        x_ref, xd_ref, xdd_ref = self.split_reference(ref)
        jac = self.symbolic_jacobian(skin)
        b = pd_law(
            kp, kd, xdd_ref, xd_ref, self.symbolic_error_to(skin, x_ref), jac @ skin.qd, self.symbolic_drift(skin)
        )
        return jac, b

    def terms(self, kin: Kinematics, step: int) -> TaskTerms:
        """``(A, b)`` of control step ``step`` as new arrays."""
        A = np.zeros((self.dim, kin.robot.nv))
        b = np.zeros(self.dim)
        self.write_terms(kin, step, A, b)
        return TaskTerms(A, b)

    def _require_bound(self) -> Robot:
        if self.robot is None:
            raise ConfigurationError(f"task {self.name!r} is not bound to a robot; call bind(robot)")
        return self.robot


class FrameTask(Task):
    """What the frame tasks share: a frame resolved at :meth:`bind`, and their gains.

    Args:
        frame: Frame name in the robot model.
        what: What of the frame the task holds, for its default name (``"position"``).
        kp, kd, duration, name: As for :class:`Task` (``kp`` 10 by default).
    """

    frame_id: int = -1

    def __init__(
        self,
        frame: str,
        what: str,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        duration: float | None = None,
        name: str | None = None,
    ) -> None:
        super().__init__(kp, kd, duration, name or f"{frame} {what}")
        self.frame = frame

    def bind(self, robot: Robot) -> None:
        super().bind(robot)
        self.frame_id = robot.frame_id(self.frame)

    def structure(self) -> tuple[Any, ...]:
        return (*super().structure(), self.frame)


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
        s, sd, sdd = minimum_jerk(times, self.duration)
        delta = self.target - start
        return start + s[:, None] * delta, sd[:, None] * delta, sdd[:, None] * delta

    @property
    def reference_path(self) -> np.ndarray:
        """The sampled position reference (T, 3) [m] of the last reset."""
        return self.ref[:, :3]

    def jacobian(self, kin: Kinematics) -> np.ndarray:
        return kin.frame_jacobian(self.frame_id)[:3]

    def drift(self, kin: Kinematics) -> np.ndarray:
        return kin.frame_bias_acceleration(self.frame_id)[:3]

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        return x_ref - kin.frame_position(self.frame_id)

    def symbolic_jacobian(self, skin: Any) -> Any:
        return skin.frame_jacobian(self.frame_id)[:3, :]

    def symbolic_drift(self, skin: Any) -> Any:
        return skin.frame_bias_acceleration(self.frame_id)[:3]

    def symbolic_error_to(self, skin: Any, x_ref: Any) -> Any:
        return x_ref - skin.frame_position(self.frame_id)

    def error(self, kin: Kinematics) -> np.ndarray:
        return self.target - kin.frame_position(self.frame_id)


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
        s, sd, sdd = minimum_jerk(times, self.duration)
        delta = self.position - p0
        axis_angle = pin.log3(self.rotation @ r0.T)  # world-frame rotation from R0 to R*
        rotations = np.stack([(pin.exp3(si * axis_angle) @ r0).ravel() for si in s])
        x = np.hstack([p0 + s[:, None] * delta, rotations])
        xd = np.hstack([sd[:, None] * delta, sd[:, None] * axis_angle])
        xdd = np.hstack([sdd[:, None] * delta, sdd[:, None] * axis_angle])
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

    def symbolic_jacobian(self, skin: Any) -> Any:
        return skin.frame_jacobian(self.frame_id)

    def symbolic_drift(self, skin: Any) -> Any:
        return skin.frame_bias_acceleration(self.frame_id)

    def symbolic_error_to(self, skin: Any, x_ref: Any) -> Any:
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
        self.kp = _gain(kp, robot.nv, f"{self.name}: kp")
        self.kd = 2.0 * np.sqrt(self.kp) if kd is None else _gain(kd, robot.nv, f"{self.name}: kd")
        self._identity = np.eye(robot.nv)
        self._zeros = np.zeros(robot.nv)

    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        robot = self._require_bound()
        delta = pin.difference(robot.model, kin.q, self.target_q)  # (nv,)
        s, sd, sdd = minimum_jerk(times, self.duration)
        start = robot.joint_angles(kin.q)
        return start + s[:, None] * delta, sd[:, None] * delta, sdd[:, None] * delta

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
        return pin.difference(kin.model, kin.q, self._q_ref[step])

    def symbolic_jacobian(self, skin: Any) -> Any:
        return ca.SX.eye(self.dim)

    def symbolic_drift(self, skin: Any) -> Any:
        return ca.SX.zeros(self.dim)

    def symbolic_error_to(self, skin: Any, x_ref: Any) -> Any:
        return self._require_bound().symbolic_angle_difference(skin.theta, x_ref)

    def error(self, kin: Kinematics) -> np.ndarray:
        return pin.difference(kin.model, kin.q, self.target_q)
