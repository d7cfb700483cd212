"""Joint position and velocity limits as bounds on the next joint acceleration, in both forms."""

from __future__ import annotations

from typing import Any, TypeVar, overload

import casadi as ca
import numpy as np

from ..constraints import BIG
from ..kinematics import Kinematics
from ..robots import Robot
from ..symbolic import SymbolicKinematics
from ..symbolic_qp import DAQP_PRIMAL_TOL, FEASIBILITY_TOL, finite_magnitudes
from ..twins import Matrix

#: A CasADi expression of either kind (a function of one kind returns that kind).
Symbolic = TypeVar("Symbolic", ca.SX, ca.MX)

#: The margin a bound within the solver's tolerance of ``z = 0`` is set to, as a fraction of
#: that tolerance (:func:`rounding_allowed`).
INSIDE = 0.01
#: What the position bound holds inside the range over its look-ahead (:class:`AccelerationBounds`).
JOINT_BOUNDS = ("end", "path")


@overload
def rounding_allowed(lower: np.ndarray, upper: np.ndarray, norms: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...
@overload
def rounding_allowed(lower: ca.SX, upper: ca.SX, norms: ca.SX) -> tuple[ca.SX, ca.SX]: ...
@overload
def rounding_allowed(lower: ca.MX, upper: ca.MX, norms: ca.MX) -> tuple[ca.MX, ca.MX]: ...
def rounding_allowed(lower: Any, upper: Any, norms: Any) -> tuple[Any, Any]:
    """Rows ``lower <= C z <= upper`` (``norms`` the rows' norms) that ``z = 0`` (the point of a QP
    solved before) meets up to the solver's tolerance, with ``z = 0`` strictly inside them.

    The tolerance ``tol`` is what a solved QP may miss its bounds by (DAQP's primal tolerance plus
    :data:`~softprio_qp.symbolic_qp.FEASIBILITY_TOL` relative, as
    :meth:`~softprio_qp.symbolic_qp.RecordedQP.solve_mx` judges). A side within ``tol`` of 0 (the
    level above ended on that bound) is set ``INSIDE * tol`` times the row's norm beyond 0, so
    that two rows tight at ``z = 0`` do not pin the level to a slab thinner than DAQP resolves
    (antiparallel rows of two joints on their bounds made it report a feasible level
    infeasible), while ``z`` moves by at most that much through it; a side further than ``tol``
    on the wrong side is left, to fail. Both forms (symbolic: SX or MX); an infinite side is at or
    beyond :data:`BIG`.
    """
    if isinstance(lower, (ca.SX, ca.MX)):
        return _symbolic_rounding(lower, upper, norms)
    assert isinstance(lower, np.ndarray) and isinstance(upper, np.ndarray) and isinstance(norms, np.ndarray)
    magnitudes = np.abs(np.concatenate([lower, upper]))
    limit = DAQP_PRIMAL_TOL + FEASIBILITY_TOL * (1.0 + float(magnitudes[np.isfinite(magnitudes)].max(initial=0.0)))
    margin = INSIDE * limit * norms
    lower = np.where((lower > -margin) & (lower <= limit), -margin, lower)
    return lower, np.where((upper < margin) & (upper >= -limit), margin, upper)


def _symbolic_rounding(lower: Symbolic, upper: Symbolic, norms: Symbolic) -> tuple[Symbolic, Symbolic]:
    """:func:`rounding_allowed` of CasADi expressions (SX or MX)."""
    sides = ca.fabs(ca.vertcat(lower, upper))
    tol = DAQP_PRIMAL_TOL + FEASIBILITY_TOL * (1.0 + ca.mmax(finite_magnitudes(sides, BIG)))
    inside = INSIDE * tol * norms
    return (
        ca.if_else(ca.logic_and(lower > -inside, lower <= tol), -inside, lower),
        ca.if_else(ca.logic_and(upper < inside, upper >= -tol), inside, upper),
    )


class AccelerationBounds:
    """Joint position and velocity limits as bounds on the next ``qdd``.

    Velocity: ``|qd + n dt qdd| <= v_max``, the speed reaching its limit in no less than
    ``n = velocity_horizon`` periods; with ``n = 1`` (the default) in one: a dead-beat loop on the
    speed while the bound is active, right for a plant that applies the torque when it is
    computed. On a plant ``d`` periods late the active bound runs ``v_k+1 = v_k + (v_max -
    v_k-d) / n``, whose roots are those of ``z^(d+1) - z^d + 1/n``: largest modulus 1.0 for
    ``n = 1, d = 1`` (on the edge), 1.15 for ``d = 2`` (unstable: the joint oscillates across its
    speed limit until the limits conflict), 0.94 for ``n = 2`` and 0.84 for ``n = 3`` at
    ``d = 2`` (``tests/test_bounds.py``). A joint below its limit never crosses it on the model
    with any ``n >= 1``; a larger ``n`` only brakes earlier. Position, over ``horizon`` control periods ``h`` with
    ``qdd`` held: ``lower + margin <= q + h qd + h^2 / 2 qdd <= upper - margin``. The look-ahead
    is a model, not a guarantee (the next steps choose new accelerations, and the simulated arm
    has friction the bound does not know), hence the margin. Where the bounds disagree (a joint
    already moving too fast towards its limit) the bound that brakes hardest wins.

    That bound holds the look-ahead's *end* inside the range. A joint braking towards its stop
    (``qd < 0``, ``qdd > 0`` at the lower one) follows a parabola whose lowest point
    ``q - qd^2 / (2 qdd)``, at ``t* = -qd / qdd``, can lie inside the window and past the stop
    while its end is back inside: re-planned every step, the joint then creeps past the margin
    (measured on ``talos-table``'s ``ghc``: an ankle 1 cm past its margin and 0.2 mrad past its
    stop). With ``path=True`` the lowest point is held inside as well where it falls within the
    window (``q - L < -qd h / 2`` for ``L = lower + margin``): ``qdd >= qd^2 / (2 (q - L))``, equal
    to the end's bound where the two meet, so the bound stays continuous; the upper side mirrors
    it. Then every point of the held parabola over the window is inside the range.

    Args:
        robot: The robot.
        dt: Control period [s].
        horizon: Periods ahead the position bound looks.
        velocity: Bound the joint speeds.
        position: Bound the joint positions.
        margin: Distance kept from the position limits [rad or m].
        path: Hold the whole look-ahead inside the range, not only its end (above).
        velocity_horizon: ``n``, periods over which the velocity bound lets a speed reach its
            limit (above).
    """

    def __init__(
        self,
        robot: Robot,
        dt: float,
        horizon: int = 10,
        velocity: bool = True,
        position: bool = True,
        margin: float = 0.01,
        path: bool = False,
        velocity_horizon: int = 1,
    ) -> None:
        self.dt = float(dt)
        self.path = bool(path)
        self.h = float(horizon) * self.dt
        self.velocity = velocity and bool(np.all(np.isfinite(robot.velocity_limit)))
        self.position = position
        self._vmax = np.asarray(robot.velocity_limit, dtype=float)
        self._bounded_v = np.flatnonzero(robot.bounded)
        self._bounded_q = robot.angle_q_index[robot.bounded]
        self._lower = robot.lower[robot.bounded] + margin
        self._upper = robot.upper[robot.bounded] - margin
        self._inf = np.full(robot.nv, np.inf)
        self._velocity_gain = 1.0 / (float(velocity_horizon) * self.dt)
        self._position_gain = 2.0 / self.h**2
        self._all_bounded = len(self._bounded_v) == robot.nv

    def __call__(self, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` on ``qdd``, each (nv,) [rad/s^2]."""
        qd = kin.qd
        lo, hi = self._velocity_bounds(qd)
        if self.position and len(self._bounded_v):
            v = self._bounded_v
            ahead = kin.q[self._bounded_q] + self.h * qd[v]  # where the joints coast to
            lo_p = (self._lower - ahead) * self._position_gain
            hi_p = (self._upper - ahead) * self._position_gain
            if self.path:
                lo_p, hi_p = self._turning(kin.q[self._bounded_q], qd[v], lo_p, hi_p)
            if self._all_bounded:
                lo = np.maximum(lo, lo_p)
                hi = np.minimum(hi, hi_p)
            else:
                lo = lo.copy()
                lo[v] = np.maximum(lo[v], lo_p)
                hi[v] = np.minimum(hi[v], hi_p)
        return self._braking(lo, hi, qd)

    def _velocity_bounds(self, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The velocity limits' ``(lo, hi)`` on ``qdd``: the speed at its limit in ``n`` periods
        (infinite without velocity limits)."""
        if not self.velocity:
            return -self._inf, self._inf.copy()
        return (-self._vmax - qd) * self._velocity_gain, (self._vmax - qd) * self._velocity_gain

    def sources(self, kin: Kinematics) -> list[tuple[str, str]]:
        """For each joint, which limit sets its lower and its upper bound now: ``"position"``,
        ``"velocity"`` or ``"no"`` (for a failed step's diagnosis, not the control loop)."""
        lo, hi = self(kin)
        qd = kin.qd
        v_lo, v_hi = self._velocity_bounds(qd)

        def name(value: float, velocity_bound: float) -> str:
            if not np.isfinite(value):
                return "no"
            return "velocity" if value == velocity_bound else "position"

        return [(name(lo[j], v_lo[j]), name(hi[j], v_hi[j])) for j in range(len(qd))]

    def symbolic(self, skin: SymbolicKinematics) -> tuple[ca.SX, ca.SX]:
        """The same bounds on a symbolic state (joint angles or a floating base's configuration
        ``skin.theta``, speeds ``skin.qd``)."""
        nv = skin.robot.nv
        qd = skin.qd
        lo: list[ca.SX | float] = [-BIG] * nv
        hi: list[ca.SX | float] = [BIG] * nv
        if self.velocity:
            lo = [(-self._vmax[j] - qd[j]) * self._velocity_gain for j in range(nv)]
            hi = [(self._vmax[j] - qd[j]) * self._velocity_gain for j in range(nv)]
        if self.position:
            # theta holds the angles in velocity order, or on a floating base the configuration
            where = self._bounded_q if skin.sym.floating else self._bounded_v
            for k, j in enumerate(self._bounded_v):
                q_j = skin.theta[int(where[k])]
                ahead = q_j + self.h * qd[int(j)]  # where the joint coasts to
                lo_p = (self._lower[k] - ahead) * self._position_gain
                hi_p = (self._upper[k] - ahead) * self._position_gain
                if self.path:
                    lo_p, hi_p = self._turning(q_j, qd[int(j)], lo_p, hi_p, self._lower[k], self._upper[k])
                lo[j] = ca.fmax(lo[j], lo_p)
                hi[j] = ca.fmin(hi[j], hi_p)
        return self._braking(ca.SX(ca.vertcat(*lo)), ca.SX(ca.vertcat(*hi)), qd)

    def _turning(self, q: Any, qd: Any, lo_p: Any, hi_p: Any, lower: Any = None, upper: Any = None) -> tuple[Any, Any]:
        """The position bounds ``lo_p, hi_p`` with the held parabola's turning point inside the
        range where it falls within the window (the class text), in the form of ``q`` (NumPy
        arrays of the bounded joints, or one joint's CasADi expressions with its ``lower`` and
        ``upper``)."""
        lower = self._lower if lower is None else lower
        upper = self._upper if upper is None else upper
        room_low, room_up = q - lower, upper - q  # how far inside the margins the joint is
        half = 0.5 * self.h
        if isinstance(q, (ca.SX, ca.MX)):
            turn_low = ca.logic_and(ca.logic_and(qd < 0, room_low > 0), room_low < -qd * half)
            turn_up = ca.logic_and(ca.logic_and(qd > 0, room_up > 0), room_up < qd * half)
            lo_t = ca.if_else(turn_low, qd**2 / (2.0 * ca.fmax(room_low, 1e-12)), lo_p)
            hi_t = ca.if_else(turn_up, -(qd**2) / (2.0 * ca.fmax(room_up, 1e-12)), hi_p)
            return ca.fmax(lo_p, lo_t), ca.fmin(hi_p, hi_t)
        turn_low = (qd < 0) & (room_low > 0) & (room_low < -qd * half)
        turn_up = (qd > 0) & (room_up > 0) & (room_up < qd * half)
        lo_t = np.where(turn_low, qd**2 / (2.0 * np.maximum(room_low, 1e-12)), lo_p)
        hi_t = np.where(turn_up, -(qd**2) / (2.0 * np.maximum(room_up, 1e-12)), hi_p)
        return np.maximum(lo_p, lo_t), np.minimum(hi_p, hi_t)

    @overload
    @staticmethod
    def _braking(lo: np.ndarray, hi: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...
    @overload
    @staticmethod
    def _braking(lo: ca.SX, hi: ca.SX, qd: ca.SX) -> tuple[ca.SX, ca.SX]: ...
    @staticmethod
    def _braking(lo: Matrix, hi: Matrix, qd: Matrix) -> tuple[Matrix, Matrix]:
        """Where the bounds disagree, brake as hard as the tighter one asks (both forms)."""
        if isinstance(lo, ca.SX) and isinstance(hi, ca.SX) and isinstance(qd, ca.SX):
            clash = lo > hi
            braked = ca.if_else(qd > 0, hi, lo)
            lo = ca.if_else(clash, braked, lo)
            return lo, ca.if_else(clash, braked, hi)
        assert isinstance(lo, np.ndarray) and isinstance(hi, np.ndarray) and isinstance(qd, np.ndarray)
        clashing = lo > hi
        if clashing.any():
            # moving too fast towards a limit: brake as hard as the tighter bound asks
            lo = lo.copy()
            hi = hi.copy()
            toward_upper = qd[clashing] > 0.0
            lo[clashing] = np.where(toward_upper, hi[clashing], lo[clashing])
            hi[clashing] = lo[clashing]
        return lo, hi
