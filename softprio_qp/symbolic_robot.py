"""The robot's rigid-body model in CasADi: placements, Jacobians, RNEA, inertia, centre of mass.

:class:`SymbolicRobot` rebuilds from a Pinocchio model's own parameters (joint placements, joint
axes, body inertias, armature, gravity) what a control step needs, as CasADi expressions of the
state: world placements of the joints and frames, the recursive Newton-Euler algorithm
(Featherstone 2008, ch. 5) for ``f = C(q, qd) qd + g(q)``, the joint-space inertia
``M = d RNEA(q, 0, qdd) / d qdd`` (exact: RNEA is linear in ``qdd``), world-aligned Jacobians of
frames and points, the centre of mass and the centroidal momentum matrix. It takes revolute
joints (about a frame axis or any fixed axis) and, on a floating base, a free-flyer root whose
pose ``(p, quat)`` starts the configuration and whose twist, in its own frame, starts ``qd``
(Pinocchio's conventions). :class:`~softprio_qp.symbolic.SymbolicKinematics` holds one state's
quantities built from it.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import ConfigurationError
from .robots import Robot

__all__ = ["SymbolicRobot", "quaternion_rotation"]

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
    parent: int  # Pinocchio's joint index of the parent (0: the universe)
    axis: np.ndarray
    rotation: ca.DM  # jointPlacement rotation (parent frame)
    translation: ca.DM  # jointPlacement translation [m]
    mass: float | ca.SX
    com: ca.DM
    inertia: ca.DM | ca.SX  # rotational inertia about the COM, body frame [kg m^2]


def quaternion_rotation(quat: ca.SX) -> ca.SX:
    """Rotation matrix of a unit quaternion ``(x, y, z, w)`` (Pinocchio's order in ``q``)."""
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


class SymbolicRobot:
    """CasADi expressions of a robot's kinematics and dynamics in its joint angles.

    Args:
        robot: The robot; every moving joint must be a 1-DOF revolute joint (about a frame axis
            or any fixed axis; revolute or continuous), which covers the packaged robots, after
            a free-flyer root on a floating base (its joints then revolute, not continuous).

    Raises:
        ConfigurationError: Naming a joint of an unsupported type.
    """

    def __init__(self, robot: Robot) -> None:
        model = robot.model
        self.robot = robot
        self.model = model
        self.nv = model.nv
        self.floating = robot.floating
        #: The first moving joint after the root (Pinocchio's index), and where the revolute
        #: joints' angles and rates start in ``theta`` and ``qd``.
        self._first = 2 if self.floating else 1
        self._q0, self._v0 = (7, 6) if self.floating else (0, 0)
        #: Entries of ``theta``: nv angles on a fixed base, nv + 1 on a floating one.
        self.n_config = self.nv + 1 if self.floating else self.nv
        if self.floating and bool(np.any(robot.continuous)):
            raise ConfigurationError(
                "the casadi backend takes a floating base with revolute joints, not continuous ones"
            )
        self._joints = [self._joint(j) for j in range(self._first, model.njoints)]
        self._root = self._body(1, ca.DM.zeros(3)) if self.floating else None
        self.gravity = np.asarray(model.gravity.linear, dtype=float).copy()
        self.armature: np.ndarray | ca.SX = np.asarray(model.armature, dtype=float).copy()
        #: The whole body's mass [kg].
        self.mass = float(sum(body.mass for _, body in self._bodies()))

    def _joint(self, j: int) -> _Joint:
        model = self.model
        kind = model.joints[j].shortname()
        if kind in _AXES:
            axis = np.array(_AXES[kind])
        elif kind == "JointModelRevoluteUnaligned":  # any axis, e.g. a URDF's (0, -1, 0)
            axis = np.asarray(model.joints[j].extract().axis, dtype=float).copy()
            axis[np.abs(axis) < 1e-12] = 0.0  # exact zeros let CasADi drop terms
            axis /= np.linalg.norm(axis)
        else:
            allowed = ", ".join(sorted(_AXES)) + ", JointModelRevoluteUnaligned"
            root = " (and JointModelFreeFlyer as the root)" if j == 1 else ""
            raise ConfigurationError(
                f"the casadi backend supports revolute joints ({allowed}){root}; joint {model.names[j]!r} is {kind}"
            )
        if model.joints[j].idx_v != self._v0 + j - self._first:
            raise ConfigurationError("the casadi backend needs joints in velocity order")
        return self._body(j, ca.DM(axis))

    def _body(self, j: int, axis: ca.DM) -> _Joint:
        placement, inertia = self.model.jointPlacements[j], self.model.inertias[j]
        return _Joint(
            parent=int(self.model.parents[j]),
            axis=np.asarray(axis, dtype=float).ravel(),
            rotation=_dm_if_constant(placement.rotation),
            translation=_dm_if_constant(placement.translation),
            mass=float(inertia.mass),
            com=_dm_if_constant(inertia.lever),
            inertia=_dm_if_constant(inertia.inertia),
        )

    def scaled(self, mass_scale: ca.SX, armature: ca.SX) -> SymbolicRobot:
        """The same robot with each moving body's mass and inertia times ``mass_scale[j]`` and the
        drives' armature ``armature`` (nv,): a :class:`~softprio_qp.plant.Plant`'s bodies, whose
        numbers are then inputs of the expressions."""
        if self.floating:
            raise ConfigurationError("a plant's scaled bodies have no compiled form on a floating base yet")
        other = copy.copy(self)
        other._joints = [
            dataclasses.replace(joint, mass=joint.mass * mass_scale[i], inertia=joint.inertia * mass_scale[i])
            for i, joint in enumerate(self._joints)
        ]
        other.armature = armature
        return other

    # -- the configuration -----------------------------------------------------------------
    def configuration_rate(self, theta: ca.SX, qd: ca.SX) -> ca.SX:
        """``d theta / dt`` of the state ``(theta, qd)``: ``qd`` on a fixed base; on a floating
        one the base's position moves by ``R v`` and its quaternion by ``q (x) (w, 0) / 2``
        (``v, w`` the base's twist in its own frame), the joints by their rates."""
        if not self.floating:
            return qd
        quat, w = theta[3:7], qd[3:6]
        rotation = quaternion_rotation(quat)
        vector_rate = 0.5 * (quat[3] * w + ca.cross(quat[:3], w))
        return ca.vertcat(rotation @ qd[:3], vector_rate, -0.5 * ca.dot(quat[:3], w), qd[6:])

    def integrate(self, theta: ca.SX, step: ca.SX) -> ca.SX:
        """``theta (+) step`` for a velocity-space ``step`` (nv,), as ``pin.integrate`` (the
        angles add on a fixed base, continuous joints included). On a floating base the pose
        moves by ``M exp6(step[:6])`` (the twist in the base's frame) and the quaternion is
        renormalised to first order, as Pinocchio's free flyer does."""
        if not self.floating:
            return theta + step
        quat, rho, omega = theta[3:7], step[:3], step[3:6]
        angle2 = ca.dot(omega, omega)
        # exp's coefficients as series below 1e-4 rad^2 (exact to 1e-16 there), else in closed form
        angle = ca.sqrt(angle2)
        small = angle2 < 1e-4
        half_sin = ca.if_else(small, 0.5 - angle2 / 48 + angle2**2 / 3840, ca.sin(angle / 2) / angle)
        half_cos = ca.if_else(small, 1 - angle2 / 8 + angle2**2 / 384 - angle2**3 / 46080, ca.cos(angle / 2))
        a = ca.if_else(small, 0.5 - angle2 / 24 + angle2**2 / 720, (1 - ca.cos(angle)) / angle2)
        b = ca.if_else(small, 1.0 / 6 - angle2 / 120 + angle2**2 / 5040, (angle - ca.sin(angle)) / (angle2 * angle))
        skew = ca.skew(omega)
        moved = theta[:3] + quaternion_rotation(quat) @ (rho + a * (skew @ rho) + b * (skew @ (skew @ rho)))
        turn_vector, turn_scalar = half_sin * omega, half_cos  # exp(omega) as a quaternion
        vector = quat[3] * turn_vector + turn_scalar * quat[:3] + ca.cross(quat[:3], turn_vector)
        scalar = quat[3] * turn_scalar - ca.dot(quat[:3], turn_vector)
        product = ca.vertcat(vector, scalar)
        product = product * (3 - ca.dot(product, product)) / 2  # first-order renormalisation
        return ca.vertcat(moved, product, theta[7:] + step[6:])

    def _root_transform(self, theta: ca.SX) -> tuple[ca.SX, ca.SX]:
        """The root's placement in the world (its joint placement times the base pose)."""
        root = self._root
        assert root is not None
        return root.rotation @ quaternion_rotation(theta[3:7]), root.translation + root.rotation @ theta[:3]

    # -- kinematics ----------------------------------------------------------------------
    def joint_placements(self, theta: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
        """World ``(R, p)`` of every joint, by Pinocchio's index (index 0 is the universe)."""
        placements: list[tuple[ca.SX, ca.SX]] = [(ca.SX.eye(3), ca.SX.zeros(3))]
        if self.floating:
            placements.append(self._root_transform(theta))
        for i, joint in enumerate(self._joints):
            r_parent, p_parent = placements[joint.parent]
            r_fixed = r_parent @ joint.rotation
            p = p_parent + r_parent @ joint.translation
            placements.append((r_fixed @ _rotation(joint.axis, theta[self._q0 + i]), p))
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
        angular (:meth:`point_jacobian` at the frame's origin)."""
        placements = self.joint_placements(theta) if placements is None else placements
        position = self.frame_position(theta, frame_id, placements)
        return self.point_jacobian(placements, int(self.model.frames[frame_id].parentJoint), position)

    def point_jacobian(self, placements: list[tuple[ca.SX, ca.SX]], joint_id: int, point: ca.SX) -> ca.SX:
        """World-aligned Jacobian (6, nv) of a world ``point`` moving with joint ``joint_id``'s
        body: for every revolute joint ``j`` supporting it, column ``j`` is
        ``(z_j x (point - o_j), z_j)``; a floating base's six columns are the base's axes
        ``(R e_k, 0)`` and ``(R e_k x (point - o), R e_k)``; other columns are 0."""
        support = set()
        j = joint_id
        while j > 0:
            support.add(j)
            j = int(self.model.parents[j])
        columns = []
        if self.floating:
            rotation, origin = placements[1]
            zero = ca.SX.zeros(3)
            axes = [rotation[:, k] for k in range(3)]
            if 1 in support:
                columns += [ca.vertcat(a, zero) for a in axes]
                columns += [ca.vertcat(ca.cross(a, point - origin), a) for a in axes]
            else:
                columns += [ca.SX.zeros(6)] * 6
        for i, joint in enumerate(self._joints):
            if i + self._first in support:
                r, origin = placements[i + self._first]
                axis = r @ ca.DM(joint.axis)
                columns.append(ca.vertcat(ca.cross(axis, point - origin), axis))
            else:
                columns.append(ca.SX.zeros(6))
        return ca.horzcat(*columns)

    # -- the whole body ------------------------------------------------------------------
    def _bodies(self) -> list[tuple[int, _Joint]]:
        """Every moving body with its joint's index, the root first on a floating base."""
        bodies = [(1, self._root)] if self._root is not None else []
        return [*bodies, *((i + self._first, joint) for i, joint in enumerate(self._joints))]

    def com_position(self, placements: list[tuple[ca.SX, ca.SX]]) -> ca.SX:
        """World position of the whole body's centre of mass (3,) [m]."""
        total: float | ca.SX = 0.0
        weighted = ca.SX.zeros(3)
        for j, body in self._bodies():
            r, p = placements[j]
            weighted = weighted + body.mass * (p + r @ body.com)
            total = total + body.mass
        return weighted / total

    def centroidal_map(self, placements: list[tuple[ca.SX, ca.SX]]) -> ca.SX:
        """The centroidal momentum matrix ``A_g`` (6, nv): the whole body's linear momentum, then
        its angular momentum about the centre of mass, per unit of ``qd``: each body's
        ``m J_c`` and ``R I R^T J_w + m (c - c_g) x J_c`` summed (``J_c`` its centre of mass's
        linear Jacobian, ``J_w`` its angular one)."""
        com = self.com_position(placements)
        linear, angular = ca.SX.zeros(3, self.nv), ca.SX.zeros(3, self.nv)
        for j, body in self._bodies():
            r, p = placements[j]
            centre = p + r @ body.com
            jac = self.point_jacobian(placements, j, centre)
            linear = linear + body.mass * jac[:3, :]
            offset = ca.skew(body.mass * (centre - com))
            angular = angular + (r @ body.inertia @ r.T) @ jac[3:, :] + offset @ jac[:3, :]
        return ca.vertcat(linear, angular)

    # -- dynamics ------------------------------------------------------------------------
    def _transforms(self, theta: ca.SX) -> list[tuple[ca.SX, ca.SX | ca.DM]]:
        """Each body's placement in its parent's frame ``(R, p)``, the root first on a floating
        base (its joint placement times the base pose)."""
        transforms: list[tuple[ca.SX, ca.SX | ca.DM]] = []
        if self.floating:
            transforms.append(self._root_transform(theta))
        for i, joint in enumerate(self._joints):
            transforms.append((joint.rotation @ _rotation(joint.axis, theta[self._q0 + i]), joint.translation))
        return transforms

    def rnea(self, theta: ca.SX, qd: ca.SX, qdd: ca.SX, gravity: bool = True) -> ca.SX:
        """Inverse dynamics ``M qdd + f`` (with gravity) or ``M qdd + C qd`` (without) [N.m]; on a
        floating base the first six entries are the base's wrench in its own frame."""
        g = -self.gravity if gravity else np.zeros(3)
        # per body, by Pinocchio's index: (linear, angular) velocity, acceleration, force
        v: list[tuple[ca.SX, ca.SX]] = [(ca.SX.zeros(3), ca.SX.zeros(3))]
        a: list[tuple[ca.SX, ca.SX]] = [(ca.SX(ca.DM(g)), ca.SX.zeros(3))]
        forces: list[tuple[ca.SX, ca.SX]] = [(ca.SX.zeros(3), ca.SX.zeros(3))]
        transforms = self._transforms(theta)
        for (j, body), (rot, p) in zip(self._bodies(), transforms):
            vl_p, vw_p = v[body.parent]
            al_p, aw_p = a[body.parent]
            # motion to the child frame: w' = R^T w, v' = R^T (v + w x p)
            vw, vl = rot.T @ vw_p, rot.T @ (vl_p + ca.cross(vw_p, p))
            aw, al = rot.T @ aw_p, rot.T @ (al_p + ca.cross(aw_p, p))
            if j == 1 and self.floating:  # S = I: the twist itself (v x v = 0)
                vl, vw = vl + qd[:3], vw + qd[3:6]
                al, aw = al + qdd[:3], aw + qdd[3:6]
            else:  # a = X a_parent + S qdd + v x S qd (spatial motion cross product)
                k = self._v0 + j - self._first
                s_qd = ca.DM(body.axis) * qd[k]
                vw = vw + s_qd
                aw = aw + ca.DM(body.axis) * qdd[k] + ca.cross(vw, s_qd)
                al = al + ca.cross(vl, s_qd)
            v.append((vl, vw))
            a.append((al, aw))
            forces.append(_body_force(body, vl, vw, al, aw))
        tau = self._joint_torques(forces, transforms)
        if isinstance(self.armature, ca.SX):
            tau = tau + self.armature * qdd
        elif np.any(self.armature != 0.0):
            tau = tau + ca.DM(self.armature) * qdd
        return tau

    def _joint_torques(self, forces: list[tuple[ca.SX, ca.SX]], transforms: list[tuple[ca.SX, ca.SX | ca.DM]]) -> ca.SX:
        """The backward pass: each body's force summed into its parent's, projected on its joint."""
        bodies = self._bodies()
        tau = [ca.SX(0)] * self.nv
        forces = list(forces)
        for (j, body), (to_parent, offset) in reversed(list(zip(bodies, transforms))):
            f_lin, f_ang = forces[j]
            if j == 1 and self.floating:
                for k in range(3):
                    tau[k], tau[3 + k] = f_lin[k], f_ang[k]
            else:
                tau[self._v0 + j - self._first] = ca.dot(ca.DM(body.axis), f_ang)
            if body.parent > 0:
                fl = to_parent @ f_lin
                fa = to_parent @ f_ang + ca.cross(offset, fl)
                pl, pa = forces[body.parent]
                forces[body.parent] = (pl + fl, pa + fa)
        return ca.vertcat(*tau)

    def inertia(self, theta: ca.SX) -> ca.SX:
        """Joint-space inertia ``M(theta)``, shape (nv, nv), as the exact derivative of RNEA."""
        qdd = ca.SX.sym("qdd", self.nv)
        tau = self.rnea(theta, ca.SX.zeros(self.nv), qdd, gravity=False)
        m = ca.jacobian(tau, qdd)
        return ca.substitute(m, qdd, ca.SX.zeros(self.nv))

    def bias(self, theta: ca.SX, qd: ca.SX) -> ca.SX:
        """``f = C(q, qd) qd + g(q)`` [N.m]."""
        return self.rnea(theta, qd, ca.SX.zeros(self.nv), gravity=True)


def _body_force(body: _Joint, vl: ca.SX, vw: ca.SX, al: ca.SX, aw: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``f = I a + v x* I v`` of one body in its own frame, ``(linear, angular)``."""
    m, c, inertia = body.mass, body.com, body.inertia
    h_lin = m * (vl + ca.cross(vw, c))
    h_ang = inertia @ vw + ca.cross(c, h_lin)
    f_lin = m * (al + ca.cross(aw, c))
    f_ang = inertia @ aw + ca.cross(c, f_lin)
    return f_lin + ca.cross(vw, h_lin), f_ang + ca.cross(vw, h_ang) + ca.cross(vl, h_lin)
