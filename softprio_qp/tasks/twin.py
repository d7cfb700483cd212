"""A task in two methods: its error and its Jacobian, each written once for both forms.

:class:`TwinTask` is the short way to a new task. A subclass states ``dim`` and writes

- ``twin_error(kin, x_ref)``: the error ``x* (-) x`` to a reference value, and
- ``twin_jacobian(kin)``: the Jacobian ``J`` (dim, nv),

on a :class:`~softprio_qp.twins.StepKinematics` of either form (NumPy arrays from
:class:`~softprio_qp.kinematics.Kinematics`, CasADi ``SX`` from
:class:`~softprio_qp.symbolic.SymbolicKinematics`: the same method names). Everything else is
derived here: the numeric and symbolic rows, the error to the final target, the reference (the
target held: ``x* = target``, ``xd* = xdd* = 0``), its size, and the drift ``Jdot qd``, by
automatic differentiation of the symbolic Jacobian along ``qd`` (a CasADi function of the joint
angles and speeds, built once at :meth:`bind` for the numeric form). A task whose drift is known
in closed form (a frame's ``Jdot qd``) may write ``twin_drift(kin)`` too, which is faster;
``twin_value(kin)`` (the task's value, where its error is zero) lets
:func:`~softprio_qp.testing.check_task` check the rows there.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import TypeVar

import casadi as ca
import numpy as np

from ..errors import ConfigurationError
from ..kinematics import Kinematics
from ..robots import Robot
from ..symbolic import SymbolicKinematics, SymbolicRobot
from ..twins import StepKinematics
from .base import Task

M = TypeVar("M", np.ndarray, ca.SX)


class TwinTask(Task):
    """A task from its error and its Jacobian (see the module).

    Args:
        target: The reference value held, any shape (flattened: ``ref_size`` is its size).
        kp, kd, name: As for :class:`~softprio_qp.tasks.Task`.
        frame: A frame of the robot the task is about, or ``None``; resolved at :meth:`bind`
            into :attr:`frame_id` (an unknown name lists the frames there are).
    """

    frame_id: int = -1

    def __init__(
        self,
        target: np.ndarray,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        name: str,
        frame: str | None = None,
    ) -> None:
        self.target = np.asarray(target, dtype=float).ravel().copy()
        self.ref_size = self.target.size
        self.frame = frame
        super().__init__(kp, kd, None, name)
        self._drift_function: ca.Function | None = None

    # -- what a subclass writes --------------------------------------------------------------------
    @abstractmethod
    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> M:
        """``x* (-) x`` to the reference value ``x_ref`` (ref_size,), shape (dim,), in ``kin``'s form."""

    @abstractmethod
    def twin_jacobian(self, kin: StepKinematics[M]) -> M:
        """``J`` (dim, nv) in ``kin``'s form."""

    def twin_drift(self, kin: StepKinematics[M]) -> M | None:
        """``Jdot qd`` (dim,) in ``kin``'s form, or ``None``: derived from :meth:`twin_jacobian`."""
        return None

    def twin_value(self, kin: Kinematics) -> np.ndarray | None:
        """The task's value at ``kin``'s state (ref_size,), the reference at which its error is
        zero, or ``None`` (not given). :func:`softprio_qp.testing.check_task` holds the reference
        there: the rows are the error's derivatives only where the error is zero (a rotation's
        ``log3`` error, say), so without it the rows are checked at the given target."""
        return None

    # -- what is derived ---------------------------------------------------------------------------
    def structure(self) -> tuple[object, ...]:
        return (*super().structure(), self.frame)

    def bind(self, robot: Robot) -> None:
        super().bind(robot)
        if self.frame is not None:
            self.frame_id = robot.frame_id(self.frame)
        kin = Kinematics(robot)
        kin.update(robot.configuration(np.zeros(robot.nv)), np.zeros(robot.nv))
        rows = np.asarray(self.twin_jacobian(kin))
        if rows.shape != (self.dim, robot.nv) or np.shape(self.twin_error(kin, self.target)) != (self.dim,):
            raise ConfigurationError(
                f"task {self.name!r}: twin_jacobian must give ({self.dim}, {robot.nv}) and twin_error ({self.dim},) "
                f"(dim = {self.dim}); got {rows.shape} and {np.shape(self.twin_error(kin, self.target))}"
            )
        self._drift_function = None

    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        held = np.tile(self.target, (len(times), 1))
        return held, np.zeros((len(times), self.dim)), np.zeros((len(times), self.dim))

    def jacobian(self, kin: Kinematics) -> np.ndarray:
        return np.asarray(self.twin_jacobian(kin), dtype=float)

    def drift(self, kin: Kinematics) -> np.ndarray:
        closed = self.twin_drift(kin)
        if closed is not None:
            return np.asarray(closed, dtype=float)
        robot = self._require_bound()
        if self._drift_function is None:
            self._drift_function = self._derived_drift(robot)
        return np.asarray(self._drift_function(robot.joint_angles(kin.q), kin.qd), dtype=float).ravel()

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        return np.asarray(self.twin_error(kin, x_ref), dtype=float)

    def error(self, kin: Kinematics) -> np.ndarray:
        return np.asarray(self.twin_error(kin, self.target), dtype=float)

    def symbolic_jacobian(self, skin: SymbolicKinematics) -> ca.SX:
        return ca.SX(self.twin_jacobian(skin))

    def symbolic_drift(self, skin: SymbolicKinematics) -> ca.SX:
        closed = self.twin_drift(skin)
        if closed is not None:
            return ca.SX(closed)
        jacobian = skin.substitute([ca.SX(self.twin_jacobian(skin))])[0]  # in the joint angles and speeds
        return skin.hold(("drift", id(self)), ca.jtimes(jacobian @ skin.qd, skin.theta, skin.qd))

    def symbolic_error_to(self, skin: SymbolicKinematics, x_ref: ca.SX) -> ca.SX:
        return ca.SX(self.twin_error(skin, x_ref))

    def _derived_drift(self, robot: Robot) -> ca.Function:
        """``(theta, qd) -> Jdot qd``: the symbolic drift as a function, for the numeric form."""
        try:
            sym = SymbolicRobot(robot)
        except ConfigurationError as exc:
            raise ConfigurationError(
                f"task {self.name!r}: its drift is derived from the symbolic Jacobian, which {robot.name} cannot "
                f"have ({exc}); write twin_drift"
            ) from None
        theta, qd = ca.SX.sym("theta", robot.nv), ca.SX.sym("qd", robot.nv)
        skin = SymbolicKinematics(sym, theta, qd)
        drift = skin.substitute([self.symbolic_drift(skin)])[0]
        return ca.Function(f"drift_{type(self).__name__}", [theta, qd], [drift])
