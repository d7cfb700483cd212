"""Compact CasADi rigid-body kinematics and dynamics built from a Pinocchio model.

The pip ``pin`` wheel has no ``pinocchio.casadi``, so this module rebuilds what a control step
needs from the model's own parameters (joint placements, joint axes, body inertias, armature,
gravity): world placements of the joints and frames, the recursive Newton-Euler algorithm
(Featherstone 2008, ch. 5) for ``f = C(q, qd) qd + g(q)``, the joint-space inertia
``M = d RNEA(q, 0, qdd) / d qdd`` (exact: RNEA is linear in ``qdd``), and frame Jacobians and
``Jdot qd`` by automatic differentiation of the frame positions.

The state is the vector of joint *angles* ``theta`` (nv,): for a continuous joint, which
Pinocchio stores as ``(cos, sin)``, ``theta`` is its angle, and ``pin.integrate`` of such a joint
is the angle sum. Tests hold every quantity to Pinocchio's to 1e-10.

:class:`SymbolicKinematics` is the symbolic twin of :class:`~softprio_qp.kinematics.Kinematics`:
the same names (``inertia``, ``bias``, ``frame_position``, ``frame_jacobian``,
``frame_bias_acceleration``, ``solve_inertia``, ...), so a task's or a controller's symbolic form
reads like its numeric one. Each quantity is a *placeholder* symbol whose expression is kept
aside: the compiled engine substitutes them back, or, when a step holds a QP, computes them
once before the QP and passes them on to what follows it (so nothing is computed twice).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import TypeVar, cast

import casadi as ca
import numpy as np
import pinocchio as pin

from .errors import ConfigurationError
from .robots import Robot

T = TypeVar("T")

#: Pinocchio joint models this module supports, with their axis in the joint frame.
_AXES = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
    "JointModelRUBX": (1.0, 0.0, 0.0),
    "JointModelRUBY": (0.0, 1.0, 0.0),
    "JointModelRUBZ": (0.0, 0.0, 1.0),
}


def _rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rotation matrix about a unit ``axis`` by ``angle`` (Rodrigues), with exact zeros kept."""
    c, s = ca.cos(angle), ca.sin(angle)
    x, y, z = (float(a) for a in axis)
    if (x, y, z) == (1.0, 0.0, 0.0):
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if (x, y, z) == (0.0, 1.0, 0.0):
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    if (x, y, z) == (0.0, 0.0, 1.0):
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return ca.DM(np.eye(3)) + s * ca.DM(k) + (1 - c) * ca.DM(k @ k)


def _dm_if_constant(matrix: np.ndarray) -> ca.DM:
    m = np.asarray(matrix, dtype=float).copy()
    m[np.abs(m) < 1e-15] = 0.0  # exact zeros let CasADi drop terms
    return ca.DM(m)


@dataclass(frozen=True)
class _Joint:
    parent: int
    axis: np.ndarray
    rotation: ca.DM  # jointPlacement rotation (parent frame)
    translation: ca.DM  # jointPlacement translation [m]
    mass: float | ca.SX
    com: ca.DM
    inertia: ca.DM | ca.SX  # rotational inertia about the COM, body frame [kg m^2]


