"""The regularized Unified Framework controller (paper eq. 6) with soft priorities (eq. 8).

For task ``i`` with rows ``A_i qdd = b_i`` and ``M_i = A_i M^-1``::

    u_i = N_i^-1 M_i^T (I / lambda_i + M_i N_i^-1 M_i^T)^-1 (b_i + M_i f)      # eq. 6
    u   = sum_i alpha_i(t) u_i                                                 # eq. 8

with the metric ``N`` one of (Peters et al. 2008):

=========================  ==========  =======================  ====================
``metric``                 ``N``       ``N^-1 M_i^T``           ``M_i N^-1 M_i^T``
=========================  ==========  =======================  ====================
``minimum-torque``         ``I``       ``M^-1 A_i^T``           ``A_i M^-2 A_i^T``
``operational-space``      ``M^-1``    ``A_i^T``                ``A_i M^-1 A_i^T``
``resolved-acceleration``  ``M^-2``    ``M A_i^T``              ``A_i A_i^T``
=========================  ==========  =======================  ====================

One Cholesky solve gives ``M^-1 [A^T | f]`` for all task rows at once; the small systems of all
tasks are solved together as one block-diagonal positive definite system. The symbolic form
(:meth:`UFController.symbolic_torques`) writes the same law task by task in CasADi.

On contacts (:meth:`UFController.hold_contacts`) the same closed form runs on the
contact-consistent dynamics ``qdd = B tau + c`` of the actuated torques ``tau``
(:mod:`~softprio_qp.controllers.contact_dynamics`, Aghili 2005): ``M_i = A_i B`` replaces
``A_i M^-1``, ``-c`` the bias acceleration ``M^-1 f``, and the metric acts on the actuated
torques (``S N S^T``). ``u_i`` is then the minimiser of ``|tau|_N^2 + lambda_i |A_i qdd - b_i|^2``
over the torques, accelerations and wrenches that satisfy the dynamics and hold the contacts;
with ``bias="once"`` the torque that holds the robot still (the least-norm ``tau`` of least
``|qdd|``, :func:`~.contact_dynamics.holding_torque`) replaces ``f``. The closed form cannot keep
the wrenches inside the contacts' conditions: the simulator checks them at every step, and a
wrench outside them is a fall. The symbolic form stands on contacts too, from the same
:func:`~.contact_dynamics.contact_dynamics` in CasADi.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast, overload

import casadi as ca
import numpy as np
from scipy.linalg import cho_factor, cho_solve, lapack

from ..errors import ConfigurationError, check_choice, check_flag, check_number
from ..kinematics import Kinematics
from ..robots import Robot
from ..stack import SymbolicTaskStack, TaskStack
from ..symbolic import SymbolicKinematics
from ..symbolic_linalg import cholesky_lower, cholesky_solve, smallest_eigenvalue, solve_factored
from ..symbolic_qp import SymbolicQP
from ..tasks import Task
from .base import Controller, register
from .contact_dynamics import ContactDynamics, contact_dynamics, holding_torque
from .contact_qp import ContactQP

METRICS = {
    "minimum-torque": "minimum-torque",
    "I": "minimum-torque",
    "operational-space": "operational-space",
    "M^-1": "operational-space",
    "resolved-acceleration": "resolved-acceleration",
    "M^-2": "resolved-acceleration",
}


BIAS = ("per-task", "once")


def _resolve_metric(metric: str) -> str:
    return METRICS[check_choice("UF metric", metric, METRICS)]


#: The largest regularisation ``lambda`` (eq. 5): past it the closed form is eq. 4's to rounding.
MAX_LAMBDA = 1e12


@register("uf")
class UFController(Controller):
    """Regularized UF closed form summed with soft priorities.

    Args:
        metric: The weight ``N`` of eq. 6: ``"minimum-torque"`` (``I``),
            ``"operational-space"`` (``M^-1``) or ``"resolved-acceleration"`` (``M^-2``).
        lam: Regularisation ``lambda_i``, one value for all tasks or one per task. Larger is
            closer to the exact UF of eq. 4.
        adaptive: Lower ``lambda_i`` near singularities: with ``s`` the smallest singular
            value of ``M_i N^-1 M_i^T``, ``1 / lambda_i = 1 / lam + damping (1 - (s / epsilon)^2)``
            when ``s < epsilon`` (Nakamura-style damping, paper ref. [17]).
        epsilon: Singular-value threshold of the adaptive rule.
        damping: Largest extra damping ``1 / lambda`` of the adaptive rule.
        bias: ``"per-task"`` (the paper's eq. 8: each ``u_i`` cancels the bias forces ``f`` in
            its own task's range, scaled by ``alpha_i``, so the sum over- or under-compensates
            gravity wherever the weighted ranges overlap or leave a gap) or ``"once"`` (a variant:
            ``u = f + sum_i alpha_i u_i`` with each ``u_i`` solving for ``b_i`` alone, so gravity
            and Coriolis forces are cancelled exactly once, in every direction, whatever the
            weights; the null space of all tasks then moves only under the tasks' torques).
    """

    stands_on_contacts = True
    compiles_on_contacts = True

    def __init__(
        self,
        metric: str = "operational-space",
        lam: float | Sequence[float] = 100.0,
        adaptive: bool = False,
        epsilon: float = 1e-2,
        damping: float = 1e-1,
        bias: str = "per-task",
    ) -> None:
        self.metric = _resolve_metric(metric)
        lam_array = np.atleast_1d(np.asarray(lam, dtype=float))
        if lam_array.ndim != 1 or not np.all((lam_array > 0.0) & (lam_array <= MAX_LAMBDA)):
            raise ConfigurationError(f"lam must be in (0, {MAX_LAMBDA:g}] (one or one per task), got {lam}")
        self.lam = lam_array
        self.adaptive = check_flag("adaptive", adaptive)
        self.epsilon = check_number("epsilon", epsilon, 0.0, 1e6, low_open=True)
        self.damping = check_number("damping", damping, 0.0, 1e12)
        self.bias = check_choice("UF bias rule", bias, BIAS)
        self._mask = np.zeros((0, 0))
        self.contacts: tuple[Any, ...] = ()
        self._contact: ContactQP | None = None

    def options(self) -> dict[str, Any]:
        return {
            "metric": self.metric,
            "lam": self.lam.tolist(),
            "adaptive": self.adaptive,
            "epsilon": self.epsilon,
            "damping": self.damping,
            "bias": self.bias,
        }

    def reset(self, robot: Robot, tasks: Sequence[Task], dt: float) -> None:
        n_tasks = len(tasks)
        if self.lam.size not in (1, n_tasks):
            raise ConfigurationError(f"lam has {self.lam.size} values for {n_tasks} tasks")
        lam = np.broadcast_to(self.lam, (n_tasks,))
        dims = [t.dim for t in tasks]
        rows = int(sum(dims))
        row_task = np.repeat(np.arange(n_tasks), dims)
        self._row_task = row_task
        self._mask = (row_task[:, None] == row_task[None, :]).astype(float)  # block diagonal
        self._inv_lam_rows = 1.0 / lam[row_task]
        self._inv_lam_matrix = np.diag(self._inv_lam_rows)
        self._diag = np.arange(rows)
        self._slices = []
        start = 0
        for d in dims:
            self._slices.append(slice(start, start + d))
            start += d
        self._rhs = np.zeros((robot.nv, rows + 1))
        self._contact = ContactQP(robot, self.contacts) if self.contacts else None

    def hold_contacts(self, contacts: Sequence[Any]) -> None:
        """Stand on ``contacts`` from the next :meth:`reset` on: the closed form on the
        contact-consistent dynamics (the module's docstring), no torque on a floating base."""
        self.contacts = tuple(contacts)

    def torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> np.ndarray:
        if self._contact is not None:
            return self._standing_torques(kin, terms, alpha)
        A, b = terms.A, terms.b
        metric = self.metric
        once = self.bias == "once"
        if metric == "resolved-acceleration":
            # G = A A^T and u = M A^T y; M^-1 f only for eq. 8's per-task bias compensation
            minv_f = None if once else kin.solve_inertia(kin.bias)
            gram = A @ A.T
        else:
            rows = A.shape[0]
            rhs = self._rhs
            rhs[:, :rows] = A.T
            rhs[:, rows] = kin.bias
            sol = kin.solve_inertia(rhs)  # M^-1 [A^T | f], one Cholesky solve for all rows
            minv_at, minv_f = sol[:, :rows], sol[:, rows]
            gram = A @ minv_at if metric == "operational-space" else minv_at.T @ minv_at
        gram *= self._mask  # block diagonal: one M_i N^-1 M_i^T per task
        if self.adaptive:
            gram[self._diag, self._diag] += self._adaptive_inv_lam(gram)
        else:
            gram += self._inv_lam_matrix  # + I / lambda_i
        task_rhs = b if once or minv_f is None else b + A @ minv_f  # b_i (+ M_i f for eq. 8)
        y = lapack.dposv(gram, task_rhs, overwrite_a=1)[1]  # eq. 6, all tasks at once
        weighted = alpha[self._row_task] * y  # eq. 8: alpha_i per row
        if metric == "operational-space":
            u = A.T @ weighted  # N^-1 M_i^T = A_i^T
        elif metric == "resolved-acceleration":
            u = kin.inertia_times(A.T @ weighted)  # N^-1 M_i^T = M A_i^T
        else:
            u = minv_at @ weighted  # N^-1 M_i^T = M^-1 A_i^T
        return cast("np.ndarray", u + kin.bias if once else u)

    def _standing_torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> np.ndarray:
        """Eq. 6 and eq. 8 on contacts: ``M_i = A_i B`` in the actuated torques (nv,: zero on a
        floating base)."""
        assert self._contact is not None
        jacobian, drift = self._contact.jacobian_and_drift(kin)
        dyn = contact_dynamics(kin, jacobian, drift)
        A, b = terms.A, terms.b
        mapped = A @ dyn.B  # every task's M_i = A_i B, stacked
        metric = self._actuated_metric(dyn)
        n_inv_mt = mapped.T if metric is None else cho_solve(cho_factor(metric), mapped.T)  # N^-1 M_i^T
        gram = (mapped @ n_inv_mt) * self._mask  # block diagonal: one M_i N^-1 M_i^T per task
        if self.adaptive:
            gram[self._diag, self._diag] += self._adaptive_inv_lam(gram)
        else:
            gram += self._inv_lam_matrix
        once = self.bias == "once"
        y = lapack.dposv(gram, b if once else b - A @ dyn.c, overwrite_a=1)[1]  # eq. 6, all tasks
        tau = n_inv_mt @ (alpha[self._row_task] * y)  # eq. 8
        if once:  # the torque that holds the robot still: least |qdd|, then least |tau|
            tau = tau + holding_torque(kin, jacobian, drift)
        return dyn.torques(tau)

    def _actuated_metric(self, dyn: ContactDynamics[Any]) -> Any:
        """``S N S^T`` on the actuated torques, in the form of ``dyn``; ``None`` for ``N = I``."""
        if self.metric == "minimum-torque":
            return None
        minv_s = dyn.minv_select
        if self.metric == "operational-space":
            return minv_s[[int(i) for i in np.flatnonzero(dyn.select.any(axis=1))], :]  # S M^-1 S^T
        return minv_s.T @ minv_s

    def _adaptive_inv_lam(self, gram: np.ndarray) -> np.ndarray:
        inv_lam = self._inv_lam_rows.copy()
        for s in self._slices:
            inv_lam[s] += self._adaptive_extra(float(np.linalg.eigvalsh(gram[s, s])[0]))
        return cast("np.ndarray", inv_lam)

    @overload
    def _adaptive_extra(self, smallest: float) -> float: ...
    @overload
    def _adaptive_extra(self, smallest: ca.SX) -> ca.SX: ...
    def _adaptive_extra(self, smallest: float | ca.SX) -> float | ca.SX:
        """The extra damping ``damping (1 - (s / epsilon)^2)`` for ``s < epsilon``, else 0, of the
        smallest eigenvalue ``s`` (numeric or symbolic: one definition for both forms)."""
        if isinstance(smallest, ca.SX):
            ratio = ca.fmax(smallest, 0.0) / self.epsilon
            return ca.if_else(smallest < self.epsilon, self.damping * (1.0 - ratio**2), 0.0)
        if smallest >= self.epsilon:
            return 0.0
        return self.damping * (1.0 - (max(smallest, 0.0) / self.epsilon) ** 2)

    # -- symbolic form ---------------------------------------------------------------------------
    def parameters(self, n_tasks: int) -> np.ndarray:
        if self.lam.size not in (1, n_tasks):
            raise ConfigurationError(f"lam has {self.lam.size} values for {n_tasks} tasks")
        return cast("np.ndarray", 1.0 / np.broadcast_to(self.lam, (n_tasks,)))  # 1 / lambda_i

    def symbolic_torques(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, params: ca.SX, qp: SymbolicQP
    ) -> ca.SX:
        if self._contact is not None:
            return self._symbolic_standing(skin, terms, alpha, params)
        metric = self.metric
        once = self.bias == "once"
        minv_f = None if once else skin.solve_inertia(skin.bias)
        u = skin.bias if once else ca.SX.zeros(skin.theta.shape[0])
        for i, (a_i, b_i) in enumerate(terms.blocks):
            rhs = b_i if once else b_i + a_i @ minv_f  # b_i (+ M_i f for eq. 8)
            if metric == "resolved-acceleration":
                gram = a_i @ a_i.T
            else:
                minv_at = skin.solve_inertia(a_i.T)
                gram = a_i @ minv_at if metric == "operational-space" else minv_at.T @ minv_at
            inv_lam = params[i]
            if self.adaptive:
                inv_lam = inv_lam + self._adaptive_extra(smallest_eigenvalue(gram))
            y = cholesky_solve(gram + inv_lam * ca.SX.eye(a_i.shape[0]), rhs)  # eq. 6
            weighted = alpha[i] * y  # eq. 8
            if metric == "operational-space":
                u += a_i.T @ weighted
            elif metric == "resolved-acceleration":
                u += skin.inertia_times(a_i.T @ weighted)
            else:
                u += minv_at @ weighted
        return u

    def _symbolic_standing(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, params: ca.SX
    ) -> ca.SX:
        """The symbolic twin of :meth:`_standing_torques`, task by task: the closed form on the
        contact-consistent dynamics (the same :func:`~.contact_dynamics.contact_dynamics` and
        :func:`~.contact_dynamics.holding_torque`, in CasADi)."""
        assert self._contact is not None
        jacobian, drift = self._contact.jacobian_and_drift(skin)
        dyn = contact_dynamics(skin, jacobian, drift)
        metric = self._actuated_metric(dyn)
        factor = None if metric is None else cholesky_lower(metric)
        once = self.bias == "once"
        tau = holding_torque(skin, jacobian, drift) if once else ca.SX.zeros(dyn.select.shape[1])
        for i, (a_i, b_i) in enumerate(terms.blocks):
            mapped = a_i @ dyn.B  # M_i = A_i B
            n_inv_mt = mapped.T if factor is None else solve_factored(factor, mapped.T)  # N^-1 M_i^T
            gram = mapped @ n_inv_mt
            inv_lam = params[i]
            if self.adaptive:
                inv_lam = inv_lam + self._adaptive_extra(smallest_eigenvalue(gram))
            y = cholesky_solve(gram + inv_lam * ca.SX.eye(a_i.shape[0]), b_i if once else b_i - a_i @ dyn.c)
            tau += n_inv_mt @ (alpha[i] * y)  # eq. 6, eq. 8
        return dyn.torques(tau)
