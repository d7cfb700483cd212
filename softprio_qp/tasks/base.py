"""The task contract: what a task is (its error and its Jacobian), and everything derived from it.

A task states, on a :class:`~softprio_qp.twins.StepKinematics` of either form (NumPy arrays from
:class:`~softprio_qp.kinematics.Kinematics`, CasADi ``SX`` from
:class:`~softprio_qp.symbolic.SymbolicKinematics`: the same method names), two things

- ``twin_error(kin, x_ref)``: the error ``e = x* (-) x`` to the step's reference value, and
- ``twin_jacobian(kin, x_ref)``: the Jacobian ``A`` (dim, nv) of the task's value,

and, where it is known in closed form, ``twin_drift(kin, x_ref)``: ``Jdot qd`` (a frame's bias
acceleration; zero for joints). Each is written once for both forms. The base class derives the
rest: the rows ``A qdd = b`` with the PD law :func:`pd_law`
``b = xdd* + Kd (xd* - A qd) + Kp e - Jdot qd`` in the numeric and the symbolic form, the drift
when none is given (automatic differentiation of the symbolic Jacobian along ``qd``), the error
to the final target, the gains' checks, the frame and joint names resolved at :meth:`Task.bind`,
and what the compiled code holds as constants (:meth:`Task.structure`). Its reference
(:mod:`softprio_qp.references`: a held target, a path toward it, a moving point) is sampled once
over the horizon at :meth:`Task.reset`, starting from the initial state.

A task whose value moves by itself (the distance to a moving obstacle) returns its error with the
value's own velocity, :class:`TaskError`: the damping then acts on that velocity instead of ``A qd``.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from typing import Any, NamedTuple, TypeVar, cast, overload

import casadi as ca
import numpy as np

from ..errors import ConfigurationError, ShapeError, UnknownNameError
from ..kinematics import Kinematics
from ..references import Reference
from ..robots import Robot
from ..symbolic import SymbolicKinematics, SymbolicRobot
from ..twins import Matrix, StepKinematics, Twin

M = TypeVar("M", np.ndarray, ca.SX)


class TaskTerms(NamedTuple):
    """The rows of one task: ``A qdd = b``.

    Attributes:
        A: Task matrix, shape (m, nv).
        b: Desired task acceleration, shape (m,).
    """

    A: np.ndarray
    b: np.ndarray


class TaskError(NamedTuple):
    """An error with the velocity of the task's value, for a value that moves by itself (the
    distance to a moving obstacle): the PD law damps ``velocity`` instead of ``A qd``.

    Attributes:
        error: ``x* (-) x`` (dim,).
        velocity: The value's rate ``xd`` (dim,).
    """

    error: Any  # (dim,) of the task's form
    velocity: Any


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
    kp: np.ndarray, kd: np.ndarray, xdd_ref: np.ndarray | float, xd_ref: np.ndarray | float,
    error: np.ndarray | float, velocity: np.ndarray | float, drift: np.ndarray | float,
) -> np.ndarray: ...  # fmt: skip
@overload
def pd_law(
    kp: ca.SX, kd: ca.SX, xdd_ref: ca.SX | float, xd_ref: ca.SX | float, error: ca.SX | float,
    velocity: ca.SX | float, drift: ca.SX | float,
) -> ca.SX: ...  # fmt: skip
def pd_law(
    kp: Matrix, kd: Matrix, xdd_ref: Matrix | float, xd_ref: Matrix | float, error: Matrix | float,
    velocity: Matrix | float, drift: Matrix | float,
) -> Matrix:  # fmt: skip
    """The desired task acceleration ``b = xdd* + Kd (xd* - v) + Kp e - Jdot qd`` (SPEC section 1).

    Plain arithmetic, so the one definition serves NumPy arrays and CasADi expressions alike.
    """
    return xdd_ref + kd * (xd_ref - velocity) + kp * error - drift


class Task:
    """Base class of elementary tasks: a subclass writes ``twin_error`` and ``twin_jacobian``
    (and optionally ``twin_drift``), see the module.

    Args:
        reference: What the task follows (:mod:`softprio_qp.references`).
        kp: Proportional gain [1/s^2], scalar or one per row.
        kd: Derivative gain [1/s]; ``2 sqrt(kp)`` (critical damping) when omitted.
        name: Label used in tables and plots.
        frame: A frame the task is about, resolved at :meth:`bind` into :attr:`frame_id`.
        joints: Joint names the task is about, resolved into :attr:`joint_index`.

    Attributes:
        dim: Rows of the task; a class that leaves it unset gets the rows of its Jacobian at
            :meth:`bind` (a posture: the robot's ``nv``).
        constants: Names of the attributes the twin methods read as constants (an axis, a safety
            distance): part of :meth:`structure`, so that a compiled library is shared only by
            tasks that agree on them.
    """

    dim: int
    constants: tuple[str, ...] = ()
    #: Why the compiled form cannot take this task (``None``: its twin methods are its symbolic
    #: form); a task that reads what the compiled kinematics lacks (the whole body's centre of
    #: mass, its momentum) says so here.
    not_compiled: str | None = None

    def __init__(
        self,
        reference: Reference,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        name: str,
        frame: str | None = None,
        joints: Sequence[str] | None = None,
    ) -> None:
        if not isinstance(reference, Reference):
            raise ConfigurationError(f"{name}: reference must be a softprio_qp.references.Reference, got {reference!r}")
        self.reference = reference
        self.name = name
        self.frame = frame
        self.frame_id = -1
        self.joints = None if joints is None else [str(j) for j in joints]
        self.joint_index = np.zeros(0, dtype=int)
        self._raw_gains = (kp, kd)
        self.robot: Robot | None = None
        self.ref = np.zeros((0, 0))
        self._drift_function: ca.Function | None = None
        if "dim" in vars(self) or hasattr(type(self), "dim"):
            self._check_gains(self.dim)

    # -- what a task is: a subclass writes these ---------------------------------------------------
    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> M | TaskError:
        """``x* (-) x`` to the reference value ``x_ref`` (ref_size,), shape (dim,), in ``kin``'s form
        (or a :class:`TaskError` with the value's own velocity)."""
        raise NotImplementedError(f"task {type(self).__name__} gives no twin_error")

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        """``A`` (dim, nv) in ``kin``'s form."""
        raise NotImplementedError(f"task {type(self).__name__} gives no twin_jacobian")

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> M | float | None:
        """``Jdot qd`` (dim,) in ``kin``'s form, ``0.0``, or ``None``: derived from the Jacobian."""
        return None

    # -- binding ----------------------------------------------------------------------------------
    def _check_gains(self, dim: int) -> None:
        kp, kd = self._raw_gains
        self.kp = gain(kp, dim, f"{self.name}: kp")
        self.kd = 2.0 * np.sqrt(self.kp) if kd is None else gain(kd, dim, f"{self.name}: kd")

    def bind(self, robot: Robot) -> None:
        """Resolve names and check sizes against ``robot``.

        Raises:
            UnknownNameError: If a frame or a joint is not in the model.
            ShapeError: If the target does not fit.
        """
        self.robot = robot
        if self.frame is not None:
            self.frame_id = robot.frame_id(self.frame)
        if self.joints is not None:
            unknown = [j for j in self.joints if j not in robot.joint_names]
            if unknown:
                raise UnknownNameError("joint", unknown[0], robot.joint_names)
            self.joint_index = np.array([robot.joint_names.index(j) for j in self.joints], dtype=int)
        try:
            self.reference.bind(robot)
        except ShapeError as exc:
            raise ShapeError(f"{self.name}: {exc}") from None
        self._drift_function = None
        kin = _rest_kinematics(robot)
        rows = np.shape(self.twin_jacobian(kin, self.reference.final))
        if "dim" not in vars(self) and not hasattr(type(self), "dim"):
            self.dim = int(rows[0])
            self._check_gains(self.dim)
        error = np.shape(self._error_and_velocity(kin, self.reference.final)[0])
        if rows != (self.dim, robot.nv) or error != (self.dim,):
            raise ConfigurationError(
                f"task {self.name!r}: twin_jacobian must give ({self.dim}, {robot.nv}) and twin_error ({self.dim},) "
                f"(dim = {self.dim}); got {rows} and {error}"
            )

    @property
    def ref_size(self) -> int:
        """Entries of the reference value per step."""
        return self.reference.ref_size

    @property
    def target(self) -> np.ndarray:
        """The reference's target, in the shape it was given."""
        return self.reference.target

    @target.setter
    def target(self, value: np.ndarray) -> None:
        self.reference = self.reference.with_target(value)
        if self.robot is not None:
            self.reference.bind(self.robot)

    @property
    def duration(self) -> float | None:
        """Time the reference takes to reach the target [s] (``None``: a step)."""
        return self.reference.duration

    @duration.setter
    def duration(self, value: float | None) -> None:
        self.reference = self.reference.with_duration(value)

    def structure(self) -> tuple[object, ...]:
        """What of this task the compiled code holds as constants (its type, frame, joints, sizes,
        the kind of its reference and its :attr:`constants`): two tasks of equal structure run on one
        compiled library, their targets, references and gains being its inputs."""
        constants = tuple(_hashable(getattr(self, c)) for c in self.constants)
        joints = None if self.joints is None else tuple(self.joints)
        return (type(self).__name__, self.frame, joints, self.dim, self.reference.structure(), constants)

    def symbolic_form(self) -> str | None:
        """Why this task cannot be compiled: :attr:`not_compiled` (``None`` for every task whose
        twin methods read only what both forms of the kinematics have)."""
        return self.not_compiled

    # -- the reference -----------------------------------------------------------------------------
    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x*, xd*, xdd*)`` over ``times`` from the state in ``kin``: shapes (T, ref_size),
        (T, dim), (T, dim)."""
        self._require_bound()
        return self.reference.sample(self, kin, np.asarray(times, dtype=float))

    def reference_rows(self, kin: Kinematics, times: np.ndarray) -> np.ndarray:
        """The reference over ``times`` as one array (T, ref_size + 2 dim): ``[x*, xd*, xdd*]``."""
        return np.hstack(self.reference_values(kin, times))

    def split_reference(self, ref: Twin) -> tuple[Twin, Twin, Twin]:
        """``(x*, xd*, xdd*)`` of one step's reference row (numeric or symbolic)."""
        n, d = self.ref_size, self.dim
        return ref[:n], ref[n : n + d], ref[n + d : n + 2 * d]

    def reset(self, kin: Kinematics, times: np.ndarray) -> None:
        """Sample the reference over ``times`` [s], starting from the state in ``kin``."""
        self.ref = self.reference_rows(kin, times)

    def value(self, kin: Kinematics) -> np.ndarray | None:
        """The task's value at ``kin``'s state (where its error is zero), when its reference knows
        the space (``None`` otherwise)."""
        self._require_bound()
        return self.reference.value(self, kin)

    # -- the numeric form, derived ---------------------------------------------------------------
    def _error_and_velocity(self, kin: StepKinematics[M], x_ref: M) -> tuple[M, M | None]:
        error = self.twin_error(kin, x_ref)
        if isinstance(error, TaskError):
            return cast("M", error.error), cast("M", error.velocity)
        return error, None

    def write_terms(self, kin: Kinematics, step: int, A: np.ndarray, b: np.ndarray) -> None:
        """Write this task's rows for control step ``step`` into ``A`` (m, nv) and ``b`` (m,)."""
        x_ref, xd_ref, xdd_ref = self.split_reference(self.ref[step])
        A[:] = self.twin_jacobian(kin, x_ref)
        error, velocity = self._error_and_velocity(kin, x_ref)
        b[:] = pd_law(
            self.kp, self.kd, xdd_ref, xd_ref, error, A @ kin.qd if velocity is None else velocity,
            self._numeric_drift(kin, x_ref),
        )  # fmt: skip

    def terms(self, kin: Kinematics, step: int) -> TaskTerms:
        """``(A, b)`` of control step ``step`` as new arrays."""
        A = np.zeros((self.dim, kin.robot.nv))
        b = np.zeros(self.dim)
        self.write_terms(kin, step, A, b)
        return TaskTerms(A, b)

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int | None = None) -> np.ndarray:
        """Error ``x* (-) x`` (dim,) to the reference value ``x_ref`` (ref_size,)."""
        return np.asarray(self._error_and_velocity(kin, np.asarray(x_ref, dtype=float))[0], dtype=float)

    def error(self, kin: Kinematics) -> np.ndarray:
        """Error to the final target at the state in ``kin`` (dim,) [m or rad]."""
        return self.error_to(kin, self.reference.final)

    def jacobian(self, kin: Kinematics, step: int | None = None) -> np.ndarray:
        """``A`` (dim, nv) at the reference of ``step`` (the final target when ``None``)."""
        return np.asarray(self.twin_jacobian(kin, self._x_ref(step)), dtype=float)

    def drift(self, kin: Kinematics, step: int | None = None) -> np.ndarray:
        """``Jdot qd`` (dim,) at the reference of ``step`` (the final target when ``None``)."""
        return self._numeric_drift(kin, self._x_ref(step))

    def _x_ref(self, step: int | None) -> np.ndarray:
        return self.reference.final if step is None else cast("np.ndarray", self.split_reference(self.ref[step])[0])

    def _numeric_drift(self, kin: Kinematics, x_ref: np.ndarray) -> np.ndarray:
        closed = self.twin_drift(kin, x_ref)
        if isinstance(closed, float):
            return np.full(self.dim, closed)
        if closed is not None:
            return np.asarray(closed, dtype=float)
        robot = self._require_bound()
        if self._drift_function is None:
            self._drift_function = self._derived_drift(robot)
        theta = kin.q if robot.floating else kin.joint_angles  # the symbolic state's (theta_of)
        return np.asarray(self._drift_function(theta, kin.qd, x_ref), dtype=float).ravel()

    # -- the symbolic form, derived --------------------------------------------------------------
    def symbolic_terms(self, skin: SymbolicKinematics, ref: ca.SX, kp: ca.SX, kd: ca.SX) -> tuple[ca.SX, ca.SX]:
        """``(A, b)`` as CasADi expressions, from the step's reference row and the gains."""
        x_ref, xd_ref, xdd_ref = self.split_reference(ref)
        jac = ca.SX(self.twin_jacobian(skin, x_ref))
        error, velocity = self._error_and_velocity(skin, x_ref)
        b = pd_law(
            kp, kd, xdd_ref, xd_ref, ca.SX(error), jac @ skin.qd if velocity is None else ca.SX(velocity),
            self.symbolic_drift(skin, x_ref),
        )  # fmt: skip
        return jac, b

    def symbolic_drift(self, skin: SymbolicKinematics, x_ref: ca.SX) -> ca.SX:
        """``Jdot qd`` (dim,) as a CasADi expression: the closed form, or the Jacobian's derivative
        along ``qd`` (``x_ref`` held)."""
        closed = self.twin_drift(skin, x_ref)
        if isinstance(closed, float):
            return ca.SX.zeros(self.dim) + closed
        if closed is not None:
            return ca.SX(closed)
        jacobian = skin.substitute([ca.SX(self.twin_jacobian(skin, x_ref))])[0]  # in the joint angles and speeds
        return skin.hold(("drift", id(self)), skin.time_derivative(jacobian @ skin.qd))

    def _derived_drift(self, robot: Robot) -> ca.Function:
        """``(theta, qd, x_ref) -> Jdot qd``: the symbolic drift as a function, for the numeric form."""
        try:
            sym = SymbolicRobot(robot)
        except ConfigurationError as exc:
            raise ConfigurationError(
                f"task {self.name!r}: its drift is derived from the symbolic Jacobian, which {robot.name} cannot "
                f"have ({exc}); write twin_drift"
            ) from None
        theta, qd = ca.SX.sym("theta", sym.n_config), ca.SX.sym("qd", robot.nv)
        x_ref = ca.SX.sym("x_ref", self.ref_size)
        skin = SymbolicKinematics(sym, theta, qd)
        drift = skin.substitute([self.symbolic_drift(skin, x_ref)])[0]
        return ca.Function(f"drift_{type(self).__name__}", [theta, qd, x_ref], [drift])

    def _require_bound(self) -> Robot:
        if self.robot is None:
            raise ConfigurationError(f"task {self.name!r} is not bound to a robot; call bind(robot)")
        return self.robot


#: Each robot's kinematics at rest (zero angles and speeds), where :meth:`Task.bind` checks a task's
#: sizes: computed once per robot.
_AT_REST: weakref.WeakKeyDictionary[Robot, Kinematics] = weakref.WeakKeyDictionary()


def _rest_kinematics(robot: Robot) -> Kinematics:
    kin = _AT_REST.get(robot)
    if kin is None:
        kin = _AT_REST[robot] = Kinematics(robot)
        kin.update(robot.configuration(np.zeros(robot.nv)), np.zeros(robot.nv))
    return kin


def _hashable(value: Any) -> object:
    """A constant of a task as a hashable value (arrays and sequences as tuples)."""
    if isinstance(value, np.ndarray):
        return tuple(np.ravel(value).tolist())
    if isinstance(value, (list, tuple)):
        return tuple(_hashable(v) for v in value)
    return value
