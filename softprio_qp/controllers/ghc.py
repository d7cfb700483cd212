"""Generalized Hierarchical Control (``ghc``), Liu, Tan and Padois 2016: the paper's baseline.

Each task ``i`` gets its own acceleration ``qdd_i`` filtered by its generalized projector
``P_i`` (:mod:`softprio_qp.controllers.projectors`); the robot's acceleration is
``qdd = sum_i P_i qdd_i``. One QP over ``chi = (qdd_1, ..., qdd_nt, u)`` per step::

    min  sum_i |A_i qdd_i - b_i|^2 + w_reg |chi|^2
    s.t. M sum_i P_i qdd_i + f = u,   -tau_max <= u <= tau_max,   qdd_lo <= sum_i P_i qdd_i <= qdd_hi

(``A_i qdd = b_i`` already holds ``Jdot qd`` and the reference, SPEC section 2). It is solved
with ``u = M sum_i P_i qdd_i + f`` substituted (the same minimiser, no equality rows), the torque
limits then reading ``-tau_max - f <= M [P_1 .. P_nt] chi <= tau_max - f``. The learned
priorities are one RBF profile per task pair for ``alpha_ij(t)`` (``alpha_ji = 1 - alpha_ij``)
and optionally one activation profile per task for ``alpha_ii(t)``. With ``pairs="ranking"``
they are one *level* profile ``r_i(t)`` per task instead, and ``alpha_ij = sigmoid(logit r_j -
logit r_i)`` (:func:`~softprio_qp.controllers.projectors.ranked_pair_values`): ``n`` profiles
instead of ``n (n - 1) / 2`` — 12 instead of 66 for a dozen tasks — at the price of pair
priorities that are transitive (a ranking that may change over time, with soft ties).

The symbolic form (:meth:`GHCController.symbolic_torques`) assembles the same QP from the
symbolic projectors and leaves it to DAQP in the generated code.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..constraints import BIG
from ..errors import ConfigurationError, check_choice, check_flag
from ..kinematics import Kinematics
from ..robots import Robot
from ..stack import TaskStack
from ..tasks import Task
from .base import Torques, register
from .projectors import (
    MAX_SYMBOLIC_TASKS,
    generalized_projectors,
    pair_priority_matrix,
    ranked_pair_values,
    symbolic_generalized_projectors,
    symbolic_pair_priority_matrix,
)
from .qp import QPController


@register("ghc")
class GHCController(QPController):
    """Generalized projectors and one ProxSuite QP per step.

    Args:
        metric: ``"identity"`` or ``"inertia"`` (dynamically consistent projectors).
        activations: Also learn ``alpha_ii(t)`` (one more profile per task).
        regularization: ``w_reg`` on every variable.
        rank_tol: Rank rule of the projectors: a row whose Gram-Schmidt residual is at most
            ``rank_tol`` times its norm is dependent.
        pairs: ``"all"`` (one profile per task pair, the paper's) or ``"ranking"`` (one level
            profile per task, the pairs from the levels).
        limits: The QP options of :class:`~softprio_qp.controllers.qp.QPController`
            (``joint_limits``, ``velocity_limits``, ``horizon``, ``dt``, ``eps_abs`` 1e-6 here, ...).
    """

    own_options = ("metric", "activations", "regularization", "rank_tol", "pairs")

    def __init__(
        self,
        metric: str = "identity",
        activations: bool = False,
        regularization: float = 1e-4,
        rank_tol: float = 1e-6,
        pairs: str = "all",
        **limits: Any,
    ) -> None:
        check_choice("GHC metric", metric, ("identity", "inertia"))
        check_choice("GHC pairs", pairs, ("all", "ranking"))
        self.pairs = pairs
        if not regularization > 0.0:
            raise ConfigurationError("regularization must be positive")
        super().__init__(**{"eps_abs": 1e-6, **limits})
        self.metric = metric
        self.activations = check_flag("activations", activations)
        self.regularization = float(regularization)
        self.rank_tol = float(rank_tol)

    def profiles(self, n_tasks: int) -> int:
        pairs = n_tasks if self.pairs == "ranking" else n_tasks * (n_tasks - 1) // 2
        return pairs + (n_tasks if self.activations else 0)

    def _pair_values(self, alpha: Any, n_tasks: int) -> tuple[Any, Any]:
        """The pair values and the activations (or ``None``) from one step's profile values."""
        own = n_tasks if self.pairs == "ranking" else n_tasks * (n_tasks - 1) // 2
        activations = alpha[own:] if self.activations else None
        if self.pairs == "ranking":
            return ranked_pair_values([alpha[k] for k in range(n_tasks)]), activations
        return alpha[:own], activations

    def reset(self, robot: Robot, tasks: Sequence[Task], dt: float) -> None:
        n_tasks = len(tasks)
        if n_tasks < 2:
            raise ConfigurationError("ghc needs at least two tasks (its priorities are per task pair)")
        nv = robot.nv
        self._nt, self._nv = n_tasks, nv
        size = n_tasks * nv
        self._prepare(robot, size, 2 * nv, dt)
        self._H0 = 2.0 * self.regularization * np.eye(size)
        self._C = np.zeros((2 * nv, size))
        self._l = np.zeros(2 * nv)
        self._u = np.zeros(2 * nv)
        self._free = np.full(size, np.inf)
        self.last_projectors: list[np.ndarray] = []

    def priority_matrix(self, alpha: np.ndarray) -> np.ndarray:
        """``alpha[i, j]`` of this step from the profile values."""
        values, activations = self._pair_values(alpha, self._nt)
        return pair_priority_matrix(np.asarray(values, dtype=float), self._nt, activations)

    def torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Torques | np.ndarray:
        nv = self._nv
        jacobians = [terms.A[s] for s in terms.slices]
        chol = kin.cholesky if self.metric == "inertia" else None
        projectors = generalized_projectors(jacobians, self.priority_matrix(alpha), chol, self.rank_tol)
        self.last_projectors = projectors
        stacked = np.hstack(projectors)  # [P_1 .. P_nt], qdd = stacked @ chi, (nv, nt nv)
        mass, bias, w = kin.inertia, kin.bias, self.regularization
        torque_map = mass @ stacked  # u - f = M [P_1 .. P_nt] chi
        H = self._H0 + 2.0 * w * (torque_map.T @ torque_map)  # w |chi|^2 + w |u|^2
        g = 2.0 * w * (torque_map.T @ bias)
        for i, s in enumerate(terms.slices):
            A, b = terms.A[s], terms.b[s]
            block = slice(i * nv, (i + 1) * nv)
            H[block, block] += 2.0 * (A.T @ A)  # |A_i qdd_i - b_i|^2
            g[block] -= 2.0 * (A.T @ b)
        lo, hi = self._bounds(kin)
        C, lower, upper = self._C, self._l, self._u
        C[:nv], lower[:nv], upper[:nv] = stacked, lo, hi
        C[nv:], lower[nv:], upper[nv:] = torque_map, -self._effort - bias, self._effort - bias
        chi, why = self._qp.solve(H, g, C, lower, upper, -self._free, self._free)
        if chi is None:
            return self._fallback(kin, why)
        # the QP holds the torque bounds to its tolerance; clipping removes that residue
        return np.clip(torque_map @ chi + bias, -self._effort, self._effort)

    # -- symbolic form ---------------------------------------------------------------------------
    def symbolic_form(self, n_tasks: int | None = None) -> str | None:
        if n_tasks is not None and n_tasks > MAX_SYMBOLIC_TASKS:
            return f"the symbolic ghc is written for at most {MAX_SYMBOLIC_TASKS} tasks, not {n_tasks}"
        return None

    def symbolic_torques(self, skin: Any, terms: Any, alpha: Any, params: Any, qp: Any) -> Any:
        nt = len(terms)
        if nt > MAX_SYMBOLIC_TASKS:
            raise ConfigurationError(f"the symbolic ghc is written for at most {MAX_SYMBOLIC_TASKS} tasks, got {nt}")
        nv = skin.theta.shape[0]
        values, activations = self._pair_values(alpha, nt)
        priorities = symbolic_pair_priority_matrix(values, nt, activations)
        chol = skin.cholesky if self.metric == "inertia" else None
        jacobians = [a for a, _ in terms.blocks]
        stacked = ca.horzcat(*symbolic_generalized_projectors(jacobians, priorities, chol, self.rank_tol))
        mass, bias, w = skin.inertia, skin.bias, self.regularization
        torque_map = mass @ stacked  # u - f = M [P_1 .. P_nt] chi
        H = 2.0 * w * ca.SX.eye(nt * nv) + 2.0 * w * (torque_map.T @ torque_map)
        g = 2.0 * w * (torque_map.T @ bias)
        blocks_h, blocks_g = [], []
        for a_i, b_i in terms.blocks:
            blocks_h.append(2.0 * (a_i.T @ a_i))
            blocks_g.append(-2.0 * (a_i.T @ b_i))
        H = H + ca.diagcat(*blocks_h)
        g = g + ca.vertcat(*blocks_g)
        lo, hi = self.symbolic_bounds(skin)
        effort = self.symbolic_effort(skin)
        C = ca.vertcat(stacked, torque_map)
        lower = ca.vertcat(lo, -effort - bias)
        upper = ca.vertcat(hi, effort - bias)
        free = ca.DM.ones(nt * nv) * BIG  # no box on chi (the QP treats huge bounds as none)
        chi, failed, (tmap,) = qp.solve(H, g, C, lower, upper, -free, free, carry=(torque_map,))
        return self.symbolic_limited(skin, tmap @ chi + bias, failed)
