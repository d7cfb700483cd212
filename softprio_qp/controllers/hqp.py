"""A strict hierarchy (``hqp``): the stack of tasks solved level by level, a cascade of QPs.

The practitioners' baseline beside the soft priorities (TSID's and OpenSoT's stacks): the tasks
are ranked, and each level minimises its own error without degrading any level above it. The
robot's limits are above every task and hard at every level: joint position and velocity
limits as bounds ``lo <= qdd <= hi`` on the next acceleration, torque limits on
``u = M qdd + f`` (as ``uf-qp``).

**Level 0, the limits.** The elastic QP of :mod:`.elastic` finds the least the joint bounds
must give way for the torque limits to be met too: nothing when they can all be met (an exact
penalty), else a slack per row. The levels below hold the bounds moved by that slack and no
more, and the step reports every row that gave way, naming the limits that conflict (the
step then counts as failed, as ``uf-qp``'s would, while the torques applied are the
hierarchy's under the moved bounds). No bound is widened anywhere else.

**Level k, the tasks of level k** (one task, or several with their rows stacked and weighed
alike, as TSID's and OpenSoT's stacks allow). With ``x_k`` the acceleration the levels above chose and ``Z_k`` (nv, d_k)
an orthonormal basis of the null space of their rows (:mod:`.null_space`: full column rank,
``Z_1 = I``), level ``k`` solves, over ``z`` (d_k variables)::

    min_z  |A_k (x_k + Z_k z) - b_k|^2 + eps |z|^2
    s.t.   lo' <= x_k + Z_k z <= hi',   -tau - f <= M (x_k + Z_k z) <= tau - f

and ``x_{k+1} = x_k + Z_k z``: every level above keeps its task acceleration exactly
(``A_j Z_k = 0``), and ``z = 0`` (the level above's answer) is feasible, so no level can be
made infeasible by the ones below — up to the solver's tolerance: the level above meets its
rows to DAQP's primal tolerance, so a row that ``z = 0`` meets to within it is held with
``z = 0`` just inside (:func:`~.bounds.rounding_allowed`), and a larger miss is the level's
failure. Its reference is the same level in the full space, the
higher levels' optimal task accelerations as equality constraints
(``tests/test_hierarchy.py``). Once the rows above span every direction (``d_k = 0``, a posture
task) the levels below have nothing left to move and are not solved.

What it learns: *when to switch between orders*. A scenario (or ``--option orders=...``) gives one
or more orders of its tasks; the controller takes one priority profile ``s(t)`` in [0, 1] and runs
order ``floor(s n_orders)`` at each step — a strict hierarchy whose ranking changes at learned
times, the switching the GHC literature learns as smooth transitions. Blending levels instead
would give up the guarantee a strict hierarchy is for; that soft case is ``ghc``'s. With a
single order the profile changes nothing and the controller is the fixed stack.

The symbolic form solves the same QPs: the elastic one, then the cascade of the scheduled order
(one DAQP QP per level in the generated code, each level's basis and point carried to the next).

**On contacts** (:meth:`HQPController.hold_contacts`, a scenario's ``contacts``) every level is
solved over the accelerations and the contact wrenches, the contacts' equations and conditions
hard at every level (:class:`~softprio_qp.controllers.contact_qp.ContactCascade`); numeric form
only, for now.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, cast

import casadi as ca
import numpy as np

from ..constraints import BIG
from ..errors import ConfigurationError, check_number
from ..kinematics import Kinematics
from ..robots import Robot
from ..stack import SymbolicTaskStack, TaskStack
from ..symbolic import SymbolicKinematics
from ..symbolic_qp import INFINITE, SymbolicQP
from ..tasks import Task
from .base import Torques, register
from .bounds import rounding_allowed
from .contact_qp import ContactCascade, ContactQP
from .elastic import describe, given_way, relax, symbolic_elastic_data, symbolic_slack_tol
from .null_space import null_basis, symbolic_null_projector
from .projectors import rows_into_basis_function, spans_everything
from .qp import QPController, QPOptions
from .qp_solvers import DaqpQP

#: An order: its levels, highest first, each the names of the tasks it holds.
Order = list[list[str]]


def parse_orders(value: Any) -> list[Order] | None:
    """Orders from the command line's ``orders=a+b>c;c>a+b`` (levels ranked by ``>``, the tasks of
    one level joined by ``+``, orders separated by ``;``), or as given (a list of orders, each a
    list whose items are a task name or a list of the names sharing a level); ``None`` for the
    scenario's."""
    if value is None:
        return None
    if isinstance(value, str):
        return [
            [[name.strip() for name in level.split("+")] for level in order.split(">")]
            for order in value.split(";")
            if order.strip()
        ]
    if isinstance(value, (list, tuple)) and all(isinstance(o, (list, tuple)) for o in value):
        return [[[str(level)] if isinstance(level, str) else [str(n) for n in level] for level in o] for o in value]
    raise ConfigurationError(f"orders must be lists of task names or 'a+b>c;c>a+b', got {value!r}")


