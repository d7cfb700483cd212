"""The task contract: a task's rows ``A qdd = b`` and the PD law, written once for both forms.

A task is bound to a robot (frame names resolved, target sizes checked), reset at the start of
a rollout (its reference is sampled over the whole time grid, starting from the initial
state), then asked every step for its rows ``(A, b)``. It reads the per-step
:class:`~softprio_qp.kinematics.Kinematics` and never calls the dynamics itself.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple, overload

import casadi as ca
import numpy as np

from ..errors import ConfigurationError, ShapeError
from ..forms import missing_symbolic
from ..kinematics import Kinematics
from ..robots import Robot
from ..symbolic import SymbolicKinematics
from ..twins import Matrix, Twin


class TaskTerms(NamedTuple):
    """The rows of one task: ``A qdd = b``.

    Attributes:
        A: Task matrix, shape (m, nv).
        b: Desired task acceleration, shape (m,).
    """

    A: np.ndarray
    b: np.ndarray


def gain(value: float | np.ndarray, dim: int, what: str) -> np.ndarray:
    gain = np.asarray(value, dtype=float)
    if gain.ndim == 0:
        gain = np.full(dim, float(gain))
    if gain.shape != (dim,):
        raise ShapeError(f"{what} must be a scalar or have {dim} entries, got shape {gain.shape}")
    if not np.all(np.isfinite(gain)) or np.any(gain < 0.0):
        raise ConfigurationError(f"{what} must be finite and non-negative, got {gain}")
    return gain


@overload
def pd_law(
    kp: np.ndarray,
    kd: np.ndarray,
    xdd_ref: np.ndarray | float,
    xd_ref: np.ndarray | float,
    error: np.ndarray | float,
    velocity: np.ndarray | float,
    drift: np.ndarray | float,
) -> np.ndarray: ...
@overload
def pd_law(
    kp: ca.SX,
    kd: ca.SX,
    xdd_ref: ca.SX | float,
    xd_ref: ca.SX | float,
    error: ca.SX | float,
    velocity: ca.SX | float,
    drift: ca.SX | float,
) -> ca.SX: ...
def pd_law(
    kp: Matrix, kd: Matrix, xdd_ref: Matrix | float, xd_ref: Matrix | float, error: Matrix | float,
    velocity: Matrix | float, drift: Matrix | float,
) -> Matrix:  # fmt: skip
    """The desired task acceleration ``b = xdd* + Kd (xd* - v) + Kp e - Jdot qd`` (SPEC section 1).

    Plain arithmetic, so the one definition serves NumPy arrays and CasADi expressions alike.
    """
    return xdd_ref + kd * (xd_ref - velocity) + kp * error - drift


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
        self.kp = gain(kp, self.dim, f"{name}: kp")
        self.kd = 2.0 * np.sqrt(self.kp) if kd is None else gain(kd, self.dim, f"{name}: kd")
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

    def split_reference(self, ref: Twin) -> tuple[Twin, Twin, Twin]:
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
    def symbolic_jacobian(self, skin: SymbolicKinematics) -> ca.SX:
        """``J`` as a CasADi expression of a :class:`~softprio_qp.symbolic.SymbolicKinematics`."""
        raise NotImplementedError(f"task {type(self).__name__} has no symbolic form")

    def symbolic_drift(self, skin: SymbolicKinematics) -> ca.SX:
        """``Jdot qd``, symbolic."""
        raise NotImplementedError(f"task {type(self).__name__} has no symbolic form")

    def symbolic_error_to(self, skin: SymbolicKinematics, x_ref: ca.SX) -> ca.SX:
        """``x* (-) x``, symbolic."""
        raise NotImplementedError(f"task {type(self).__name__} has no symbolic form")

    def structure(self) -> tuple[object, ...]:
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

    def symbolic_terms(self, skin: SymbolicKinematics, ref: ca.SX, kp: ca.SX, kd: ca.SX) -> tuple[ca.SX, ca.SX]:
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

    def structure(self) -> tuple[object, ...]:
        return (*super().structure(), self.frame)
