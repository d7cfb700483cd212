"""The weighted UF as a QP (``uf-qp``): soft priorities with torque and joint limits enforced.

Over ``(qdd, u)``::

    min  sum_i alpha_i ( |A_i qdd - b_i|^2 + u^T N u / lambda_i )
    s.t. M qdd + f = u,   -tau_max <= u <= tau_max,   qdd_lo <= qdd <= qdd_hi

with ``N`` one of the UF metrics and ``qdd_lo, qdd_hi`` the joint position and velocity limits
as bounds on the next acceleration (:class:`~softprio_qp.controllers.qp.AccelerationBounds`).
With one task and no active bound this is eq. 5, so its solution is eq. 6; with several it is
the minimiser of the weighted sum (not the weighted sum of minimisers, which ``uf`` computes).

The QP is solved over ``qdd`` alone, with ``u = M qdd + f`` substituted: the same minimiser,
half the variables and no equality (``u^T M^-1 u`` becomes ``qdd^T M qdd + 2 f^T qdd`` + const,
so no inverse is needed for the operational-space metric), and the torque limits become
``-tau_max - f <= M qdd <= tau_max - f``. One ProxSuite dense QP per rollout, updated and
warm-started every step; in compiled code (:meth:`UFQPController.symbolic_torques`) the same
QP, assembled by the same formulas, is DAQP's. On contacts the QP is over ``(qdd, f)``
(:mod:`~softprio_qp.controllers.contact_qp`), in both forms.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import casadi as ca
import numpy as np

from ..errors import ConfigurationError, check_number
from ..kinematics import Kinematics
from ..robots import Robot
from ..stack import SymbolicTaskStack, TaskStack
from ..symbolic import SymbolicKinematics
from ..symbolic_qp import SymbolicQP
from ..tasks import Task
from .base import StatedQP, Torques, register
from .qp import QPController, QPOptions
from .uf import MAX_LAMBDA, _resolve_metric


@register("uf-qp")
class UFQPController(QPController):
    """Weighted UF objective, minimised as one QP with the robot's limits.

    Args:
        metric: ``"minimum-torque"``, ``"operational-space"`` or ``"resolved-acceleration"``.
        lam: ``lambda_i``, one for all tasks or one per task.
        regularization: Weight of ``|u|^2`` added to the objective when every priority is 0, so
            the QP stays strictly convex and picks the smallest torque. It is not put on
            ``qdd``: the light wrist joints have large null-space accelerations, and even 1e-9
            on ``|qdd|^2`` moved the solution by 2 % there.
        qp: The :class:`~softprio_qp.controllers.qp.QPOptions` (``joint_limits``,
            ``velocity_limits``, ``horizon``, ``dt``, ``eps_abs`` 1e-7, ...); flat on the command
            line (``--option eps_abs=1e-8``).
    """

    own_options = ("metric", "lam", "regularization")
    stands_on_contacts = True
    compiles_on_contacts = True

    def __init__(
        self,
        metric: str = "operational-space",
        lam: float | Sequence[float] = 100.0,
        regularization: float = 1e-9,
        *,
        qp: QPOptions | None = None,
    ) -> None:
        self.metric = _resolve_metric(metric)
        lam_array = np.atleast_1d(np.asarray(lam, dtype=float))
        if not np.all((lam_array > 0.0) & (lam_array <= MAX_LAMBDA)):
            raise ConfigurationError(f"lam must be in (0, {MAX_LAMBDA:g}] (one or one per task), got {lam}")
        regularization = check_number("regularization", regularization, 0.0, 1e6, low_open=True)
        super().__init__(qp)
        self.lam = lam_array
        self.regularization = float(regularization)

    def reset(self, robot: Robot, tasks: Sequence[Task], dt: float) -> None:
        n_tasks = len(tasks)
        if self.lam.size not in (1, n_tasks):
            raise ConfigurationError(f"lam has {self.lam.size} values for {n_tasks} tasks")
        self._inv_lam = 1.0 / np.broadcast_to(self.lam, (n_tasks,))
        self._row_task = np.repeat(np.arange(n_tasks), [t.dim for t in tasks])
        nv = robot.nv
        self._nv = nv
        self._prepare(robot, nv, nv, dt)
        self._diag = np.diag_indices(nv)
        self._prepare_contacts(robot)

    def torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Torques | np.ndarray:
        """The optimum of the step's QP: over ``qdd`` (:meth:`stated_qp`), or over ``qdd`` and the
        contact wrenches when the controller stands on contacts."""
        if self._contact_qp is None:
            return super().torques(kin, terms, alpha)
        return self._standing_torques(kin, terms, alpha)

    def contact_objective(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Any:
        """The weighted task objective in ``qdd`` and the torques in the controller's metric."""
        return self._task_objective(terms, alpha), self.metric, self._torque_weights(alpha)

    def _task_objective(self, terms: TaskStack, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H, g)`` of ``sum_i alpha_i |A_i qdd - b_i|^2``."""
        A, b = terms.A, terms.b
        weight = alpha[self._row_task]  # alpha_i of each row
        return 2.0 * (A.T @ (weight[:, None] * A)), -2.0 * (A.T @ (weight * b))

    def _torque_weights(self, alpha: np.ndarray) -> tuple[float, float]:
        """``(c, r)``: the metric's weight ``c = sum_i alpha_i / lambda_i`` and the plain ``|u|^2``
        weight ``r`` (``c`` itself for the minimum-torque metric; the regularisation when every
        priority is 0)."""
        c = float(np.dot(alpha, self._inv_lam))
        r = 0.0
        if c <= 1e-12:
            r += self.regularization
        return c, r

    def stated_qp(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> StatedQP | None:
        """The weighted UF objective in ``qdd`` with the robot's limits (``None`` on contacts:
        that QP is :meth:`stated_contact_qp`)."""
        if self._contact_qp is not None:
            return None
        H, g = self._task_objective(terms, alpha)
        # c u^T N u with u = M qdd + f, c = sum_i alpha_i / lambda_i; plus r |u|^2
        c = float(np.dot(alpha, self._inv_lam))
        bias = kin.bias
        if self.metric == "operational-space":  # N = M^-1: qdd^T M qdd + 2 f^T qdd
            H += (2.0 * c) * kin.inertia
            g += (2.0 * c) * bias
        elif self.metric == "resolved-acceleration":  # N = M^-2: |qdd + M^-1 f|^2
            H[self._diag] += 2.0 * c
            g += (2.0 * c) * kin.solve_inertia(bias)
        # N = I (and the regularisation r |u|^2, which only matters when every alpha is 0):
        # |M qdd + f|^2
        r = c if self.metric == "minimum-torque" else 0.0
        if c <= 1e-12:
            r += self.regularization
        if r > 0.0:
            mass = kin.inertia
            H += (2.0 * r) * (mass @ mass)
            g += (2.0 * r) * kin.inertia_times(bias)
        return self.stated(kin, H, g)

    # -- symbolic form ---------------------------------------------------------------------------
    def parameters(self, n_tasks: int) -> np.ndarray:
        if self.lam.size not in (1, n_tasks):
            raise ConfigurationError(f"lam has {self.lam.size} values for {n_tasks} tasks")
        return cast("np.ndarray", 1.0 / np.broadcast_to(self.lam, (n_tasks,)))  # 1 / lambda_i

    def symbolic_torques(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, params: ca.SX, qp: SymbolicQP
    ) -> ca.SX:
        A, b = terms.A, terms.b
        weight = ca.vertcat(*[alpha[int(i)] for i in terms.row_task])  # alpha_i of each row
        H = 2.0 * (A.T @ (ca.repmat(weight, 1, A.shape[1]) * A))
        g = -2.0 * (A.T @ (weight * b))
        c = ca.dot(alpha, params)  # sum_i alpha_i / lambda_i
        if self._contact_qp is not None:  # over (qdd, f), the torques weighed as _torque_weights
            r_standing = ca.if_else(c <= 1e-12, self.regularization, 0.0)
            return self.symbolic_standing(skin, (H, g), self.metric, (c, r_standing), qp)
        mass, bias = skin.inertia, skin.bias
        if self.metric == "operational-space":
            H += (2.0 * c) * mass
            g += (2.0 * c) * bias
        elif self.metric == "resolved-acceleration":
            H += (2.0 * c) * ca.SX.eye(mass.shape[0])
            g += (2.0 * c) * skin.solve_inertia(bias)
        r = (c if self.metric == "minimum-torque" else 0.0) + ca.if_else(c <= 1e-12, self.regularization, 0.0)
        H += (2.0 * r) * (mass @ mass)
        g += (2.0 * r) * (mass @ bias)
        lo, hi = self.symbolic_bounds(skin)
        effort = self.symbolic_effort(skin)
        qdd, failed, _ = qp.solve(H, g, mass, -effort - bias, effort - bias, lo, hi)
        return self.symbolic_limited(skin, mass @ qdd + bias, failed)
