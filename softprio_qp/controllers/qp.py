"""What the QP controllers share: their QP options, the solver, the bounds, the failure path.

The solvers are in :mod:`.qp_solvers`, the joint-limit bounds in :mod:`.bounds`. The bounds and
the failure path have symbolic forms beside their numeric ones; in compiled code the QP itself
is DAQP's (:mod:`softprio_qp.symbolic_qp`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import casadi as ca
import numpy as np

from ..constraints import BIG
from ..errors import ConfigurationError, check_choice, check_flag, check_number
from ..kinematics import Kinematics
from ..robots import Robot
from ..stack import TaskStack
from ..symbolic import SymbolicKinematics
from ..symbolic_qp import SymbolicQP
from .base import Controller, StatedQP, Torques
from .bounds import JOINT_BOUNDS, AccelerationBounds
from .contact_qp import ContactQP
from .elastic import Relaxation, explain, relax
from .qp_solvers import DaqpQP, QpsolversQP, WarmQP, make_qp, qp_solver_names


@dataclass(frozen=True, kw_only=True)
class QPOptions:
    """How a QP controller solves its QP and which of the robot's limits it enforces.

    Attributes:
        joint_limits: Bound ``qdd`` so joint positions stay in range over ``horizon`` steps.
        velocity_limits: Bound ``qdd`` so joint speeds stay under their limits.
        horizon: Control periods the position bound looks ahead.
        joint_bound: What the position bound holds inside the range over the look-ahead, with
            ``qdd`` held (:class:`~.bounds.AccelerationBounds`): ``"end"`` (the default) the point
            the joint coasts to at the horizon's end, ``"path"`` every point on the way, the
            lowest too (where a joint braking towards a stop turns back).
        velocity_horizon: Control periods over which the velocity bound lets a speed reach its
            limit (:class:`~.bounds.AccelerationBounds`): 1 (the default) in one period, a
            dead-beat loop that a plant two periods late makes unstable; 3 holds up to three
            periods of delay.
        dt: Control period the bounds assume [s]; ``None``: the rollout's.
        eps_abs: ProxSuite accuracy.
        max_iter: ProxSuite iteration limit; a step that needs more counts as a QP failure.
        qp_solver: ``"proxsuite"`` (dense ProxQP, the default), ``"daqp"`` (dual active set), or
            any other solver qpsolvers has installed (``clarabel``, ``osqp``, ``piqp``, ...:
            :func:`~softprio_qp.controllers.qp_solvers.qp_solver_names`), on the numpy path;
            the generated code always solves with DAQP.
        reuse_active_set: With ProxSuite, first try the previous step's active set (a KKT
            solve, accepted only when it satisfies every optimality condition) and call
            ProxSuite only when it does not.

    Raises:
        ConfigurationError: On a horizon under 1, a non-positive ``dt``, an unknown solver or a
            flag that is not a boolean.
    """

    joint_limits: bool = True
    velocity_limits: bool = True
    horizon: int = 10
    joint_bound: str = "end"
    velocity_horizon: int = 1
    dt: float | None = None
    eps_abs: float = 1e-7
    max_iter: int = 1000
    qp_solver: str = "proxsuite"
    reuse_active_set: bool = True

    def __post_init__(self) -> None:
        check_choice("qp_solver", self.qp_solver, qp_solver_names())
        check_choice("joint_bound", self.joint_bound, JOINT_BOUNDS)
        for flag in ("joint_limits", "velocity_limits", "reuse_active_set"):
            object.__setattr__(self, flag, check_flag(flag, getattr(self, flag)))
        object.__setattr__(self, "horizon", int(check_number("horizon", self.horizon, 1, 10_000, whole=True)))
        horizon = check_number("velocity_horizon", self.velocity_horizon, 1, 10_000, whole=True)
        object.__setattr__(self, "velocity_horizon", int(horizon))
        dt = None if self.dt is None else check_number("dt", self.dt, 0.0, 10.0, low_open=True)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "eps_abs", check_number("eps_abs", self.eps_abs, 0.0, 1.0, low_open=True))
        object.__setattr__(self, "max_iter", int(check_number("max_iter", self.max_iter, 1, 10**6, whole=True)))


#: The option names of :class:`QPOptions`, in order.
QP_OPTIONS = tuple(f.name for f in fields(QPOptions))


class QPController(Controller):
    """What ``uf-qp``, ``ghc`` and ``hqp`` share: the robot's limits, the QP backend, the failure
    path. Subclasses take ``qp: QPOptions`` and call :meth:`_prepare` in ``reset``.

    The controllers' options are flat on the command line and in result files
    (``--option eps_abs=1e-8``): :meth:`from_options` splits them into the subclass's own and a
    :class:`QPOptions` (over the subclass's :attr:`default_qp`), and :meth:`options` reports them
    flat again.

    Args:
        qp: The QP options (:attr:`default_qp` when ``None``).
    """

    #: The subclass's own options, reported by :meth:`options` with the QP options.
    own_options: tuple[str, ...] = ()
    #: The QP options a subclass starts from.
    default_qp = QPOptions()

    def __init__(self, qp: QPOptions | None = None) -> None:
        if qp is not None and not isinstance(qp, QPOptions):
            raise ConfigurationError(f"qp must be a QPOptions, got {qp!r}")
        self.qp = type(self).default_qp if qp is None else qp
        self.period = self.qp.dt  # the control period the bounds use; reset() sets it when None
        self.contacts: tuple[Any, ...] = ()
        self._contact_qp: ContactQP | None = None

    @classmethod
    def from_options(cls, **options: Any) -> Controller:
        """The controller from flat options: the :data:`QP_OPTIONS` among them over
        :attr:`default_qp`, the rest the subclass's own."""
        qp = {name: options.pop(name) for name in QP_OPTIONS if name in options}
        return cls(**options, qp=replace(cls.default_qp, **qp))

    joint_limits = property(lambda self: self.qp.joint_limits)
    velocity_limits = property(lambda self: self.qp.velocity_limits)
    horizon = property(lambda self: self.qp.horizon)
    dt = property(lambda self: self.qp.dt)

    def options(self) -> dict[str, Any]:
        own = {name: getattr(self, name) for name in self.own_options}
        return {**own, **asdict(self.qp)}

    def torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Torques | np.ndarray:
        """The optimum of the QP the step states (:meth:`stated_qp`), or the fallback where it has
        none; a controller that solves more than one QP per step (``hqp``) writes its own."""
        qp = self.stated_qp(kin, terms, alpha)
        if qp is None:
            raise NotImplementedError(f"{self.name} states no QP: it writes its own torques()")
        qdd, why = self._qp.solve(qp.H, qp.g, qp.mass, qp.lower, qp.upper, qp.lbx, qp.ubx)
        if qdd is None:
            return self._fallback(kin, why)
        # the QP holds the torque bounds to its tolerance; clipping removes that residue
        return qp.torques(qdd)

    def stated(self, kin: Kinematics, H: np.ndarray, g: np.ndarray) -> StatedQP:
        """The step's QP in ``qdd`` with objective ``(H, g)`` and the robot's limits: torques
        ``M qdd + f`` within the effort limits, ``qdd`` within the joint bounds."""
        lo, hi = self._bounds(kin)
        bias = kin.bias
        return StatedQP(H, g, kin.inertia, -self._effort - bias, self._effort - bias, lo, hi, bias, self._effort)

    def new_qp(self, n: int, n_in: int) -> WarmQP | DaqpQP | QpsolversQP:
        """A QP of ``n`` variables and ``n_in`` rows, solved as :attr:`qp` says."""
        qp = self.qp
        return make_qp(qp.qp_solver, n, n_in, qp.eps_abs, qp.max_iter, qp.reuse_active_set)

    def _prepare(self, robot: Robot, n: int, n_in: int, dt: float) -> None:
        """A fresh QP of ``n`` variables and ``n_in`` rows, the bounds (for the control period
        ``dt`` unless the ``dt`` option fixes one) and the torque limits."""
        self.period = self.qp.dt if self.qp.dt is not None else float(dt)
        self._qp = self.new_qp(n, n_in)
        self._bounds = self._acceleration_bounds(robot)
        self._effort = np.asarray(robot.effort_limit, dtype=float)
        self._joint_names = list(robot.joint_names)[-robot.nv :]
        self._diagnosis: DaqpQP | None = None

    def _fallback(self, kin: Kinematics, why: str | None) -> Torques:
        """The torque applied when the QP fails: gravity compensation clipped to the limits; the
        reason says what the solver said and, from the elastic QP of the step's limits
        (:func:`.elastic.relax`), which limits conflict, or that they do not and the solver's
        report was false."""
        if self._diagnosis is None:
            self._diagnosis = DaqpQP(2 * kin.robot.nv, 3 * kin.robot.nv)
        lo, hi = self._bounds(kin)
        low, up = -self._effort - kin.bias, self._effort - kin.bias
        return self._failed(kin, why, relax(self._diagnosis, lo, hi, kin.inertia, low, up))

    # -- on contacts: one QP over accelerations and wrenches (uf-qp, ghc) ------------------------
    def hold_contacts(self, contacts: Sequence[Any]) -> None:
        """Stand on ``contacts`` from the next :meth:`reset` on (a controller that
        :attr:`stands_on_contacts`): the step's QP is over the joint accelerations and the contact
        wrenches (:class:`~softprio_qp.controllers.contact_qp.ContactQP`), its torques zero on a
        floating base; in the symbolic form the same QP (:meth:`symbolic_standing`)."""
        if contacts and not self.stands_on_contacts:
            super().hold_contacts(contacts)  # refuses, naming the controllers that can
        self.contacts = tuple(contacts)

    def _prepare_contacts(self, robot: Robot) -> None:
        """The contact QP and its solver for the next rollout (none without contacts)."""
        self._contact_qp = None
        if self.contacts:
            self._contact_qp = ContactQP(robot, self.contacts)
            self._contact_solver = self.new_qp(robot.nv + self._contact_qp.n_wrench, self._contact_qp.n_rows)

    def contact_objective(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Any:
        """On contacts, the step's objective as ``((H, g), metric, (c, r))``: its task part in
        ``qdd`` and how it weighs the torques (:func:`~.contact_qp.torque_objective`)."""
        raise NotImplementedError(f"{self.name} writes no objective on contacts")

    def stated_contact_qp(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> tuple[np.ndarray, ...] | None:
        """On contacts, the QP the step solves over ``x = (qdd, f)`` as ``(H, g, C, l, u, lbx,
        ubx)`` (:meth:`~softprio_qp.controllers.contact_qp.ContactQP.problem`; its torques
        :meth:`contact_torques`); ``None`` on a fixed base."""
        if self._contact_qp is None:
            return None
        task, metric, weights = self.contact_objective(kin, terms, alpha)
        return self._contact_qp.problem(kin, task, metric, weights, self._bounds(kin))

    def contact_torques(self, x: np.ndarray) -> np.ndarray:
        """The torques of a solution ``x`` of :meth:`stated_contact_qp`'s last QP."""
        assert self._contact_qp is not None
        return self._contact_qp.torques(x)

    def _standing_torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Torques | np.ndarray:
        """The optimum of :meth:`stated_contact_qp`, or the standing fallback where it has none."""
        problem = self.stated_contact_qp(kin, terms, alpha)
        assert problem is not None and self._contact_qp is not None
        x, why = self._contact_solver.solve(*problem)
        if x is None:
            return self._fallback_standing(kin, why)
        return self._contact_qp.torques(x)

    def _fallback_standing(self, kin: Kinematics, why: str | None) -> Torques:
        """The torque applied when a QP on contacts fails: the actuated joints' gravity
        compensation clipped to the limits (none on a floating base), with the solver's reason."""
        u = np.clip(np.where(kin.robot.actuated, kin.bias, 0.0), -self._effort, self._effort)
        return Torques(u, why or "the contact QP failed")

    def _failed(self, kin: Kinematics, why: str | None, relaxation: Relaxation | None) -> Torques:
        """:meth:`_fallback` with the step's elastic QP already solved (``None``: it failed too)."""
        u = np.clip(kin.bias, -self._effort, self._effort)
        cause = explain(relaxation, self._joint_names, self._bounds.sources(kin))
        return Torques(u, f"{why or 'the QP failed'}; {cause}")

    def symbolic_standing(
        self,
        skin: SymbolicKinematics,
        task: tuple[ca.SX, ca.SX],
        metric: str,
        weights: tuple[ca.SX, ca.SX],
        qp: SymbolicQP,
    ) -> ca.SX:
        """The symbolic twin of :meth:`_standing_torques`: the contact QP over ``(qdd, f)``
        (:meth:`~.contact_qp.ContactQP.symbolic_problem`) from its task part ``task`` in ``qdd``,
        solved by DAQP in the generated code; its torques, or the standing fallback (the
        actuated joints' gravity compensation, clipped) where it failed."""
        assert self._contact_qp is not None
        problem = self._contact_qp.symbolic_problem(skin, task, metric, weights, self.symbolic_bounds(skin))
        H, g, C, lower, upper, lbx, ubx = problem
        x, failed, _ = qp.solve(H, g, C, lower, upper, lbx, ubx)
        effort = self.symbolic_effort(skin)
        fallback = ca.fmin(ca.fmax(skin.bias * ca.DM(skin.robot.actuated.astype(float)), -effort), effort)
        return ca.if_else(failed, fallback, self._contact_qp.symbolic_torques(skin, x))

    @staticmethod
    def symbolic_effort(skin: SymbolicKinematics) -> ca.DM:
        """The effort limits as a constant of the symbolic form (an infinite one as :data:`BIG`)."""
        return ca.DM(np.minimum(skin.robot.effort_limit, BIG))

    def symbolic_limited(self, skin: SymbolicKinematics, torque: ca.SX, failed: ca.SX) -> ca.SX:
        """The symbolic twin of the numeric ending: ``torque`` clipped to the effort limits, or
        the fallback (gravity compensation clipped) where the QP ``failed``."""
        effort = self.symbolic_effort(skin)

        def clip(x: ca.SX) -> ca.SX:
            return ca.fmin(ca.fmax(x, -effort), effort)

        return ca.if_else(failed, clip(skin.bias), clip(torque))

    def symbolic_bounds(self, skin: SymbolicKinematics) -> tuple[ca.SX, ca.SX]:
        """``(lo, hi)`` on ``qdd`` as CasADi expressions (:meth:`AccelerationBounds.symbolic`), for
        the period of the last :meth:`reset`."""
        if self.period is None:
            raise ConfigurationError(f"{self.name}: reset(robot, tasks, dt) before building the symbolic form")
        return self._acceleration_bounds(skin.robot).symbolic(skin)

    def _acceleration_bounds(self, robot: Robot) -> AccelerationBounds:
        """The joint bounds on ``qdd`` as :attr:`qp` says, for the period of the last reset."""
        assert self.period is not None
        return AccelerationBounds(
            robot, self.period, self.horizon, velocity=self.velocity_limits, position=self.joint_limits,
            path=self.qp.joint_bound == "path", velocity_horizon=self.qp.velocity_horizon,
        )  # fmt: skip

    @property
    def enforces(self) -> frozenset[str]:
        limits = {"torque-limit"}
        if self.joint_limits:
            limits.add("joint-limit")
        if self.velocity_limits:
            limits.add("velocity-limit")
        return frozenset(limits)
