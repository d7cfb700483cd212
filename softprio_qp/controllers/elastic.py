"""The elastic QP of a step's limits: the least they must give way, which rows conflict, in
both forms.

The QP controllers hold two sets of rows on ``qdd``: the joint bounds ``lo <= qdd <= hi`` (the
position and velocity limits, :class:`~softprio_qp.controllers.bounds.AccelerationBounds`) and
the torque limits ``-tau - f <= M qdd <= tau - f``. Each set alone can always be met; together
they may not (a joint that must brake harder than its motor can). The elastic QP moves the
joint bounds by a slack ``s >= 0`` and charges for it::

    min  |qdd|^2 + |s|^2 + W sum(s)
    s.t. lo - s <= qdd <= hi + s,   -tau - f <= M qdd <= tau - f,   s >= 0

The linear charge is an exact penalty: with ``W`` (:data:`SLACK_WEIGHT`) above every multiplier
of the feasible QP, ``s = 0`` exactly whenever the limits can all be met, and otherwise ``s`` is
the least total shortfall, row by row. The torque rows are never relaxed (a motor cannot give
more than it has): ``qdd = -M^-1 f`` meets them, so the elastic QP always has a solution.

It serves two purposes: ``hqp``'s first level (the bounds every level below holds, relaxed only
by the slack found here and reported), and the diagnosis of a QP controller's failed step
(:func:`explain`): a genuinely infeasible set of limits, named row by row, told apart from a
solver's false report.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..constraints import BIG
from ..symbolic_qp import finite_magnitudes
from .qp_solvers import DaqpQP

#: The price of a unit of slack, in the elastic QP's objective: above the multipliers of the
#: bounds of a feasible step (``2 |qdd|`` times the torque rows' coupling), so that the penalty
#: is exact.
SLACK_WEIGHT = 1e9
#: A slack above this (times 1 + the largest bound's magnitude) is a shortfall to report, not
#: the solver's rounding.
SLACK_TOL = 1e-6


@dataclass(frozen=True)
class Relaxation:
    """The elastic QP's answer at one step.

    Attributes:
        point: A ``qdd`` that meets the relaxed bounds and the torque limits (nv,).
        slack: How far each joint's bound had to move (nv,) [rad/s^2]; zero where it holds.
        lower, upper: The bounds on ``qdd`` moved by the slack, and by ``tol`` more where a bound
            gave way (:func:`given_way`) (nv,): what the levels below hold.
        torque_rows: The joints whose torque limit the point is at (the rows the slack fought).
        tol: The slack under which a row counts as kept.
    """

    point: np.ndarray
    slack: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    torque_rows: np.ndarray
    tol: float

    @property
    def short(self) -> np.ndarray:
        """Indices of the joints whose bound could not be kept."""
        return np.flatnonzero(self.slack > self.tol)

    @property
    def feasible(self) -> bool:
        """Whether every stated limit can be met at this step."""
        return len(self.short) == 0


def elastic_data(
    lo: np.ndarray, hi: np.ndarray, mass: np.ndarray, low: np.ndarray, up: np.ndarray
) -> tuple[np.ndarray, ...]:
    """``(H, g, C, lower, upper, lbx, ubx)`` of the elastic QP over ``(qdd, s)`` (numeric)."""
    n = len(lo)
    eye, zero = np.eye(n), np.zeros((n, n))
    H = 2.0 * np.eye(2 * n)
    g = np.concatenate([np.zeros(n), np.full(n, SLACK_WEIGHT)])
    C = np.block([[eye, eye], [eye, -eye], [mass, zero]])
    inf = np.full(n, np.inf)
    lower = np.concatenate([np.where(np.isfinite(lo), lo, -np.inf), -inf, low])
    upper = np.concatenate([inf, np.where(np.isfinite(hi), hi, np.inf), up])
    lbx = np.concatenate([np.full(n, -np.inf), np.zeros(n)])
    return H, g, C, lower, upper, lbx, np.full(2 * n, np.inf)


def symbolic_elastic_data(lo: ca.SX, hi: ca.SX, mass: ca.SX, low: ca.SX, up: ca.SX) -> tuple[ca.SX, ...]:
    """The symbolic twin of :func:`elastic_data` (infinite sides as :data:`BIG`)."""
    n = lo.shape[0]
    eye, zero = ca.DM.eye(n), ca.DM.zeros(n, n)
    H = ca.SX(2.0 * ca.DM.eye(2 * n))
    g = ca.SX(ca.vertcat(ca.DM.zeros(n), ca.DM.ones(n) * SLACK_WEIGHT))
    C = ca.vertcat(ca.horzcat(eye, eye), ca.horzcat(eye, -eye), ca.horzcat(mass, zero))
    big = ca.DM.ones(n) * BIG
    lower = ca.vertcat(lo, -big, low)
    upper = ca.vertcat(big, hi, up)
    return H, g, C, lower, upper, ca.SX(ca.vertcat(-big, ca.DM.zeros(n))), ca.SX(ca.vertcat(big, big))


def slack_tol(lo: np.ndarray, hi: np.ndarray) -> float:
    """:data:`SLACK_TOL` scaled by the largest finite bound."""
    finite = np.concatenate([lo[np.isfinite(lo)], hi[np.isfinite(hi)]])
    return SLACK_TOL * (1.0 + float(np.abs(finite).max(initial=0.0)))


def relax(
    solver: DaqpQP, lo: np.ndarray, hi: np.ndarray, mass: np.ndarray, low: np.ndarray, up: np.ndarray
) -> Relaxation | None:
    """The elastic QP solved by ``solver`` (a :class:`DaqpQP` of ``2 nv`` variables and ``3 nv``
    rows), or ``None`` when even it fails (non-finite data)."""
    n = len(lo)
    x, _ = solver.solve(*elastic_data(lo, hi, mass, low, up))
    if x is None:
        return None
    point, slack = x[:n], np.maximum(x[n:], 0.0)
    mq = mass @ point
    margin = 1e-7 * (1.0 + np.abs(mq))
    at_limit = np.flatnonzero((mq <= low + margin) | (mq >= up - margin))
    tol = slack_tol(lo, hi)
    give = given_way(slack, tol)
    return Relaxation(point, slack, lo - give, hi + give, at_limit, tol)


def given_way(slack: Any, tol: Any) -> Any:
    """How far each joint bound is moved for the levels below, in either form: its slack, and
    the tolerance more where it gave way (``slack > tol``). Moved by the slack alone, the bound
    and the torque limit that fought it enclose a sliver a rounding wide, which one DAQP solves
    and another calls infeasible (measured: the exported ``hqp`` sent gravity compensation where
    the Python one sent the hierarchy's torques, 62 N.m apart)."""
    if isinstance(slack, (ca.SX, ca.MX)):
        return slack + ca.if_else(slack > tol, tol, 0.0)
    return slack + np.where(slack > tol, tol, 0.0)


def describe(relaxation: Relaxation, joint_names: list[str], sources: list[tuple[str, str]]) -> str:
    """The conflict in words: each joint whose bound had to move (which limit set it, what it
    asked, what the torque limits allow) and the torque limits that held it back.

    Args:
        relaxation: The elastic QP's answer.
        joint_names: The names of the robot's joints, one per velocity.
        sources: For each joint, the limits that set its lower and upper bound
            (:meth:`~softprio_qp.controllers.bounds.AccelerationBounds.sources`).
    """
    parts = []
    for j in relaxation.short:
        give = given_way(relaxation.slack[j], relaxation.tol)
        stated_lo, stated_hi = relaxation.lower[j] + give, relaxation.upper[j] - give
        side, asked, bound = (0, ">=", stated_lo) if relaxation.point[j] < stated_lo else (1, "<=", stated_hi)
        parts.append(
            f"joint {j + 1} ({joint_names[j]}): its {sources[j][side]} limit asks qdd {asked} {bound:.4g} rad/s^2, "
            f"the torque limits allow {relaxation.point[j]:.4g}"
        )
    held = ", ".join(str(int(j) + 1) for j in relaxation.torque_rows) or "none at their limit"
    return f"the limits conflict: {'; '.join(parts)} (torque limits of joints {held})"


def explain(relaxation: Relaxation | None, joint_names: list[str], sources: list[tuple[str, str]]) -> str:
    """Why a QP over the limits ``relaxation`` answered for had no solution: the conflicting rows
    (:func:`describe`) when the limits cannot all be met, or that the solver's report was false
    when the elastic QP meets every one of them (``None``: the elastic QP failed too)."""
    if relaxation is None:
        return "the limits are not finite"
    if relaxation.feasible:
        return "the solver reported a failure, but the limits can all be met (an elastic re-solve meets every bound)"
    return describe(relaxation, joint_names, sources)


def symbolic_slack_tol(lo: ca.SX, hi: ca.SX) -> ca.SX:
    """The symbolic twin of :func:`slack_tol` (a bound at :data:`BIG` is infinite)."""
    both = ca.vertcat(lo, hi)
    finite = finite_magnitudes(both, BIG)
    return SLACK_TOL * (1.0 + ca.mmax(finite))