class SymbolicRobot:
    """CasADi expressions of a robot's kinematics and dynamics in its joint angles.

    Args:
        robot: The robot; every moving joint must be a 1-DOF revolute joint (about a frame axis
            or any fixed axis; revolute or continuous), which covers the packaged robots.

    Raises:
        ConfigurationError: Naming a joint of an unsupported type.
    """

    def __init__(self, robot: Robot) -> None:
        model = robot.model
        self.robot = robot
        self.model = model
        self.nv = model.nv
        joints: list[_Joint] = []
        for j in range(1, model.njoints):
            kind = model.joints[j].shortname()
            if kind in _AXES:
                axis = np.array(_AXES[kind])
            elif kind == "JointModelRevoluteUnaligned":  # any axis, e.g. a URDF's (0, -1, 0)
                axis = np.asarray(model.joints[j].extract().axis, dtype=float).copy()
                axis[np.abs(axis) < 1e-12] = 0.0  # exact zeros let CasADi drop terms
                axis /= np.linalg.norm(axis)
            else:
                raise ConfigurationError(
                    f"the casadi backend supports revolute joints ({', '.join(sorted(_AXES))}, "
                    f"JointModelRevoluteUnaligned); joint {model.names[j]!r} is {kind}"
                )
            if model.joints[j].idx_v != j - 1:
                raise ConfigurationError("the casadi backend needs joints in velocity order")
            placement = model.jointPlacements[j]
            inertia = model.inertias[j]
            joints.append(
                _Joint(
                    parent=int(model.parents[j]),
                    axis=axis,
                    rotation=_dm_if_constant(placement.rotation),
                    translation=_dm_if_constant(placement.translation),
                    mass=float(inertia.mass),
                    com=_dm_if_constant(inertia.lever),
                    inertia=_dm_if_constant(inertia.inertia),
                )
            )
        self._joints = joints
        self.gravity = np.asarray(model.gravity.linear, dtype=float).copy()
        self.armature: np.ndarray | ca.SX = np.asarray(model.armature, dtype=float).copy()

    def scaled(self, mass_scale: ca.SX, armature: ca.SX) -> SymbolicRobot:
        """The same robot with each moving body's mass and inertia times ``mass_scale[j]`` and the
        drives' armature ``armature`` (nv,): a :class:`~softprio_qp.plant.Plant`'s bodies, whose
        numbers are then inputs of the expressions."""
        other = copy.copy(self)
        other._joints = [
            dataclasses.replace(joint, mass=joint.mass * mass_scale[i], inertia=joint.inertia * mass_scale[i])
            for i, joint in enumerate(self._joints)
        ]
        other.armature = armature
        return other

    # -- kinematics ----------------------------------------------------------------------
    def joint_placements(self, theta: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
        """World ``(R, p)`` of every joint 1..nv (index 0 is the universe)."""
        placements: list[tuple[ca.SX, ca.SX]] = [(ca.SX.eye(3), ca.SX.zeros(3))]
        for i, joint in enumerate(self._joints):
            r_parent, p_parent = placements[joint.parent]
            r_fixed = r_parent @ joint.rotation
            p = p_parent + r_parent @ joint.translation
            placements.append((r_fixed @ _rotation(joint.axis, theta[i]), p))
        return placements

    def frame_position(self, theta: ca.SX, frame_id: int, placements: list[tuple[ca.SX, ca.SX]] | None = None) -> ca.SX:
        """World position of a frame's origin, shape (3,) [m]."""
        frame = self.model.frames[frame_id]
        placements = self.joint_placements(theta) if placements is None else placements
        r, p = placements[int(frame.parentJoint)]
        return p + r @ _dm_if_constant(frame.placement.translation)

    def frame_rotation(self, theta: ca.SX, frame_id: int, placements: list[tuple[ca.SX, ca.SX]] | None = None) -> ca.SX:
        """World orientation of a frame, shape (3, 3)."""
        frame = self.model.frames[frame_id]
        placements = self.joint_placements(theta) if placements is None else placements
        r, _ = placements[int(frame.parentJoint)]
        return r @ _dm_if_constant(frame.placement.rotation)

    def frame_jacobian(self, theta: ca.SX, frame_id: int, placements: list[tuple[ca.SX, ca.SX]] | None = None) -> ca.SX:
        """The frame's world-aligned Jacobian at its origin, shape (6, nv): rows 0-2 linear, 3-5
        angular. For every joint ``j`` supporting the frame, column ``j`` is
        ``(z_j x (p - o_j), z_j)``; other columns are 0."""
        placements = self.joint_placements(theta) if placements is None else placements
        position = self.frame_position(theta, frame_id, placements)
        support = set()
        j = int(self.model.frames[frame_id].parentJoint)
        while j > 0:
            support.add(j)
            j = int(self.model.parents[j])
        columns = []
        for i, joint in enumerate(self._joints):
            if i + 1 in support:
                r, origin = placements[i + 1]
                axis = r @ ca.DM(joint.axis)
                columns.append(ca.vertcat(ca.cross(axis, position - origin), axis))
            else:
                columns.append(ca.SX.zeros(6))
        return ca.horzcat(*columns)

    # -- dynamics ------------------------------------------------------------------------
    def rnea(self, theta: ca.SX, qd: ca.SX, qdd: ca.SX, gravity: bool = True) -> ca.SX:
        """Inverse dynamics ``M qdd + f`` (with gravity) or ``M qdd + C qd`` (without) [N.m]."""
        n = self.nv
        v: list[tuple[ca.SX, ca.SX]] = [(ca.SX.zeros(3), ca.SX.zeros(3))]  # (linear, angular) per body
        g = -self.gravity if gravity else np.zeros(3)
        a: list[tuple[ca.SX, ca.SX]] = [(ca.SX(ca.DM(g)), ca.SX.zeros(3))]
        forces: list[tuple[ca.SX, ca.SX]] = [(ca.SX.zeros(3), ca.SX.zeros(3))]
        transforms: list[tuple[ca.SX, ca.SX | ca.DM]] = [(ca.SX.eye(3), ca.SX.zeros(3))]
        for i, joint in enumerate(self._joints):
            # child -> parent placement: R = R_placement R_axis(theta), p = placement translation
            rot = joint.rotation @ _rotation(joint.axis, theta[i])
            p = joint.translation
            transforms.append((rot, p))
            axis = ca.DM(joint.axis)
            vl_p, vw_p = v[joint.parent]
            al_p, aw_p = a[joint.parent]
            # motion to the child frame: w' = R^T w, v' = R^T (v + w x p)
            vw = rot.T @ vw_p + axis * qd[i]
            vl = rot.T @ (vl_p + ca.cross(vw_p, p))
            aw_t = rot.T @ aw_p
            al_t = rot.T @ (al_p + ca.cross(aw_p, p))
            # a = X a_parent + S qdd + v x S qd (spatial motion cross product)
            s_qd = axis * qd[i]
            aw = aw_t + axis * qdd[i] + ca.cross(vw, s_qd)
            al = al_t + ca.cross(vl, s_qd)
            v.append((vl, vw))
            a.append((al, aw))
            # f = I a + v x* I v
            m, c, inertia = joint.mass, joint.com, joint.inertia
            h_lin = m * (vl + ca.cross(vw, c))
            h_ang = inertia @ vw + ca.cross(c, h_lin)
            f_lin = m * (al + ca.cross(aw, c))
            f_ang = inertia @ aw + ca.cross(c, f_lin)
            f_lin = f_lin + ca.cross(vw, h_lin)
            f_ang = f_ang + ca.cross(vw, h_ang) + ca.cross(vl, h_lin)
            forces.append((f_lin, f_ang))
        tau = [ca.SX(0)] * n
        forces = list(forces)
        for i in range(n - 1, -1, -1):
            joint = self._joints[i]
            f_lin, f_ang = forces[i + 1]
            tau[i] = ca.dot(ca.DM(joint.axis), f_ang)
            if joint.parent > 0:
                to_parent, offset = transforms[i + 1]
                fl = to_parent @ f_lin
                fa = to_parent @ f_ang + ca.cross(offset, fl)
                pl, pa = forces[joint.parent]
                forces[joint.parent] = (pl + fl, pa + fa)
        out = ca.vertcat(*tau)
        if isinstance(self.armature, ca.SX):
            out = out + self.armature * qdd
        elif np.any(self.armature != 0.0):
            out = out + ca.DM(self.armature) * qdd
        return out

    def inertia(self, theta: ca.SX) -> ca.SX:
        """Joint-space inertia ``M(theta)``, shape (nv, nv), as the exact derivative of RNEA."""
        qdd = ca.SX.sym("qdd", self.nv)
        tau = self.rnea(theta, ca.SX.zeros(self.nv), qdd, gravity=False)
        m = ca.jacobian(tau, qdd)
        return ca.substitute(m, qdd, ca.SX.zeros(self.nv))

    def bias(self, theta: ca.SX, qd: ca.SX) -> ca.SX:
        """``f = C(q, qd) qd + g(q)`` [N.m]."""
        return self.rnea(theta, qd, ca.SX.zeros(self.nv), gravity=True)


def cholesky_lower(matrix: ca.SX) -> ca.SX:
    """Lower Cholesky factor ``L`` of a symmetric positive definite ``matrix = L L^T``, unrolled."""
    n = matrix.shape[0]
    low = [[ca.SX(0)] * n for _ in range(n)]
    for j in range(n):
        s = matrix[j, j]
        for k in range(j):
            s = s - low[j][k] * low[j][k]
        d = ca.sqrt(s)
        low[j][j] = d
        for i in range(j + 1, n):
            s = matrix[i, j]
            for k in range(j):
                s = s - low[i][k] * low[j][k]
            low[i][j] = s / d
    return ca.vertcat(*[ca.horzcat(*row) for row in low])


def symmetric_product(left: ca.SX, right: ca.SX) -> ca.SX:
    """``left @ right`` when the product is known to be symmetric (``P X P^T``, ``U C U^T``,
    ``M M``): its upper triangle computed once and mirrored, about half the arithmetic."""
    n = left.shape[0]
    product = ca.SX.zeros(n, n)
    for a in range(n):
        row = left[a, :]
        for b in range(a, n):
            entry = ca.dot(row.T, right[:, b])
            product[a, b] = entry
            if b != a:
                product[b, a] = entry
    return product


def solve_lower(low: ca.SX, rhs: ca.SX, transpose: bool = False) -> ca.SX:
    """``L^-1 rhs`` (or ``L^-T rhs``) for a lower triangular ``L``, by substitution."""
    n = low.shape[0]
    columns = []
    for c in range(rhs.shape[1]):
        x = [ca.SX(0)] * n
        order = range(n - 1, -1, -1) if transpose else range(n)
        for i in order:
            s = rhs[i, c]
            others = range(i + 1, n) if transpose else range(i)
            for k in others:
                s = s - (low[k, i] if transpose else low[i, k]) * x[k]
            x[i] = s / low[i, i]
        columns.append(ca.vertcat(*x))
    return ca.horzcat(*columns)


def solve_factored(low: ca.SX, rhs: ca.SX) -> ca.SX:
    """``(L L^T)^-1 rhs`` from the lower Cholesky factor ``L``: two substitutions."""
    return solve_lower(low, solve_lower(low, rhs), transpose=True)


def cholesky_solve(matrix: ca.SX, rhs: ca.SX) -> ca.SX:
    """``matrix^-1 rhs`` for a symmetric positive definite ``matrix`` by an unrolled Cholesky."""
    return solve_factored(cholesky_lower(matrix), rhs)


def smallest_eigenvalue(matrix: ca.SX, sweeps: int | None = None) -> ca.SX:
    """Smallest eigenvalue of a symmetric ``matrix`` by cyclic Jacobi rotations, unrolled.

    Each rotation zeroes one off-diagonal entry (Golub & Van Loan, alg. 8.5.2, the smaller
    rotation angle); the off-diagonal mass falls quadratically, so a few sweeps reach machine
    precision on the small matrices of a control step (``sweeps``: 6, 8 beyond 4 x 4, 10 beyond
    8 x 8). The result is the smallest diagonal entry after the sweeps.
    """
    n = matrix.shape[0]
    if sweeps is None:
        sweeps = 6 if n <= 4 else (8 if n <= 8 else 10)
    a = [[matrix[i, j] for j in range(n)] for i in range(n)]
    for _ in range(sweeps):
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = a[p][q]
                zero = ca.fabs(apq) < 1e-300
                tau = (a[q][q] - a[p][p]) / (2 * ca.if_else(zero, 1.0, apq))
                t = ca.if_else(zero, 0.0, ca.sign(tau) / (ca.fabs(tau) + ca.sqrt(1 + tau * tau)))
                t = ca.if_else(tau == 0, ca.if_else(zero, 0.0, 1.0), t)
                c = 1 / ca.sqrt(1 + t * t)
                s = t * c
                for k in range(n):  # columns p, q of A J
                    akp, akq = a[k][p], a[k][q]
                    a[k][p] = c * akp - s * akq
                    a[k][q] = s * akp + c * akq
                for k in range(n):  # rows p, q of J^T (A J)
                    apk, aqk = a[p][k], a[q][k]
                    a[p][k] = c * apk - s * aqk
                    a[q][k] = s * apk + c * aqk
    smallest = a[0][0]
    for i in range(1, n):
        smallest = ca.fmin(smallest, a[i][i])
    return smallest


class SymbolicKinematics:
    """What a control step needs about one symbolic state ``(theta, qd)``, as placeholders.

    The symbolic twin of :class:`~softprio_qp.kinematics.Kinematics` (same method names). Every
    quantity asked for is returned as a fresh symbol; :attr:`placeholders` and
    :attr:`expressions` pair each with its expression in ``theta`` and ``qd``.

    Args:
        sym: The robot's symbolic dynamics.
        theta: Joint angles, (nv,) SX.
        qd: Joint velocities, (nv,) SX.
    """

    def __init__(self, sym: SymbolicRobot, theta: ca.SX, qd: ca.SX) -> None:
        self.sym = sym
        self.robot = sym.robot
        self.theta = theta
        self.qd = qd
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
            return ca.jtimes(jac @ self.qd, self.theta, self.qd)

        return self._hold(("a", frame_id), make)

    @property
    def joint_angles(self) -> ca.SX:
        """Joint angles (nv,) [rad or m]: :attr:`theta`."""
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


def pinocchio_reference(robot: Robot, theta: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
    """Pinocchio's ``M``, ``f`` and joint positions at joint angles ``theta`` (for tests)."""
    model = robot.model
    data = model.createData()
    q = robot.configuration(theta)
    pin.computeAllTerms(model, data, q, qd)
    m = np.triu(data.M) + np.triu(data.M, 1).T
    return {"M": m, "f": data.nle.copy(), "q": q}