def level_terms(terms: TaskStack, level: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The rows ``A`` and targets ``b`` of a level: its tasks' rows stacked, weighed alike."""
    return (
        np.vstack([terms.A[terms.slices[t]] for t in level]),
        np.concatenate([terms.b[terms.slices[t]] for t in level]),
    )


@register("hqp")
class HQPController(QPController):
    """A strict stack of tasks, one QP per level, switching between orders at learned times.

    Args:
        orders: Orders of the tasks by name, highest level first (every task once in each); a
            level may hold several tasks (a list of names: their rows stacked, weighed alike, as
            a level of TSID's or OpenSoT's stacks); the task list's own order, one task per
            level, when omitted.
        regularization: ``eps``, the weight of ``|z|^2`` in every level (strict convexity; the
            smallest change that serves the level).
        rank_tol: Gram-Schmidt rank rule of the levels' null spaces.
        qp: The :class:`~softprio_qp.controllers.qp.QPOptions`, but ``qp_solver`` defaults to
            ``"daqp"``: the fastest of the solvers measured per hierarchical solve, and right on
            every kuka-table state (``benchmarks/hierarchy.py``: 0.86 ms against ProxSuite's
            1.67 ms in the numpy form); with the old rank-deficient levels ProxSuite 0.x could
            loop without returning. DAQP is also the solver of the generated code, so both forms
            solve the same QPs with the same algorithm.
    """

    #: the profile picks an order through ``floor(s n_orders)``: the fitness is piecewise
    #: constant in the parameters, its gradient zero wherever it exists
    smooth_in_priorities = False
    stands_on_contacts = True
    compiles_on_contacts = True
    #: talos-table, 2026-12-24: a compiled episode costs what the numeric one does per core
    #: (0.27 s; the four DAQP solves of a step dominate both, and the DAQP CasADi ships is about 2x
    #: slower than PyPI's), after a 131 s compilation: ``auto`` keeps the numpy backend.
    auto_compiles_on_contacts = False

    own_options = ("orders", "regularization", "rank_tol")
    default_qp = QPOptions(qp_solver="daqp")

    def __init__(
        self,
        orders: Any = None,
        regularization: float = 1e-6,
        rank_tol: float = 1e-6,
        *,
        qp: QPOptions | None = None,
    ) -> None:
        regularization = check_number("regularization", regularization, 0.0, 1e6, low_open=True)
        rank_tol = check_number("rank_tol", rank_tol, 0.0, 1.0, low_open=True)
        super().__init__(qp)
        self.orders = parse_orders(orders)
        self.regularization = float(regularization)
        self.rank_tol = float(rank_tol)
        self._order_indices: list[list[tuple[int, ...]]] = []
        self.contacts: tuple[Any, ...] = ()
        self._cascade_on_contacts: ContactCascade | None = None

    def hold_contacts(self, contacts: Sequence[Any]) -> None:
        """Stand on ``contacts`` from the next :meth:`reset` on: every level is solved over the
        joint accelerations and the contact wrenches
        (:class:`~softprio_qp.controllers.contact_qp.ContactCascade`), in both forms."""
        self.contacts = tuple(contacts)

    def profiles(self, n_tasks: int) -> int:
        return 1  # the schedule s(t) of the orders

    def resolve_orders(self, tasks: Sequence[Task]) -> list[list[tuple[int, ...]]]:
        """The orders as levels of task indices.

        Raises:
            ConfigurationError: For an order that does not rank every task exactly once (naming
                the tasks there are).
        """
        names = [t.name for t in tasks]
        orders = self.orders if self.orders is not None else [[[name] for name in names]]
        resolved = []
        for order in orders:
            flat = [name for level in order for name in level]
            if sorted(flat) != sorted(names) or any(not level for level in order):
                shown = " > ".join(" + ".join(level) for level in order)
                raise ConfigurationError(
                    f"hqp order {shown} must rank every task once; the tasks are: {', '.join(names)}"
                )
            resolved.append([tuple(names.index(name) for name in level) for level in order])
        return resolved

    def reset(self, robot: Robot, tasks: Sequence[Task], dt: float) -> None:
        self._order_indices = self.resolve_orders(tasks)
        nv = robot.nv
        self._nv, self._eye = nv, np.eye(nv)
        self._prepare(robot, nv, nv, dt)
        self._elastic = DaqpQP(2 * nv, 3 * nv)
        self._level_qps: dict[tuple[int, int, int], Any] = {}  # by (order, level, variables)
        self._free = [np.full(d, np.inf) for d in range(nv + 1)]
        self._cascade_on_contacts = None
        if self.contacts:
            contact = ContactQP(robot, self.contacts)
            self._cascade_on_contacts = ContactCascade(contact, self.new_qp, self.regularization, self.rank_tol)

    def _level_qp(self, k: int, level: int, d: int) -> Any:
        key = (k, level, d)
        if key not in self._level_qps:
            self._level_qps[key] = self.new_qp(d, self._nv if level == 0 else 2 * self._nv)
        return self._level_qps[key]

    def _pick(self, schedule: Any) -> int:
        """The order of this step: ``floor(s n_orders)``, the last for ``s = 1``."""
        return min(int(float(schedule) * len(self._order_indices)), len(self._order_indices) - 1)

    def torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Torques | np.ndarray:
        """The cascade under the stated limits; where its first level finds them infeasible, the
        elastic level 0 moves the bounds and the cascade runs again under them (the same answer as
        always solving level 0 first: its slack is exactly 0 wherever the first level solves)."""
        k = self._pick(alpha[0])
        if self._cascade_on_contacts is not None:
            return self._torques_on_contacts(kin, terms, k)
        mass, bias = kin.inertia, kin.bias
        lo, hi = self._bounds(kin)
        low, up = -self._effort - bias, self._effort - bias
        self.last_relaxation = None
        x, why, level = self._cascade(terms, k, mass, lo, hi, low, up)
        if x is None and level == 0:
            relaxed = self.last_relaxation = relax(self._elastic, lo, hi, mass, low, up)
            if relaxed is None or relaxed.feasible:  # non-finite limits, or the solver's false report
                return self._failed(kin, why, relaxed)
            x, why, _ = self._cascade(terms, k, mass, relaxed.lower, relaxed.upper, low, up)
            if x is not None:
                u = np.clip(kin.inertia_times(x) + bias, -self._effort, self._effort)
                return Torques(u, describe(relaxed, self._joint_names, self._bounds.sources(kin)))
        if x is None:
            return self._fallback(kin, why)
        return cast("np.ndarray", np.clip(kin.inertia_times(x) + bias, -self._effort, self._effort))

    def _torques_on_contacts(self, kin: Kinematics, terms: TaskStack, k: int) -> Torques | np.ndarray:
        """Order ``k``'s cascade over accelerations and contact wrenches; where a level fails,
        gravity compensation of the actuated joints with the reason."""
        assert self._cascade_on_contacts is not None
        levels = [
            (*level_terms(terms, tasks), " + ".join(terms.tasks[t].name for t in tasks))
            for tasks in self._order_indices[k]
        ]
        u, why = self._cascade_on_contacts.solve(kin, levels, self._bounds(kin))
        if u is None:
            return self._fallback_standing(kin, why)
        return u

    def _cascade(
        self,
        terms: TaskStack,
        k: int,
        mass: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        low: np.ndarray,
        up: np.ndarray,
    ) -> tuple[np.ndarray | None, str | None, int | None]:
        """The acceleration order ``k``'s levels choose within the bounds, or ``None`` with why
        and the index of the level that failed."""
        w, x, above = self.regularization, np.zeros(self._nv), np.zeros((0, self._nv))
        self.last_levels: list[np.ndarray] = []  # each level's acceleration, for the reference checks
        for level, tasks in enumerate(self._order_indices[k]):
            basis = null_basis(above, self.rank_tol) if level else self._eye
            d = basis.shape[1]
            if d == 0:  # the rows above span every direction (a posture task): nothing is left
                break
            A, b = level_terms(terms, tasks)
            AZ = A @ basis
            H = 2.0 * (AZ.T @ AZ + w * self._eye[:d, :d])
            g = 2.0 * AZ.T @ (A @ x - b)
            qp = self._level_qp(k, level, d)
            if level == 0:  # Z = I, x = 0: the joint bounds as the box
                z, why = qp.solve(H, g, mass, low, up, lo, hi)
            else:
                free, mx = self._free[d], mass @ x
                C = np.vstack([basis, mass @ basis])
                lower, upper = rounding_allowed(
                    np.concatenate([lo - x, low - mx]), np.concatenate([hi - x, up - mx]), np.linalg.norm(C, axis=1)
                )
                z, why = qp.solve(H, g, C, lower, upper, -free, free)
            if z is None:
                names = " + ".join(terms.tasks[t].name for t in tasks)
                return None, f"level {level + 1} ({names}): {why}", level
            x = x + basis @ z
            self.last_levels.append(x)
            above = np.vstack([above, A])
        return x, None, None

    # -- symbolic form ---------------------------------------------------------------------------
    def symbolic_torques(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, params: ca.SX, qp: SymbolicQP
    ) -> ca.SX:
        if self._cascade_on_contacts is not None:
            return self._symbolic_on_contacts(skin, terms, alpha, qp)
        nv = skin.theta.shape[0]
        mass, bias = skin.inertia, skin.bias
        lo, hi = self.symbolic_bounds(skin)
        effort = self.symbolic_effort(skin)
        low, up = -effort - bias, effort - bias
        H, g, C, lower, upper, lbx, ubx = symbolic_elastic_data(lo, hi, mass, low, up)
        solution, _, _ = qp.solve(H, g, C, lower, upper, lbx, ubx)
        # the elastic QP always has a solution (its slacks absorb any conflict), and with its
        # slacks weighed 1e9 its point misses rows by rounding of 1e-4 (a conflict of 19 rad/s^2
        # on the Jaco): only a point that is not finite fails it; a slack that came short by
        # rounding shows in level 0
        elastic_failed = ca.logic_not(ca.mmax(ca.fabs(solution)) < INFINITE)
        slack = ca.fmax(solution[nv:], 0.0)
        tol = symbolic_slack_tol(lo, hi)
        short = ca.mmax(slack) > tol
        give = given_way(slack, tol)
        bounds = (lo - give, hi + give, low, up)
        orders = self._order_indices
        if len(orders) == 1:
            x, failed = self._symbolic_cascade(skin, terms, 0, bounds, qp)
        else:  # only the scheduled order's QPs run: floor(s n_orders), the last for s = 1
            index = ca.fmin(ca.floor(alpha[0] * len(orders)), len(orders) - 1)
            x, failed = qp.select(
                index,
                [
                    lambda sub, k=k: list(self._symbolic_cascade(skin, terms, k, bounds, sub))
                    for k in range(len(orders))
                ],
            )
        failed = ca.logic_or(failed, elastic_failed)
        qp.report(ca.logic_or(failed, short))
        return self.symbolic_limited(skin, mass @ x + bias, failed)

    def _symbolic_on_contacts(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, qp: SymbolicQP
    ) -> ca.SX:
        """The symbolic twin of :meth:`_torques_on_contacts`: level 0 once, then the scheduled
        order's levels over accelerations and wrenches
        (:meth:`~.contact_qp.ContactCascade.symbolic_levels`), or the standing fallback where a
        level failed."""
        cascade = self._cascade_on_contacts
        assert cascade is not None
        orders = self._order_indices

        def levels(k: int) -> list[tuple[ca.SX, ca.SX]]:
            return [
                (ca.vertcat(*[terms.blocks[t][0] for t in tasks]), ca.vertcat(*[terms.blocks[t][1] for t in tasks]))
                for tasks in orders[k]
            ]

        # room in U for the contacts' equations and every level above the last, in any order
        above = max(sum(int(terms.blocks[t][0].shape[0]) for tasks in order[:-1] for t in tasks) for order in orders)
        start = cascade.symbolic_start(skin, self.symbolic_bounds(skin), cascade.n_equal + above, qp)
        if len(orders) == 1:
            u, failed = cascade.symbolic_levels(skin, start, levels(0), qp)
        else:  # only the scheduled order's QPs run
            index = ca.fmin(ca.floor(alpha[0] * len(orders)), len(orders) - 1)
            branches = [
                lambda sub, k=k: list(cascade.symbolic_levels(skin, start, levels(k), sub)) for k in range(len(orders))
            ]
            u, failed = qp.select(index, branches)
        qp.report(failed)
        effort = self.symbolic_effort(skin)
        fallback = ca.fmin(ca.fmax(skin.bias * ca.DM(skin.robot.actuated.astype(float)), -effort), effort)
        return ca.if_else(failed, fallback, u)

    def _symbolic_cascade(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, k: int, bounds: tuple[ca.SX, ...], qp: SymbolicQP
    ) -> tuple[ca.SX, ca.SX]:
        """The acceleration of order ``k``'s cascade, and whether any of its QPs failed (symbolic:
        each level over ``y`` in R^nv with ``qdd = x + N y``, :func:`~.null_space.symbolic_null_projector`).

        The rows above are held as the columns of ``U`` (nv, every row above: orthonormal or zero),
        carried past each QP; a level's data and its rows' Gram-Schmidt are functions written once
        per level height (:func:`_level_data_function`,
        :func:`~.projectors.rows_into_basis_function`) and called per level, so a stack of a
        dozen tasks is not a dozen copies of the same code."""
        nv = skin.theta.shape[0]
        w, mass = self.regularization, skin.inertia
        lo, hi, low, up = bounds
        levels = self._order_indices[k]
        width = sum(sum(terms.blocks[t][0].shape[0] for t in tasks) for tasks in levels[:-1])
        x, U, failed, filled = ca.SX.zeros(nv), ca.SX.zeros(nv, max(width, 1)), ca.SX(0), 0
        for level, tasks in enumerate(levels):
            a_k = ca.vertcat(*[terms.blocks[t][0] for t in tasks])
            b_k = ca.vertcat(*[terms.blocks[t][1] for t in tasks])
            last = level == len(levels) - 1 or any(spans_everything(terms.blocks[t][0]) for t in tasks)
            if level == 0:
                H = 2.0 * (a_k.T @ a_k + w * ca.SX.eye(nv))
                x, level_failed, (U,) = qp.solve(H, -2.0 * a_k.T @ b_k, mass, low, up, lo, hi, carry=[U])
            else:
                data = _level_data_function(nv, a_k.shape[0], U.shape[1], w)
                H, g, C, lower, upper, N = data(x, U, a_k, b_k, mass, lo, hi, low, up)
                free = ca.DM.ones(nv) * BIG  # no box on y (the QP treats huge bounds as none)
                y, level_failed, (N, x, U) = qp.solve(H, g, C, lower, upper, -free, free, carry=[N, x, U])
                x = x + N @ y
            failed = ca.logic_or(failed, level_failed)
            if last:  # a posture task: nothing is left to the levels below
                break
            U = rows_into_basis_function(nv, a_k.shape[0], U.shape[1], filled, self.rank_tol)(U, a_k)
            filled += a_k.shape[0]
        return x, failed


@functools.lru_cache(maxsize=64)
def _level_data_function(nv: int, height: int, width: int, w: float) -> ca.Function:
    """``(x, U, A, b, M, lo, hi, low, up) -> (H, g, C, lower, upper, N)``: a level's QP over ``y``
    with ``qdd = x + N y``, ``N = I - U U^T`` (the columns of ``U`` the rows above, orthonormal or
    zero), as one function (never inlined: its code is written once per shape), of dense matrix
    products (MX: loops in the generated code; unrolled, an iCub level was 60 000 lines of C)."""
    x, U, A, b = ca.MX.sym("x", nv), ca.MX.sym("U", nv, width), ca.MX.sym("A", height, nv), ca.MX.sym("b", height)
    mass, lo, hi, low, up = ca.MX.sym("M", nv, nv), *(ca.MX.sym(n, nv) for n in ("lo", "hi", "low", "up"))
    N = symbolic_null_projector(U)
    AN = ca.mtimes(A, N)
    H = 2.0 * (ca.mtimes(AN.T, AN) + w * ca.MX.eye(nv))
    g = 2.0 * ca.mtimes(AN.T, ca.mtimes(A, x) - b)
    MN = ca.mtimes(mass, N)
    C = ca.vertcat(N, MN)
    Mx = ca.mtimes(mass, x)
    lower, upper = rounding_allowed(ca.vertcat(lo - x, low - Mx), ca.vertcat(hi - x, up - Mx), ca.sqrt(ca.sum2(C * C)))
    inputs = [x, U, A, b, mass, lo, hi, low, up]
    return ca.Function("softprio_hqp_level", inputs, [H, g, C, lower, upper, N], {"never_inline": True})
