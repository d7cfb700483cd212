"""What the QP controllers share: their QP options, the solver, the bounds, the failure path.

The solvers are in :mod:`.qp_solvers`, the joint-limit bounds in :mod:`.bounds`. The bounds and
the failure path have symbolic forms beside their numeric ones; in compiled code the QP itself
is DAQP's (:mod:`softprio_qp.compiled.qp`).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..constraints import BIG
from ..errors import ConfigurationError, check_choice, check_flag
from ..kinematics import Kinematics
from ..robots import Robot
from ..symbolic import SymbolicKinematics
from .base import Controller, Torques
from .bounds import AccelerationBounds
from .qp_solvers import make_qp, qp_solver_names


class QPController(Controller):
    """What ``uf-qp`` and ``ghc`` share: the robot's limits, the QP backend, the failure path.

    Subclasses pass these options on to this constructor and call :meth:`_prepare` in ``reset``.

    Args:
        joint_limits: Bound ``qdd`` so joint positions stay in range over ``horizon`` steps.
        velocity_limits: Bound ``qdd`` so joint speeds stay under their limits.
        horizon: Control periods the position bound looks ahead.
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
    """

    #: The subclass's own options, reported by :meth:`options` with the QP options.
    own_options: tuple[str, ...] = ()

    def __init__(
        self,
        joint_limits: bool = True,
        velocity_limits: bool = True,
        horizon: int = 10,
        dt: float | None = None,
        eps_abs: float = 1e-7,
        max_iter: int = 1000,
        qp_solver: str = "proxsuite",
        reuse_active_set: bool = True,
    ) -> None:
        if horizon < 1 or (dt is not None and not dt > 0.0):
            raise ConfigurationError("horizon must be >= 1 and dt positive (or None: the rollout's period)")
        check_choice("qp_solver", qp_solver, qp_solver_names())
        self.joint_limits = check_flag("joint_limits", joint_limits)
        self.velocity_limits = check_flag("velocity_limits", velocity_limits)
        self.horizon = int(horizon)
        self.dt = None if dt is None else float(dt)
        self.period = self.dt  # the control period the bounds use; reset() sets it when None
        self.eps_abs = float(eps_abs)
        self.max_iter = int(max_iter)
        self.qp_solver = qp_solver
        self.reuse_active_set = check_flag("reuse_active_set", reuse_active_set)

    def options(self) -> dict[str, Any]:
        names = (*self.own_options, "joint_limits", "velocity_limits", "horizon", "dt", "eps_abs", "max_iter")
        return {name: getattr(self, name) for name in (*names, "qp_solver", "reuse_active_set")}

    def _prepare(self, robot: Robot, n: int, n_in: int, dt: float) -> None:
        """A fresh QP of ``n`` variables and ``n_in`` rows, the bounds (for the control period
        ``dt`` unless the ``dt`` option fixes one) and the torque limits."""
        self.period = self.dt if self.dt is not None else float(dt)
        self._qp = make_qp(self.qp_solver, n, n_in, self.eps_abs, self.max_iter, self.reuse_active_set)
        self._bounds = AccelerationBounds(
            robot, self.period, self.horizon, velocity=self.velocity_limits, position=self.joint_limits
        )
        self._effort = np.asarray(robot.effort_limit, dtype=float)

    def _fallback(self, kin: Kinematics, why: str | None) -> Torques:
        """The torque applied when the QP fails: gravity compensation clipped to the limits."""
        return Torques(np.clip(kin.bias, -self._effort, self._effort), why or "the QP failed")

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
        bounds = AccelerationBounds(
            skin.robot, self.period, self.horizon, velocity=self.velocity_limits, position=self.joint_limits
        )
        return bounds.symbolic(skin)

    @property
    def enforces(self) -> frozenset[str]:
        limits = {"torque-limit"}
        if self.joint_limits:
            limits.add("joint-limit")
        if self.velocity_limits:
            limits.add("velocity-limit")
        return frozenset(limits)
