"""A strict hierarchy (``hqp``): the stack of tasks solved level by level, a cascade of QPs.

The practitioners' baseline beside the soft priorities (TSID's and OpenSoT's stacks): the tasks
are ranked, and each level minimises its own error without degrading any level above it. The
robot's limits are the top level, a hard constraint of every QP: joint position and velocity
limits as bounds on the next ``qdd``, torque limits on ``u = M qdd + f`` (as ``uf-qp``). With
``x_k`` the acceleration the levels above ``k`` chose and ``N_k`` the orthogonal projector onto
the null space of their rows, level ``k`` solves, over ``y`` (nv variables)::

    min_y  |A_k (x_k + N_k y) - b_k|^2 + eps |y|^2
    s.t.   qdd_lo <= x_k + N_k y <= qdd_hi,   -tau - f <= M (x_k + N_k y) <= tau - f

and ``x_{k+1} = x_k + N_k y``: every level above keeps its task acceleration exactly
(``A_j N_k = 0``), and ``y = 0`` is feasible (the level above's solution), so no level can be
made infeasible by the ones below. (The bounds of ``N_k y`` are widened to include 0 where
rounding put ``x_k`` a hair outside them: with an empty null space, ``N_k ~ 0``, an exact solver
would otherwise call the level infeasible.) ``N_k = I - U^T U`` with ``U`` the rows of the levels above
orthonormalised by the projectors' Gram-Schmidt rule
(:func:`~softprio_qp.controllers.projectors.orthonormalised`); a task whose rows span everything
(a posture) leaves nothing to the levels below it.

What it learns: *when to switch between orders*. A scenario (or ``--option orders=...``) gives one
or more orders of its tasks; the controller takes one priority profile ``s(t)`` in [0, 1] and runs
order ``floor(s n_orders)`` at each step — a strict hierarchy whose ranking changes at learned
times, the switching the GHC literature learns as smooth transitions. Blending levels instead
would give up the guarantee a strict hierarchy is for; that soft case is ``ghc``'s. With a
single order the profile changes nothing and the controller is the fixed stack.

The symbolic form solves the cascade of every order (one DAQP QP per level in the generated
code) and selects the scheduled one.
"""

from __future__ import annotations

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
from ..symbolic_qp import SymbolicQP
from ..tasks import Task
from .base import Torques, register
from .projectors import orthonormalised, symbolic_orthonormalised
from .qp import QPController, QPOptions


def parse_orders(value: Any) -> list[list[str]] | None:
    """Orders from the command line's ``orders=a>b>c;b>a>c`` (task names ranked by ``>``, orders
    separated by ``;``), or as given (a list of lists of names); ``None`` for the scenario's."""
    if value is None:
        return None
    if isinstance(value, str):
        return [[name.strip() for name in order.split(">")] for order in value.split(";") if order.strip()]
    if isinstance(value, (list, tuple)) and all(isinstance(o, (list, tuple)) for o in value):
        return [[str(name) for name in order] for order in value]
    raise ConfigurationError(f"orders must be lists of task names or 'a>b>c;b>a>c', got {value!r}")


