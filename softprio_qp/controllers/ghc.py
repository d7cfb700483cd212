"""Generalized Hierarchical Control (``ghc``), Liu, Tan and Padois 2016: the paper's baseline.

Each task ``i`` gets its own acceleration ``qdd_i`` filtered by its generalized projector
``P_i`` (:mod:`softprio_qp.controllers.projectors`); the robot's acceleration is
``qdd = sum_i P_i qdd_i``. One QP over ``chi = (qdd_1, ..., qdd_nt)`` per step::

    min  sum_i |A_i qdd_i - b_i|^2 + w_reg |chi|^2 + w_reg |u|^2
    s.t. u = M sum_i P_i qdd_i + f,   -tau_max <= u <= tau_max,   qdd_lo <= sum_i P_i qdd_i <= qdd_hi

(``A_i qdd = b_i`` already holds ``Jdot qd`` and the reference, SPEC section 2). Only ``z =
sum_i P_i qdd_i`` meets the bounds and the torque, so the QP is solved over ``z`` alone (the same
minimiser, ``nv`` variables instead of ``nt nv``): for a given ``z`` the per-task part
``sum_i |A_i qdd_i - b_i|^2 + w |qdd_i|^2`` under ``sum_i P_i qdd_i = z`` is least at the cost
``(z - c)^T S^-1 (z - c)`` plus a constant, with::

    H_i = A_i^T A_i + w I,   S = sum_i P_i H_i^-1 P_i^T,   c = sum_i P_i H_i^-1 A_i^T b_i

(the unconstrained ``qdd_i = H_i^-1 A_i^T b_i`` give ``c``; moving the sum to ``z`` costs
``(z - c)^T S^-1 (z - c)``), so the QP is::

    min_z  (z - c)^T S^-1 (z - c) + w |M z + f|^2   s.t.  qdd_lo <= z <= qdd_hi,  -tau - f <= M z <= tau - f

the same shape as ``uf-qp``'s. ``S`` is positive definite unless every projector loses a common
direction (priorities saturated at exactly 1); a ridge of :data:`S_RIDGE` times its mean
eigenvalue keeps it invertible there and moves nothing measurable elsewhere. The learned
priorities are one RBF profile per task pair for ``alpha_ij(t)`` (``alpha_ji = 1 - alpha_ij``)
and optionally one activation profile per task for ``alpha_ii(t)``. With ``pairs="ranking"``
they are one *level* profile ``r_i(t)`` per task instead, and ``alpha_ij = sigmoid(logit r_j -
logit r_i)`` (:func:`~softprio_qp.controllers.projectors.ranked_pair_values`): ``n`` profiles
instead of ``n (n - 1) / 2`` — 12 instead of 66 for a dozen tasks — at the price of pair
priorities that are transitive (a ranking that may change over time, with soft ties).

On contacts (:meth:`~.qp.QPController.hold_contacts`) the QP is over ``z`` and the contact
wrenches (:class:`~softprio_qp.controllers.contact_qp.ContactQP`): the same task part
``(z - c)^T S^-1 (z - c)``, ``w |u|^2`` on torques that now hold the wrenches
(``u = M z + h - J_c^T f``), no torque on the floating base, the contacts held, the torque and
joint bounds and each contact's conditions (friction, centre of pressure, yaw torque, least
normal force) as rows. This is Liu, Tan and Padois's formulation for a humanoid on contacts
(accelerations, torques and wrenches in one QP, the equation of motion with the contact
wrenches as its constraint, after Salini, Padois and Bidaud, ICRA 2011), with two differences:
the QP keeps ``z`` and the wrenches as its variables, the torques substituted (the same
minimiser, fewer variables), and the projectors act on the whole velocity space, the base's six
coordinates included, as on a fixed base: a task such as the centre of mass moves through the
base, so a projector of the actuated joints alone could not rank it. Both forms: the symbolic one
hands the same terms to the shared contact QP (:meth:`~.qp.QPController.symbolic_standing`).

The symbolic form (:meth:`GHCController.symbolic_torques`) assembles the same QP and leaves it
to DAQP in the generated code. ``S`` and ``c`` come from hand-written C
(:mod:`~softprio_qp.controllers.ghc_kernel`: a real sort, one Gram-Schmidt per distinct order)
under the identity metric, differentiated as their CasADi form (:meth:`GHCController._symbolic_sums`,
from the symbolic projectors), which the inertia metric uses directly.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, overload

import casadi as ca
import numpy as np
from scipy.linalg import lapack

from ..errors import ConfigurationError, check_choice, check_flag, check_number
from ..kinematics import Kinematics
from ..robots import Robot
from ..stack import SymbolicTaskStack, TaskStack
from ..symbolic import SymbolicKinematics
from ..symbolic_linalg import cholesky_solve, symmetric_product
from ..symbolic_qp import SymbolicQP
from ..tasks import Task
from ..twins import Matrix
from .base import StatedQP, Torques, register
from .ghc_kernel import ghc_function, kernel_applies, kernel_inputs
from .projectors import (
    generalized_projectors,
    pair_priority_matrix,
    ranked_pair_values,
    spans_everything,
    symbolic_generalized_projectors,
    symbolic_pair_priority_matrix,
)
from .qp import QPController, QPOptions

#: Ridge on ``S`` relative to its mean eigenvalue (the module note).
S_RIDGE = 1e-12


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
        qp: The :class:`~softprio_qp.controllers.qp.QPOptions` (``joint_limits``,
            ``velocity_limits``, ``horizon``, ``dt``, ``eps_abs`` 1e-6 here, ...).
    """

    own_options = ("metric", "activations", "regularization", "rank_tol", "pairs")
    default_qp = QPOptions(eps_abs=1e-6)
    stands_on_contacts = True
    compiles_on_contacts = True

    def __init__(
        self,
        metric: str = "identity",
        activations: bool = False,
        regularization: float = 1e-4,
        rank_tol: float = 1e-6,
        pairs: str = "all",
        *,
        qp: QPOptions | None = None,
    ) -> None:
        check_choice("GHC metric", metric, ("identity", "inertia"))
        check_choice("GHC pairs", pairs, ("all", "ranking"))
        self.pairs = pairs
        regularization = check_number("regularization", regularization, 0.0, 1e6, low_open=True)
        super().__init__(qp)
        self.metric = metric
        self.activations = check_flag("activations", activations)
        self.regularization = float(regularization)
        self.rank_tol = float(rank_tol)

    def profiles(self, n_tasks: int) -> int:
        pairs = n_tasks if self.pairs == "ranking" else n_tasks * (n_tasks - 1) // 2
        return pairs + (n_tasks if self.activations else 0)

    @overload
    def _pair_values(self, alpha: np.ndarray, n_tasks: int) -> tuple[np.ndarray | list[float], np.ndarray | None]: ...
    @overload
    def _pair_values(self, alpha: ca.SX, n_tasks: int) -> tuple[ca.SX | list[ca.SX], ca.SX | None]: ...
    def _pair_values(self, alpha: Matrix, n_tasks: int) -> tuple[Matrix | list[float] | list[ca.SX], Matrix | None]:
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
        self._prepare(robot, nv, nv, dt)
        self._eye = np.eye(nv)
        self.last_projectors: list[np.ndarray] = []
        self._prepare_contacts(robot)

    def torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Torques | np.ndarray:
        """The optimum of the reduced QP over ``z`` (:meth:`stated_qp`), or on contacts of the QP
        over ``z`` and the contact wrenches (:meth:`contact_objective`)."""
        if self._contact_qp is None:
            return super().torques(kin, terms, alpha)
        return self._standing_torques(kin, terms, alpha)

    def priority_matrix(self, alpha: np.ndarray) -> np.ndarray:
        """``alpha[i, j]`` of this step from the profile values."""
        values, activations = self._pair_values(alpha, self._nt)
        return pair_priority_matrix(np.asarray(values, dtype=float), self._nt, activations)

    def reduced_qp(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Hessian and gradient of the QP over ``z`` (the module note): ``2 (S^-1 + w M^2)``
        and ``2 (w M f - S^-1 c)``."""
        (H, g), w = self._task_part(kin, terms, alpha), self.regularization
        mass, bias = kin.inertia, kin.bias
        H = H + 2.0 * w * (mass @ mass)
        g = g + 2.0 * w * kin.inertia_times(bias)
        return 0.5 * (H + H.T), g

    def contact_objective(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Any:
        """On contacts, the projectors' task part ``(z - c)^T S^-1 (z - c)`` in ``z = qdd`` and
        ``w |u|^2`` on the torques, which now hold the contact wrenches."""
        H, g = self._task_part(kin, terms, alpha)
        return (0.5 * (H + H.T), g), "minimum-torque", (self.regularization, 0.0)

    def _task_part(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(2 S^-1, -2 S^-1 c)``: the projected tasks' part of the QP over ``z``."""
        w, eye = self.regularization, self._eye
        chol = kin.cholesky if self.metric == "inertia" else None
        jacobians = [terms.A[s] for s in terms.slices]
        projectors = generalized_projectors(jacobians, self.priority_matrix(alpha), chol, self.rank_tol)
        self.last_projectors = projectors
        S, c = np.zeros_like(eye), np.zeros(self._nv)
        for P, s in zip(projectors, terms.slices):
            A, b = terms.A[s], terms.b[s]
            rhs = np.column_stack([P.T, A.T @ b])
            if spans_everything(A):  # H_i = (1 + w) I
                solved = rhs / (1.0 + w)
            else:
                solved = lapack.dposv(A.T @ A + w * eye, rhs)[1]  # H_i^-1 [P_i^T | A_i^T b_i]
            S += P @ solved[:, :-1]
            c += P @ solved[:, -1]
        S = 0.5 * (S + S.T) + (S_RIDGE * np.trace(S) / len(S)) * eye
        s_inv = lapack.dposv(S, eye)[1]
        return 2.0 * s_inv, -2.0 * (s_inv @ c)

    def stated_qp(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> StatedQP | None:
        """The GHC projectors' reduced QP in ``qdd`` with the robot's limits (``None`` on
        contacts: that QP is :meth:`stated_contact_qp`)."""
        if self._contact_qp is not None:
            return None
        return self.stated(kin, *self.reduced_qp(kin, terms, alpha))

    # -- symbolic form ---------------------------------------------------------------------------
    def symbolic_torques(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, params: ca.SX, qp: SymbolicQP
    ) -> ca.SX:
        nt = len(terms)
        w = self.regularization
        values, activations = self._pair_values(alpha, nt)
        priorities = symbolic_pair_priority_matrix(values, nt, activations)
        jacobians = [a for a, _ in terms.blocks]
        rhs = [b for _, b in terms.blocks]
        if kernel_applies(jacobians, self.metric):
            s_inv, s_inv_c = self._kernel_terms(jacobians, rhs, priorities, qp)
        else:
            chol = skin.cholesky if self.metric == "inertia" else None
            s_inv, s_inv_c = _inverse_terms(*self._symbolic_sums(jacobians, rhs, priorities, chol))
        if self._contact_qp is not None:  # contact_objective's terms, over (qdd, f)
            task = 2.0 * s_inv
            weights = (ca.SX(w), ca.SX(0.0))
            return self.symbolic_standing(skin, (0.5 * (task + task.T), -2.0 * s_inv_c), "minimum-torque", weights, qp)
        mass, bias = skin.inertia, skin.bias
        H = 2.0 * (s_inv + w * symmetric_product(mass, mass))
        g = 2.0 * (w * (mass @ bias) - s_inv_c)
        lo, hi = self.symbolic_bounds(skin)
        effort = self.symbolic_effort(skin)
        z, failed, _ = qp.solve(0.5 * (H + H.T), g, mass, -effort - bias, effort - bias, lo, hi)
        return self.symbolic_limited(skin, mass @ z + bias, failed)

    def _symbolic_sums(
        self,
        jacobians: Sequence[ca.SX],
        rhs: Sequence[ca.SX],
        priorities: Sequence[Sequence[ca.SX | float]],
        chol: ca.SX | None,
    ) -> tuple[ca.SX, ca.SX]:
        """``S`` and ``c`` (the module note) as CasADi expressions."""
        nv = jacobians[0].shape[1]
        projectors = symbolic_generalized_projectors(jacobians, priorities, chol, self.rank_tol)
        S, c = ca.SX.zeros(nv, nv), ca.SX.zeros(nv)
        for P, a_i, b_i in zip(projectors, jacobians, rhs):
            # H_i^-1 [P_i^T | A_i^T b_i]
            solved = _symbolic_task_solve(a_i, self.regularization, ca.horzcat(P.T, a_i.T @ b_i))
            S = S + symmetric_product(P, solved[:, :nv])  # P H^-1 P^T
            c = c + P @ solved[:, nv]
        return S, c

    def _kernel_terms(
        self,
        jacobians: Sequence[ca.SX],
        rhs: Sequence[ca.SX],
        priorities: Sequence[Sequence[ca.SX | float]],
        qp: SymbolicQP,
    ) -> tuple[ca.SX, ca.SX]:
        """``S^-1`` and ``S^-1 c`` from the hand-written C (:mod:`~softprio_qp.controllers.ghc_kernel`),
        differentiated as :meth:`_symbolic_sums` of the same inputs (and :func:`_inverse_terms`)."""
        nv = jacobians[0].shape[1]
        heights = tuple(int(a.shape[0]) for a in jacobians)
        spanning = tuple(spans_everything(a) for a in jacobians)
        kernel = ghc_function(heights, spanning, nv, self.regularization, self.rank_tol, S_RIDGE)
        rows = ca.horzcat(*[a.T for a, full in zip(jacobians, spanning) if not full])
        alpha = ca.vertcat(*[ca.horzcat(*[ca.SX(v) for v in row]) for row in priorities])

        def reference() -> ca.Function:
            symbols, a_ref, b_ref, alpha_ref = kernel_inputs(heights, spanning, nv)
            terms = _inverse_terms(*self._symbolic_sums(a_ref, b_ref, alpha_ref, None))
            return ca.Function("softprio_ghc_reference", symbols, list(terms))

        s_inv, s_inv_c = qp.call(kernel, reference, [rows, ca.vertcat(*rhs), alpha])
        return s_inv, s_inv_c


def _inverse_terms(S: ca.SX, c: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``S^-1`` and ``S^-1 c`` after the ridge (the module note), symbolic."""
    nv = S.shape[0]
    s_inv = cholesky_solve(S + (S_RIDGE * ca.trace(S) / nv) * ca.SX.eye(nv), ca.SX.eye(nv))
    return s_inv, s_inv @ c


def _symbolic_task_solve(a: ca.SX, w: float, rhs: ca.SX) -> ca.SX:
    """``(A^T A + w I)^-1 rhs`` symbolic: ``rhs / (1 + w)`` for identity rows, else by the
    Woodbury identity ``(rhs - A^T (w I + A A^T)^-1 A rhs) / w`` (an ``m x m`` system for ``m``
    rows, cheaper than the ``nv x nv`` one when ``m < nv``)."""
    m, n = a.shape
    if a.is_constant() and m == n and np.array_equal(np.asarray(ca.DM(a)), np.eye(n)):
        return rhs / (1.0 + w)
    if m >= n:
        return cholesky_solve(a.T @ a + w * ca.SX.eye(n), rhs)
    small = cholesky_solve(w * ca.SX.eye(m) + a @ a.T, a @ rhs)
    return (rhs - a.T @ small) / w
