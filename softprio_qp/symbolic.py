"""Compact CasADi rigid-body kinematics and dynamics built from a Pinocchio model.

The pip ``pin`` wheel has no ``pinocchio.casadi``, so this module rebuilds what a control step
needs from the model's own parameters (joint placements, joint axes, body inertias, armature,
gravity): world placements of the joints and frames, the recursive Newton-Euler algorithm
(Featherstone 2008, ch. 5) for ``f = C(q, qd) qd + g(q)``, the joint-space inertia
``M = d RNEA(q, 0, qdd) / d qdd`` (exact: RNEA is linear in ``qdd``), and frame Jacobians and
``Jdot qd`` by automatic differentiation of the frame positions.

The state is the vector of joint *angles* ``theta`` (nv,): for a continuous joint, which
Pinocchio stores as ``(cos, sin)``, ``theta`` is its angle, and ``pin.integrate`` of such a joint
is the angle sum. On a floating base (a free-flyer root) ``theta`` is the configuration itself,
``(p, quat, joint angles)`` (nv + 1,), and ``qd`` starts with the base's twist in its own frame,
as in Pinocchio; every rate ``Jdot qd`` is then a derivative along the configuration's rate
``G(theta) qd`` (:meth:`SymbolicRobot.configuration_rate`: the base's position moves by
``R v``, its quaternion by ``q (x) (w, 0) / 2``). The whole body's centre of mass, its Jacobian
and the centroidal momentum matrix are built from the bodies' own terms. Tests hold every
quantity to Pinocchio's to 1e-10.

:class:`SymbolicKinematics` is the symbolic twin of :class:`~softprio_qp.kinematics.Kinematics`:
the same names (``inertia``, ``bias``, ``frame_position``, ``frame_jacobian``,
``frame_bias_acceleration``, ``solve_inertia``, ...), so a task's or a controller's symbolic form
reads like its numeric one. Each quantity is a *placeholder* symbol whose expression is kept
aside: the compiled engine substitutes them back, or, when a step holds a QP, computes them
once before the QP and passes them on to what follows it (so nothing is computed twice).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import TypeVar, cast

import casadi as ca
import numpy as np
import pinocchio as pin

from .robots import Robot
from .symbolic_linalg import (
    cholesky_lower,
    cholesky_solve,
    smallest_eigenvalue,
    solve_factored,
    solve_lower,
    symmetric_product,
)  # fmt: skip
from .symbolic_robot import SymbolicRobot

__all__ = [
    "SymbolicKinematics", "SymbolicRobot", "cholesky_lower", "cholesky_solve", "pinocchio_reference",
    "smallest_eigenvalue", "solve_factored", "solve_lower", "symmetric_product", "theta_of",
]  # fmt: skip

T = TypeVar("T")


class SymbolicKinematics:
    """What a control step needs about one symbolic state ``(theta, qd)``, as placeholders.

    The symbolic twin of :class:`~softprio_qp.kinematics.Kinematics` (same method names). Every
    quantity asked for is returned as a fresh symbol; :attr:`placeholders` and
    :attr:`expressions` pair each with its expression in ``theta`` and ``qd``.

    Args:
        sym: The robot's symbolic dynamics.
        theta: Joint angles, (nv,) SX; on a floating base the configuration (nv + 1,).
        qd: Joint velocities, (nv,) SX.
    """

    def __init__(self, sym: SymbolicRobot, theta: ca.SX, qd: ca.SX) -> None:
        self.sym = sym
        self.robot = sym.robot
        self.theta = theta
        self.qd = qd
        #: ``d theta / dt``: what every rate ``Jdot qd`` differentiates along.
        self.rate = sym.configuration_rate(theta, qd)
        self.placements = sym.joint_placements(theta)
        self._real: dict[object, ca.SX] = {}
        self._held: dict[object, ca.SX] = {}
        self._memo: dict[Hashable, object] = {}

    def _hold(self, key: object, make: ca.SX | Callable[[], ca.SX]) -> ca.SX:
        held = self._held.get(key)
        if held is None:
            expression = ca.densify(ca.SX(make() if callable(make) else make))
            self._real[key] = expression
            held = self._held[key] = ca.SX.sym(f"z{len(self._held)}", *expression.shape)
        return held

    def hold(self, key: object, expression: ca.SX) -> ca.SX:
        """A placeholder for any expression of the state (computed once, before a QP)."""
        return self._hold(key, expression)

    def real(self, key: object) -> ca.SX:
        """The expression behind the placeholder ``key`` (asking for it first)."""
        return self._real[key]

    @property
    def placeholders(self) -> list[ca.SX]:
        """The placeholder symbols handed out, in order."""
        return list(self._held.values())

    @property
    def expressions(self) -> list[ca.SX]:
        """Their expressions in ``theta`` and ``qd``, in the same order."""
        return [self._real[key] for key in self._held]

    def substitute(self, expressions: list[ca.SX]) -> list[ca.SX]:
        """``expressions`` with every placeholder replaced by what it stands for."""
        if not self._held:
            return list(expressions)
        holders = [ca.vec(h) for h in self.placeholders]
        reals = [ca.vec(e) for e in self.expressions]
        return ca.substitute(list(expressions), holders, reals)

    # -- the same names as Kinematics ----------------------------------------------------
    @property
    def inertia(self) -> ca.SX:
        """``M(theta)`` (nv, nv)."""
        return self._hold("M", lambda: self.sym.inertia(self.theta))

    @property
    def bias(self) -> ca.SX:
        """``f = C qd + g`` (nv,) [N.m]."""
        return self._hold("f", lambda: self.sym.bias(self.theta, self.qd))

    @property
    def cholesky(self) -> ca.SX:
        """Upper Cholesky factor ``R`` of ``M = R^T R``."""
        _ = self.inertia  # its expression is what R factorises
        return self._hold("R", lambda: cholesky_lower(self._real["M"]).T)

    def inertia_times(self, x: ca.SX) -> ca.SX:
        """``M x``."""
        return self.inertia @ x

    def solve_inertia(self, rhs: ca.SX) -> ca.SX:
        """``M^-1 rhs`` through the factor :attr:`cholesky`."""
        return solve_factored(self.cholesky.T, rhs)

    def frame_position(self, frame_id: int) -> ca.SX:
        """World position of a frame (3,) [m]."""
        return self._hold(("p", frame_id), lambda: self.sym.frame_position(self.theta, frame_id, self.placements))

    def frame_rotation(self, frame_id: int) -> ca.SX:
        """World orientation of a frame (3, 3)."""
        return self._hold(("R", frame_id), lambda: self.sym.frame_rotation(self.theta, frame_id, self.placements))

    def _jacobian_expression(self, frame_id: int) -> ca.SX:
        self.frame_jacobian(frame_id)
        return self._real[("J", frame_id)]

    def frame_jacobian(self, frame_id: int) -> ca.SX:
        """World-aligned frame Jacobian (6, nv): linear rows, then angular."""
        return self._hold(("J", frame_id), lambda: self.sym.frame_jacobian(self.theta, frame_id, self.placements))

    def frame_bias_acceleration(self, frame_id: int) -> ca.SX:
        """``Jdot qd`` of the frame (6,), one directional derivative of ``J qd``."""

        def make() -> ca.SX:
            jac = self._jacobian_expression(frame_id)
            return self.time_derivative(jac @ self.qd)

        return self._hold(("a", frame_id), make)

    def time_derivative(self, expression: ca.SX) -> ca.SX:
        """``d expression / dt`` at ``qdd = 0`` for an expression of the state (a velocity
        ``J qd`` gives ``Jdot qd``): one directional derivative along :attr:`rate`."""
        return ca.jtimes(expression, self.theta, self.rate)

    def frame_local_jacobian(self, frame_id: int) -> ca.SX:
        """The frame's Jacobian in its own frame (6, nv), linear rows first (Pinocchio's
        ``LOCAL``): the world-aligned one turned by ``R^T``."""

        def make() -> ca.SX:
            self.frame_rotation(frame_id)
            turn = self._real[("R", frame_id)].T
            jac = self._jacobian_expression(frame_id)
            return ca.vertcat(turn @ jac[:3, :], turn @ jac[3:, :])

        return self._hold(("J local", frame_id), make)

    def frame_local_drift(self, frame_id: int, classical: bool) -> ca.SX:
        """The frame's acceleration at ``qdd = 0`` in its own frame (6,): the spatial one
        (``d/dt`` of the local twist, Pinocchio's ``getFrameAcceleration(LOCAL)``), or with
        ``classical`` the origin's classical acceleration ``R^T p''`` in the linear rows (its
        ``getFrameClassicalAcceleration``)."""

        def make() -> ca.SX:
            self.frame_local_jacobian(frame_id)
            spatial = self.time_derivative(self._real[("J local", frame_id)] @ self.qd)
            if not classical:
                return spatial
            twist = self._real[("J local", frame_id)] @ self.qd
            return ca.vertcat(spatial[:3] + ca.cross(twist[3:], twist[:3]), spatial[3:])

        return self._hold(("a local", frame_id, classical), make)

    # -- the whole body ------------------------------------------------------------------
    def com_position(self) -> ca.SX:
        """World position of the centre of mass (3,) [m]."""
        return self._hold("com", lambda: self.sym.com_position(self.placements))

    def com_jacobian(self) -> ca.SX:
        """Jacobian of the centre of mass (3, nv): ``A_g``'s linear rows over the mass."""
        return self._hold("Jcom", lambda: self._centroidal_expression()[:3, :] / self.sym.mass)

    def com_bias_acceleration(self) -> ca.SX:
        """``Jdot_com qd`` (3,): the momentum rate's linear rows over the mass."""
        return self._hold("acom", lambda: self._centroidal_rate()[:3] / self.sym.mass)

    def _centroidal_expression(self) -> ca.SX:
        self.centroidal_map()
        return self._real["Ag"]

    def _centroidal_rate(self) -> ca.SX:
        self.centroidal_bias()
        return self._real["dhg"]

    def centroidal_map(self) -> ca.SX:
        """The centroidal momentum matrix ``A_g`` (6, nv): linear, then angular momentum about
        the centre of mass. On a floating base, the base's rows of ``M`` moved to the centre of
        mass (:meth:`_at_centre`: they are the whole body's momentum in the base's frame per
        unit of ``qd``, Wensing and Orin 2016), from the step's ``M``; else each body's terms
        summed (:meth:`SymbolicRobot.centroidal_map`)."""

        def make() -> ca.SX:
            if not self.sym.floating:
                return self.sym.centroidal_map(self.placements)
            _ = self.inertia
            return self._at_centre(self._real["M"][:6, :])

        return self._hold("Ag", make)

    def centroidal_bias(self) -> ca.SX:
        """``Adot_g qd`` (6,), the momentum's rate at ``qdd = 0``. On a floating base, the base's
        wrench of the bias ``f`` (the rate of the whole body's momentum in the base's frame,
        with the weight carried) moved to the centre of mass, less the weight: no second pass.
        Else one directional derivative of ``A_g qd``."""

        def make() -> ca.SX:
            if not self.sym.floating:
                return self.time_derivative(self._centroidal_expression() @ self.qd)
            _ = self.bias
            weight = self.sym.mass * ca.DM(self.sym.gravity)  # the gravity force on the body
            return self._at_centre(self._real["f"][:6]) + ca.vertcat(weight, ca.DM.zeros(3))

        return self._hold("dhg", make)

    def _at_centre(self, base: ca.SX) -> ca.SX:
        """Spatial forces (6, k) in the floating base's frame about its origin, to world-aligned
        axes about the centre of mass: ``(R f, R n + (p_base - c) x R f)``."""
        self.com_position()
        rotation, origin = self.placements[1]
        offset = ca.skew(origin - self._real["com"])
        linear = rotation @ base[:3, :]
        return ca.vertcat(linear, rotation @ base[3:, :] + offset @ linear)

    @property
    def joint_angles(self) -> ca.SX:
        """Joint angles (nv,) [rad or m]: :attr:`theta` (on a floating base its joints' entries,
        the base's six standing in as the numeric form's do)."""
        if self.sym.floating:
            return self.theta[[int(i) for i in self.robot.angle_q_index]]
        return self.theta

    def joint_selection(self, index: Sequence[int] | None = None) -> ca.SX:
        """The Jacobian of the joint angles ``index`` (all when ``None``), rows of the identity
        (k, nv), a constant."""
        eye = np.eye(self.robot.nv)
        return ca.SX(ca.DM(eye if index is None else eye[list(index)]))

    def memo(self, key: Hashable, make: Callable[[], T]) -> T:
        """``make()``, built once in this step's expressions (see ``Kinematics.memo``)."""
        if key not in self._memo:
            self._memo[key] = make()
        return cast("T", self._memo[key])

    def joint_placements(self, joint_ids: list[int] | np.ndarray) -> list[tuple[ca.SX, ca.SX]]:
        """World ``(R, p)`` of the given joints (not placeholders: used by margins only)."""
        return [self.placements[int(j)] for j in joint_ids]


def theta_of(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The symbolic state's configuration part of a configuration ``q`` (nq,): the joint angles
    (nv,) on a fixed base, ``q`` itself on a floating one (:class:`SymbolicKinematics`)."""
    if robot.floating:
        return np.array(robot.check_configuration(q), dtype=float)
    return np.asarray(robot.joint_angles(q), dtype=float)


def pinocchio_reference(robot: Robot, theta: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
    """Pinocchio's ``M``, ``f`` and joint positions at joint angles ``theta`` (for tests)."""
    model = robot.model
    data = model.createData()
    q = robot.configuration(theta)
    pin.computeAllTerms(model, data, q, qd)
    m = np.triu(data.M) + np.triu(data.M, 1).T
    return {"M": m, "f": data.nle.copy(), "q": q}
