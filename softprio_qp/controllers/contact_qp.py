"""The QP of a robot standing on contacts: joint accelerations and contact wrenches together.

Over ``x = (qdd, f)`` (``f`` every contact's wrench in its own frame, as the simulator reports
it, :mod:`softprio_qp.contacts`)::

    min  1/2 x^T H x + g^T x
    s.t. (M qdd + h - J_c^T f)_base = 0          no torque on a floating base
         J_c qdd + Jdot_c qd = 0                 the contacts do not move
         -tau_max <= (M qdd + h - J_c^T f)_act <= tau_max
         qdd_lo <= qdd <= qdd_hi                 the joint limits' bounds
         C f <= d                                each contact's conditions (friction, centre of
                                                 pressure, yaw torque, least normal force)

The torques are ``u = M qdd + h - J_c^T f`` (``S^T tau``: zero on the base). A controller gives
the objective's task part in ``qdd`` and how it weighs the torques: :func:`torque_objective`
writes ``c u^T N u + r |u|^2`` in ``x`` for the UF metrics (``N = I``, ``M^-1``, ``M^-2``), the
same terms ``uf-qp`` puts on a fixed base's torques, with ``u`` now depending on the wrenches.
The controller solves it with its ``qp_solver`` (ProxSuite warm-started, DAQP, ...) on the numeric
path; :meth:`ContactQP.symbolic_problem` writes the same QP in CasADi for the compiled step, where
DAQP solves it in the generated code.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import replace
from typing import Any, NamedTuple, TypeVar

import casadi as ca
import numpy as np
from scipy.linalg import block_diag

from ..constraints import BIG
from ..contacts import Contact, SoleContact
from ..forms import stack
from ..kinematics import Kinematics
from ..robots import Robot
from ..symbolic import SymbolicKinematics
from ..symbolic_linalg import symmetric_product
from ..symbolic_qp import SymbolicQP
from ..twins import StepKinematics
from .bounds import rounding_allowed
from .null_space import null_basis, symbolic_null_projector
from .projectors import rows_into_basis_function

M = TypeVar("M", np.ndarray, ca.SX)

#: An absent bound (each solver wrapper maps it to its own infinity; a finite stand-in would
#: count as a bound in the levels' rounding rule, :func:`~.bounds.rounding_allowed`).
_INF = np.inf
#: Weight of ``|f|^2`` that keeps the QP strictly convex in the wrenches whatever the priorities.
WRENCH_REGULARIZATION = 1e-9
#: Weight of the wrenches' change ``|(Z z)_f|^2`` in each level of the cascade below the first
#: (:class:`ContactCascade`). Levels deep in the hierarchy leave mostly the wrenches' internal
#: directions free, and at :data:`WRENCH_REGULARIZATION` their Hessian's condition reached 1e9:
#: DAQP then called 5 of 30 level QPs of perturbed standing states infeasible (and 29 of 30 at
#: uniform random states), although the level above's point is inside every row. At 1e-5
#: (1 N of change weighs as much as 3 mrad/s^2 at the default ``eps``) the condition is ~1e6, no
#: level failed at 60 perturbed states, and talos-table's manual episode moved by 4e-8 in fitness.
LEVEL_WRENCH_REGULARIZATION = 1e-5
#: How far inside each contact's conditions the QP keeps its wrenches, so that the simulator's
#: check of the same conditions never fails on the QP's rounding or the drift correction's
#: forces: ``(centre of pressure [m], friction [fraction of mu], normal force [N])``.
SAFETY = (0.002, 0.02, 1.0)


def tightened(contact: Contact) -> Contact:
    """``contact`` as the QP holds it: :data:`SAFETY` inside the conditions it is checked on."""
    cop, friction, normal = SAFETY
    mu, least = contact.friction * (1.0 - friction), contact.min_normal + normal
    if isinstance(contact, SoleContact):
        return replace(contact, friction=mu, min_normal=least, cop_margin=contact.cop_margin + cop)
    return replace(contact, friction=mu, min_normal=least)


class ContactQP:
    """The contact rows of one robot and its contacts, and the QP of a step.

    Args:
        robot: The robot (floating or fixed base).
        contacts: Its contacts, resolved on it (a sole's size from its geometry).

    Raises:
        UnknownNameError: For a contact frame not in the model.
        ConfigurationError: For a sole whose size cannot be read.
    """

    def __init__(self, robot: Robot, contacts: Sequence[Contact]) -> None:
        self.robot = robot
        self.contacts = tuple(c.resolved(robot) for c in contacts)
        self.frame_ids = [robot.frame_id(c.frame) for c in self.contacts]
        self.n_wrench = sum(c.size for c in self.contacts)
        rows = [tightened(c).rows() for c in self.contacts]
        self.cone = block_diag(*[C for C, _ in rows])
        self.cone_bound = np.concatenate([d for _, d in rows])
        self.actuated = robot.actuated
        self.effort = np.minimum(np.asarray(robot.effort_limit, dtype=float), _INF)
        #: The wrenches of the last solved step (n_f,), and its whole solution ``(qdd, f)``.
        self.wrench = np.zeros(self.n_wrench)
        self.solution = np.zeros(robot.nv + self.n_wrench)
        self._torque = np.zeros((robot.nv, robot.nv + self.n_wrench))
        self._bias = np.zeros(robot.nv)

    def jacobian_and_drift(self, kin: StepKinematics[M]) -> tuple[M, M]:
        """``J_c`` (n_f, nv) and ``Jdot_c qd`` (n_f,) of the contacts in their own frames, in the
        form of ``kin`` (spatial acceleration for a 6-D contact, classical for a point: what
        Pinocchio's constrained dynamics holds)."""
        jacobians, drifts = [], []
        for contact, fid in zip(self.contacts, self.frame_ids):
            size = contact.size
            jacobians.append(kin.frame_local_jacobian(fid)[:size, :])
            drifts.append(kin.frame_local_drift(fid, not isinstance(contact, SoleContact))[:size])
        return stack(*jacobians), stack(*drifts)

    def torque_map(self, kin: Kinematics, jacobian: np.ndarray) -> np.ndarray:
        """``W = [M, -J_c^T]`` (nv, nv + n_f): ``u = W x + h``."""
        return np.hstack([kin.inertia, -jacobian.T])

    @property
    def n_rows(self) -> int:
        """Rows of the step's QP: the base's equations, the contacts' accelerations, one torque
        row per actuated joint and the contacts' conditions."""
        base = int(np.count_nonzero(~self.actuated))
        return base + self.n_wrench + int(np.count_nonzero(self.actuated)) + int(self.cone.shape[0])

    def problem(
        self,
        kin: Kinematics,
        tasks: tuple[np.ndarray, np.ndarray],
        metric: str,
        weights: tuple[float, float],
        bounds: tuple[np.ndarray, np.ndarray],
    ) -> tuple[np.ndarray, ...]:
        """The step's QP ``min 1/2 x^T H x + g^T x  s.t.  l <= C x <= u,  lbx <= x <= ubx`` as
        ``(H, g, C, l, u, lbx, ubx)`` (equations as rows with ``l = u``): the objective's task part
        ``tasks = (H, g)`` in ``qdd``, the torques weighed by ``weights = (c, r)`` in ``metric``
        (:func:`torque_objective`), the joint bounds ``bounds = (lo, hi)`` on ``qdd``. The step's
        torque map is kept for :meth:`torques`."""
        nv, n_f = kin.robot.nv, self.n_wrench
        jacobian, drift = self.jacobian_and_drift(kin)
        torque = self.torque_map(kin, jacobian)
        H, g = torque_objective(kin, torque, metric, *weights)
        H[:nv, :nv] += tasks[0]
        g[:nv] += tasks[1]
        H[nv:, nv:] += (2.0 * WRENCH_REGULARIZATION) * np.eye(n_f)
        bias, base, act = kin.bias, ~self.actuated, self.actuated
        effort = self.effort[act]
        rows = np.vstack([
            torque[base], np.hstack([jacobian, np.zeros((len(drift), n_f))]), torque[act],
            np.hstack([np.zeros((self.cone.shape[0], nv)), self.cone]),
        ])  # fmt: skip
        lower = np.concatenate([-bias[base], -drift, -effort - bias[act], np.full(self.cone.shape[0], -_INF)])
        upper = np.concatenate([-bias[base], -drift, effort - bias[act], self.cone_bound])
        lbx = np.concatenate([np.maximum(bounds[0], -_INF), np.full(n_f, -_INF)])
        ubx = np.concatenate([np.minimum(bounds[1], _INF), np.full(n_f, _INF)])
        self._torque, self._bias = torque, bias
        return H, g, rows, lower, upper, lbx, ubx

    def torques(self, x: np.ndarray) -> np.ndarray:
        """``u = W x + h`` (nv,) of the last :meth:`problem`'s solution ``x``, exactly zero on a
        floating base, within the effort limits; the wrenches ``x[nv:]`` kept in :attr:`wrench`."""
        self.solution = x.copy()
        self.wrench = x[self.robot.nv :].copy()
        u = self._torque @ x + self._bias
        u[~self.actuated] = 0.0
        return np.asarray(np.clip(u, -self.effort, self.effort))

    # -- the symbolic form ---------------------------------------------------------------------
    def symbolic_problem(
        self,
        skin: SymbolicKinematics,
        tasks: tuple[ca.SX, ca.SX],
        metric: str,
        weights: tuple[ca.SX, ca.SX],
        bounds: tuple[ca.SX, ca.SX],
    ) -> tuple[ca.SX, ...]:
        """:meth:`problem` in CasADi: the same rows and objective (:func:`symbolic_torque_objective`)
        from the step's symbolic kinematics, the weights ``(c, r)`` expressions of the priorities."""
        nv, n_f = self.robot.nv, self.n_wrench
        jacobian, drift = self.jacobian_and_drift(skin)
        torque = self.symbolic_torque_map(skin, jacobian)
        H, g = symbolic_torque_objective(skin, torque, metric, *weights)
        wrench = (2.0 * WRENCH_REGULARIZATION) * ca.DM.eye(n_f)
        H = H + ca.diagcat(tasks[0], wrench)
        g = g + ca.vertcat(tasks[1], ca.DM.zeros(n_f))
        bias = skin.bias
        base, act = _rows(~self.actuated), _rows(self.actuated)
        effort = ca.DM(np.minimum(self.effort[self.actuated], BIG))
        n_cone = int(self.cone.shape[0])
        rows = ca.vertcat(
            torque[base, :], ca.horzcat(jacobian, ca.DM.zeros(n_f, n_f)), torque[act, :],
            ca.horzcat(ca.DM.zeros(n_cone, nv), ca.DM(self.cone)),
        )  # fmt: skip
        free = ca.DM.ones(n_cone) * -BIG  # no bound (the QP's own infinity, below BIG)
        lower = ca.vertcat(-bias[base], -drift, -effort - bias[act], free)
        upper = ca.vertcat(-bias[base], -drift, effort - bias[act], ca.DM(self.cone_bound))
        lbx = ca.vertcat(bounds[0], ca.DM.ones(n_f) * -BIG)
        ubx = ca.vertcat(bounds[1], ca.DM.ones(n_f) * BIG)
        return H, g, rows, lower, upper, lbx, ubx

    def symbolic_torque_map(self, skin: SymbolicKinematics, jacobian: ca.SX) -> ca.SX:
        """``W = [M, -J_c^T]`` (nv, nv + n_f) in CasADi: ``u = W x + h``."""
        return ca.horzcat(skin.inertia, -jacobian.T)

    def symbolic_torques(self, skin: SymbolicKinematics, x: ca.SX) -> ca.SX:
        """:meth:`torques` in CasADi: ``u = W x + h`` of a solution ``x``, zero on a floating
        base, clipped to the effort limits."""
        jacobian, _ = self.jacobian_and_drift(skin)
        u = self.symbolic_torque_map(skin, jacobian) @ x + skin.bias
        u = u * ca.DM(self.actuated.astype(float))
        effort = ca.DM(np.minimum(self.effort, BIG))
        return ca.fmin(ca.fmax(u, -effort), effort)


def _rows(mask: np.ndarray) -> list[int]:
    return [int(i) for i in np.flatnonzero(mask)]


def symbolic_torque_objective(
    skin: SymbolicKinematics, torque: ca.SX, metric: str, c: ca.SX, r: ca.SX
) -> tuple[ca.SX, ca.SX]:
    """:func:`torque_objective` in CasADi, for weights ``c, r >= 0`` that are expressions (a zero
    weight's terms vanish in value): ``(r + c) |u|^2`` for the minimum-torque metric, else
    ``r |u|^2 + c u^T N u``."""
    bias = skin.bias
    plain = r + c if metric == "minimum-torque" else r
    H = (2.0 * plain) * symmetric_product(torque.T, torque)
    g = (2.0 * plain) * (torque.T @ bias)
    if metric != "minimum-torque":
        mapped, mapped_bias = skin.solve_inertia(torque), skin.solve_inertia(bias)  # M^-1 W, M^-1 h
        if metric == "operational-space":
            H += (2.0 * c) * symmetric_product(torque.T, mapped)
            g += (2.0 * c) * (torque.T @ mapped_bias)
        else:
            H += (2.0 * c) * symmetric_product(mapped.T, mapped)
            g += (2.0 * c) * (mapped.T @ mapped_bias)
    return H, g


def torque_objective(
    kin: Kinematics, torque: np.ndarray, metric: str, c: float, r: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(H, g)`` of ``c u^T N u + r |u|^2`` with ``u = W x + h`` (``W`` :meth:`ContactQP.torque_map`):
    ``N = I`` (``minimum-torque``), ``M^-1`` (``operational-space``) or ``M^-2``
    (``resolved-acceleration``), each written ``u^T N u = (Y x + y)^T (Z x + z)`` with the
    inertia solved, never inverted."""
    bias = kin.bias
    H = (2.0 * r) * (torque.T @ torque)
    g = (2.0 * r) * (torque.T @ bias)
    if c > 0.0:
        if metric == "minimum-torque":
            H += (2.0 * c) * (torque.T @ torque)
            g += (2.0 * c) * (torque.T @ bias)
        else:
            mapped, mapped_bias = kin.solve_inertia(torque), kin.solve_inertia(bias)  # M^-1 W, M^-1 h
            if metric == "operational-space":
                H += (2.0 * c) * (torque.T @ mapped)
                g += (2.0 * c) * (torque.T @ mapped_bias)
            else:
                H += (2.0 * c) * (mapped.T @ mapped)
                g += (2.0 * c) * (mapped.T @ mapped_bias)
    return H, g


class ContactCascade:
    """A strict hierarchy on contacts (``hqp`` standing): the levels of an order solved one after
    another over ``x = (qdd, f)``, each in the null space of the contacts' equations and of the
    levels above, with the torque limits, the joint bounds and the contacts' conditions hard at
    every level.

    Level 0 finds the least acceleration that meets every row (no task: where the cascade starts,
    ``z = 0`` feasible for every level below; at rest, the wrenches that hold the robot still);
    level ``k`` then solves, over ``z``::

        min_z |A_k (x_k + Z_k z)_qdd - b_k|^2 + eps |(Z_k z)_qdd|^2 + eps_f |(Z_k z)_f|^2
        s.t.  l <= C (x_k + Z_k z) <= u,   lbx <= x_k + Z_k z <= ubx

    with ``Z_k`` an orthonormal basis of the null space of the contacts' equations and of the
    levels above's rows (:func:`~.null_space.null_basis`), ``x_{k+1} = x_k + Z_k z``.

    Args:
        contact: The contact rows (:class:`ContactQP`).
        new_qp: Makes a QP of ``(variables, rows)`` (the controller's solver).
        regularization: ``eps`` of every level (``eps_f`` is :data:`LEVEL_WRENCH_REGULARIZATION`).
        rank_tol: The null spaces' rank rule.
    """

    def __init__(self, contact: ContactQP, new_qp: Any, regularization: float, rank_tol: float) -> None:
        self.contact = contact
        self.new_qp = new_qp
        self.regularization = regularization
        self.rank_tol = rank_tol
        self._qps: dict[tuple[int, int], Any] = {}
        self.last_levels: list[np.ndarray] = []

    @property
    def n_equal(self) -> int:
        """The QP's equality rows (the first ones): the floating base's equations and the
        contacts' accelerations."""
        return int(np.count_nonzero(~self.contact.actuated)) + self.contact.n_wrench

    def level_weights(self) -> np.ndarray:
        """Each level's regularisation (n,): ``eps`` on the change of ``qdd``,
        :data:`LEVEL_WRENCH_REGULARIZATION` on the wrenches' (hundreds of newtons where the
        accelerations are a few rad/s^2)."""
        nv = self.contact.robot.nv
        weights = np.concatenate(
            [np.full(nv, self.regularization), np.full(self.contact.n_wrench, LEVEL_WRENCH_REGULARIZATION)]
        )
        return weights

    def _qp(self, level: int, d: int, rows: int) -> Any:
        if (level, d) not in self._qps:
            self._qps[(level, d)] = self.new_qp(d, rows)
        return self._qps[(level, d)]

    def solve(
        self,
        kin: Kinematics,
        levels: Sequence[tuple[np.ndarray, np.ndarray, str]],
        bounds: tuple[np.ndarray, np.ndarray],
    ) -> tuple[np.ndarray | None, str | None]:
        """The torques the order's ``levels`` (each ``(A, b, name)`` on ``qdd``) choose, or ``None``
        and which level failed and why."""
        nv, n = kin.robot.nv, kin.robot.nv + self.contact.n_wrench
        weights = self.level_weights()
        still = (2.0 * np.eye(nv), np.zeros(nv))  # level 0: the least acceleration that meets every row
        H, g, C, low, up, lbx, ubx = self.contact.problem(kin, still, "minimum-torque", (0.0, 0.0), bounds)
        equal = low == up
        x, why = self._qp(0, n, C.shape[0]).solve(H, g, C, low, up, lbx, ubx)
        if x is None:
            return None, f"level 0 (the limits and the contacts): {why}"
        rows, lower, upper = np.vstack([C[~equal], np.eye(n)]), np.r_[low[~equal], lbx], np.r_[up[~equal], ubx]
        norms, above = np.linalg.norm(rows, axis=1), C[equal]
        self.last_levels = [x]  # each level's point, for the reference checks
        for level, (A, b, name) in enumerate(levels, start=1):
            basis = null_basis(above, self.rank_tol)
            d = basis.shape[1]
            if d == 0:  # the rows above take every direction left: nothing more to move
                break
            task = np.hstack([A, np.zeros((A.shape[0], n - nv))])
            AZ = task @ basis
            H = 2.0 * (AZ.T @ AZ + basis.T @ (weights[:, None] * basis))
            g = 2.0 * AZ.T @ (task @ x - b)
            point = rows @ x
            lo_z, hi_z = rounding_allowed(lower - point, upper - point, norms)
            free = np.full(d, np.inf)
            z, why = self._qp(level, d, rows.shape[0]).solve(H, g, rows @ basis, lo_z, hi_z, -free, free)
            if z is None:
                return None, f"level {level} ({name}): {why}"
            x = x + basis @ z
            self.last_levels.append(x)
            above = np.vstack([above, task])
        return self.contact.torques(x), None

    # -- the symbolic form ---------------------------------------------------------------------
    def symbolic_start(
        self, skin: SymbolicKinematics, bounds: tuple[ca.SX, ca.SX], width: int, qp: SymbolicQP
    ) -> CascadeStart:
        """Level 0 of :meth:`solve` in CasADi, the same for every order (so a schedule of orders
        solves it once): its point, whether it failed, and the rows every level below keeps,
        with ``U`` (n, ``width``) holding the contacts' equations orthonormalised
        (:func:`~.projectors.symbolic_orthonormalised`'s rank rule) and room for the levels'."""
        nv, n = self.contact.robot.nv, self.contact.robot.nv + self.contact.n_wrench
        still = (2.0 * ca.SX.eye(nv), ca.SX.zeros(nv))
        none = (ca.SX(0.0), ca.SX(0.0))
        H, g, C, low, up, lbx, ubx = self.contact.symbolic_problem(skin, still, "minimum-torque", none, bounds)
        n_equal = self.n_equal
        rows = ca.vertcat(C[n_equal:, :], ca.DM.eye(n))
        lower, upper = ca.vertcat(low[n_equal:], lbx), ca.vertcat(up[n_equal:], ubx)
        U = rows_into_basis_function(n, n_equal, width, 0, self.rank_tol)(ca.SX.zeros(n, width), C[:n_equal, :])
        x, failed, (U, rows, lower, upper) = qp.solve(H, g, C, low, up, lbx, ubx, carry=[U, rows, lower, upper])
        return CascadeStart(x, failed, U, rows, lower, upper, n_equal)

    def symbolic_levels(
        self, skin: SymbolicKinematics, start: CascadeStart, levels: Sequence[tuple[ca.SX, ca.SX]], qp: SymbolicQP
    ) -> tuple[ca.SX, ca.SX]:
        """The levels of :meth:`solve` below the first in CasADi, from ``start``
        (:meth:`symbolic_start`): the torques and whether any QP failed. Each level is over ``y``
        in R^n with ``x + N y``, ``N = I - U U^T`` the projector on the null space of the
        contacts' equations and of the levels above, regularised by ``(N y)^T W (N y) + |U^T y|^2``
        (the last term leaves the optimum's ``N y`` as the numeric level's ``Z z``: it only fixes
        the part that moves nothing)."""
        nv, n = self.contact.robot.nv, self.contact.robot.nv + self.contact.n_wrench
        x, failed, U, filled = start.x, start.failed, start.U, start.filled
        width, weights = int(U.shape[1]), tuple(self.level_weights())
        for k, (A, b) in enumerate(levels):
            task = ca.horzcat(A, ca.DM.zeros(A.shape[0], n - nv))
            data = _contact_level(n, int(A.shape[0]), width, int(start.rows.shape[0]), weights)
            # its data in one call, passed to DAQP as the call gives it (no copy through a stage)
            inputs = [x, U, task, b, start.rows, start.lower, start.upper]
            H, g, C, lo, hi = qp.call(data, None, inputs)
            free = ca.DM.ones(n) * BIG
            y, level_failed, (x, U) = qp.solve(H, g, C, lo, hi, -free, free, carry=[x, U])
            x, failed = x + y - U @ (U.T @ y), ca.logic_or(failed, level_failed)  # x + N y
            if k < len(levels) - 1:
                U = rows_into_basis_function(n, int(A.shape[0]), width, filled, self.rank_tol)(U, task)
                filled += int(A.shape[0])
        return self.contact.symbolic_torques(skin, x), failed


class CascadeStart(NamedTuple):
    """Level 0 of the symbolic cascade on contacts (:meth:`ContactCascade.symbolic_start`)."""

    x: ca.SX
    failed: ca.SX
    U: ca.SX
    rows: ca.SX
    lower: ca.SX
    upper: ca.SX
    filled: int


@functools.lru_cache(maxsize=64)
def _contact_level(n: int, height: int, width: int, n_rows: int, weights: tuple[float, ...]) -> ca.Function:
    """``(x, U, T, b, R, lower, upper) -> (H, g, C, lo, hi)``: a level of the cascade on contacts
    over ``y`` with ``x + N y`` (never inlined: dense products in loops of the generated code)."""
    x, U, T, b = ca.MX.sym("x", n), ca.MX.sym("U", n, width), ca.MX.sym("T", height, n), ca.MX.sym("b", height)
    R, lower, upper = ca.MX.sym("R", n_rows, n), ca.MX.sym("lower", n_rows), ca.MX.sym("upper", n_rows)
    N = symbolic_null_projector(U)
    TN = ca.mtimes(T, N)
    WN = ca.mtimes(ca.diag(ca.DM(weights)), N)
    H = 2.0 * (ca.mtimes(TN.T, TN) + ca.mtimes(N.T, WN) + ca.mtimes(U, U.T))
    g = 2.0 * ca.mtimes(TN.T, ca.mtimes(T, x) - b)
    point = ca.mtimes(R, x)
    lo, hi = rounding_allowed(lower - point, upper - point, ca.sqrt(ca.sum2(R * R)))
    inputs = [x, U, T, b, R, lower, upper]
    return ca.Function("softprio_contact_level", inputs, [H, g, ca.mtimes(R, N), lo, hi], {"never_inline": True})