@register("hqp")
class HQPController(QPController):
    """A strict stack of tasks, one QP per level, switching between orders at learned times.

    Args:
        orders: Orders of the tasks by name, highest level first (every task once in each); the
            task list's own order when omitted.
        regularization: ``eps``, the weight of ``|y|^2`` in every level (strict convexity; the
            smallest change that serves the level).
        rank_tol: Gram-Schmidt rank rule of the levels' null spaces.
        qp: The :class:`~softprio_qp.controllers.qp.QPOptions`, but ``qp_solver`` defaults to
            ``"daqp"``: a level's constraints ``[N; M N]`` are rank
            deficient by construction (``N`` a projector), and on such QPs ProxSuite 0.x can
            loop without returning (a learned ``jaco-wall`` profile's replay hung for minutes
            inside ``solve``, its iteration limit notwithstanding; DAQP replays it in 4.7 s). DAQP
            is also the solver of the generated code, so both forms solve the same QPs.
    """

    #: the profile picks an order through ``floor(s n_orders)``: the fitness is piecewise
    #: constant in the parameters, its gradient zero wherever it exists
    smooth_in_priorities = False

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
        self._order_indices: list[list[int]] = []

    def profiles(self, n_tasks: int) -> int:
        return 1  # the schedule s(t) of the orders

    def resolve_orders(self, tasks: Sequence[Task]) -> list[list[int]]:
        """The orders as task indices.

        Raises:
            ConfigurationError: For an order that does not rank every task exactly once (naming
                the tasks there are).
        """
        names = [t.name for t in tasks]
        orders = self.orders if self.orders is not None else [names]
        resolved = []
        for order in orders:
            if sorted(order) != sorted(names):
                raise ConfigurationError(
                    f"hqp order {' > '.join(order)} must rank every task once; the tasks are: {', '.join(names)}"
                )
            resolved.append([names.index(name) for name in order])
        return resolved

    def reset(self, robot: Robot, tasks: Sequence[Task], dt: float) -> None:
        self._order_indices = self.resolve_orders(tasks)
        nv = robot.nv
        self._nv = nv
        self._prepare(robot, nv, 2 * nv, dt)
        self._level_qps = [[self.new_qp(nv, 2 * nv) for _ in order] for order in self._order_indices]
        self._free = np.full(nv, np.inf)

    def _pick(self, schedule: Any) -> int:
        """The order of this step: ``floor(s n_orders)``, the last for ``s = 1``."""
        return min(int(float(schedule) * len(self._order_indices)), len(self._order_indices) - 1)

    def torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Torques | np.ndarray:
        k = self._pick(alpha[0])
        nv, eye, w = self._nv, np.eye(self._nv), self.regularization
        mass, bias = kin.inertia, kin.bias
        lo, hi = self._bounds(kin)
        x = np.zeros(nv)
        rows: list[np.ndarray] = []  # the levels above, their rows in order
        for level, task in enumerate(self._order_indices[k]):
            A, b = terms.A[terms.slices[task]], terms.b[terms.slices[task]]
            basis = orthonormalised(rows, self.rank_tol, nv)[0] if rows else np.zeros((0, nv))
            N = eye - basis.T @ basis  # null space of the levels above
            AN = A @ N
            H = 2.0 * (AN.T @ AN + w * eye)
            g = 2.0 * AN.T @ (A @ x - b)
            C = np.vstack([N, mass @ N])
            mx = mass @ x
            # y = 0 is feasible (x met every bound above): rounding must not make it look otherwise
            lower = np.minimum(np.concatenate([lo - x, -self._effort - bias - mx]), 0.0)
            upper = np.maximum(np.concatenate([hi - x, self._effort - bias - mx]), 0.0)
            y, why = self._level_qps[k][level].solve(H, g, C, lower, upper, -self._free, self._free)
            if y is None:
                return self._fallback(kin, f"level {level + 1} ({terms.tasks[task].name}): {why}")
            x = x + N @ y
            rows.extend(A)
        return cast("np.ndarray", np.clip(kin.inertia_times(x) + bias, -self._effort, self._effort))

    # -- symbolic form ---------------------------------------------------------------------------
    def symbolic_torques(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, params: ca.SX, qp: SymbolicQP
    ) -> ca.SX:
        orders = self._order_indices
        if len(orders) == 1:
            torque, failed = self._symbolic_cascade(skin, terms, orders[0], qp)
        else:  # only the scheduled order's QPs run: floor(s n_orders), the last for s = 1
            index = ca.fmin(ca.floor(alpha[0] * len(orders)), len(orders) - 1)
            torque, failed = qp.select(
                index,
                [lambda sub, order=order: list(self._symbolic_cascade(skin, terms, order, sub)) for order in orders],
            )
        qp.report(failed)
        return self.symbolic_limited(skin, torque, failed)

    def _symbolic_cascade(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, order: Sequence[int], qp: SymbolicQP
    ) -> tuple[ca.SX, ca.SX]:
        """The torques of one order's cascade, and whether any of its QPs failed (symbolic)."""
        nv = skin.theta.shape[0]
        eye, w = ca.SX.eye(nv), self.regularization
        mass, bias = skin.inertia, skin.bias
        lo, hi = self.symbolic_bounds(skin)
        effort = self.symbolic_effort(skin)
        free = ca.DM.ones(nv) * BIG  # no box on y (the QP treats huge bounds as none)
        x = ca.SX.zeros(nv)
        basis: list[ca.SX] = []
        failed = ca.SX(0)
        for task in order:
            a_k, b_k = terms.blocks[task]
            N = eye - sum((u @ u.T for u in basis), ca.SX.zeros(nv, nv))  # null space of the levels above
            AN = a_k @ N
            H = 2.0 * (AN.T @ AN + w * eye)
            g = 2.0 * AN.T @ (a_k @ x - b_k)
            mx = mass @ x
            lower = ca.fmin(ca.vertcat(lo - x, -effort - bias - mx), 0.0)  # y = 0 stays feasible
            upper = ca.fmax(ca.vertcat(hi - x, effort - bias - mx), 0.0)
            y, level_failed, _ = qp.solve(H, g, ca.vertcat(N, mass @ N), lower, upper, -free, free)
            x = x + N @ y
            failed = ca.logic_or(failed, level_failed)
            basis += symbolic_orthonormalised(basis, [a_k[r, :].T for r in range(a_k.shape[0])], self.rank_tol)
        return mass @ x + bias, failed
