"""A floating-base robot on rigid contacts: Pinocchio's constrained dynamics, stepped per period.

``M qdd + f = S^T tau + J_c^T lambda`` with each contact held rigidly (``J_c qdd + Jdot_c qd =
-Kd v_c - Kp e_c``: Baumgarte's correction of the drift, :data:`CORRECTOR`), solved by
``pin.constraintDynamics`` (its proximal solver, exact on full-rank contacts), then integrated
semi-implicitly on the configuration's Lie group (``qd+ = qd + h qdd``, ``q+ = q (+) h qd+``:
the base's quaternion stays a unit one). Every step's contact wrenches are kept
(:attr:`ContactSimulator.wrenches`), and every contact's own conditions are checked as enforced
constraints (:meth:`~softprio_qp.contacts.SoleContact.margins`): a wrench the surface cannot
exert means the contact cannot hold, and the step raises :class:`~softprio_qp.errors.Fall`
naming the contact and the condition.

Choices, measured on the Talos standing in ``half_sitting`` under gravity-compensating torques
(``tests/test_contacts.py``): with no correction the soles drift (the constraint holds the
acceleration only); ``Kd = 20 /s``, ``Kp = 100 /s^2`` keep them within a micrometre over 2 s
at a 10 ms step, and ``pin.constraintDynamics`` costs about 25 us of a step.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from ..contacts import Contact, SoleContact
from ..errors import ConfigurationError, Fall, SimulationDiverged
from ..robots import Robot
from ..symbolic_linalg import cholesky_solve
from ..tasks.rotations import log3
from .base import Simulator, check_speed

#: Baumgarte's correction of the contacts' drift ``(Kp [1/s^2], Kd [1/s])``.
CORRECTOR = (100.0, 20.0)


def log6(rotation: ca.SX, translation: ca.SX) -> ca.SX:
    """``log6`` of a placement ``(R, p)`` in CasADi, like ``pin.log6``: ``(V(w)^-1 p, w)`` with
    ``w = log3(R)`` (:func:`~softprio_qp.tasks.rotations.log3`) and
    ``V^-1 = I - [w]/2 + beta [w]^2``, ``beta`` in closed form, its series below 1e-8 rad^2."""
    omega = log3(rotation)
    angle2 = ca.dot(omega, omega)
    small = angle2 < 1e-8
    angle = ca.sqrt(ca.if_else(small, 1.0, angle2))
    closed = (1.0 - angle * ca.sin(angle) / (2.0 * (1.0 - ca.cos(angle)))) / ca.if_else(small, 1.0, angle2)
    beta = ca.if_else(small, 1.0 / 12 + angle2 / 720, closed)
    skew = ca.skew(omega)
    return ca.vertcat(translation - 0.5 * (skew @ translation) + beta * (skew @ (skew @ translation)), omega)


class ContactSimulator(Simulator):
    """A floating-base (or fixed-base) robot held by rigid contacts, integrated by semi-implicit
    Euler on its configuration's Lie group.

    Args:
        robot: The robot.
        dt: Control period [s].
        contacts: The contacts held from the start (their placements at :meth:`reset` are where
            they hold), each resolved on ``robot`` (a sole's size from its geometry).
        substeps: Integration steps per control period (torques held).
        damping: Joint viscous friction, scalar or (nv,) [N.m.s/rad] (explicit: ``tau - D qd``);
            none acts on a floating base's six coordinates.
        max_speed: A speed above this counts as divergence [rad/s or m/s].
        corrector: Baumgarte gains ``(Kp, Kd)`` of the contacts' drift correction.

    Raises:
        ConfigurationError: On a bad period, substeps or friction, on a plant (a plant's other
            bodies are not modelled with contacts), or on a contact whose frame is not in the
            model (listing its frames).
    """

    def __init__(
        self,
        robot: Robot,
        dt: float,
        contacts: Sequence[Contact],
        substeps: int = 1,
        damping: float | Sequence[float] | np.ndarray = 0.0,
        max_speed: float = 50.0,
        corrector: tuple[float, float] = CORRECTOR,
        plant: Any = None,
    ) -> None:
        if plant is not None:
            raise ConfigurationError("a plant cannot be simulated with contacts yet: give plant=None")
        super().__init__(robot, dt, substeps, damping, max_speed)
        self.damping = np.where(robot.actuated, self.damping, 0.0)
        self.contacts = tuple(c.resolved(robot) for c in contacts)
        if not self.contacts:
            raise ConfigurationError("a contact simulator needs at least one contact (use PinocchioSimulator)")
        self.model = robot.model
        self.data = self.model.createData()
        self.corrector = (float(corrector[0]), float(corrector[1]))
        self.actuated = robot.actuated
        sizes = [c.size for c in self.contacts]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.q = pin.neutral(self.model)
        self.qd = np.zeros(robot.nv)
        #: The contact wrenches of the last step, one row per contact's entries, concatenated.
        self.wrench = np.zeros(int(self.offsets[-1]))
        #: Every step's contact wrenches since :meth:`reset` (steps, sum of the contacts' sizes).
        self.wrenches: list[np.ndarray] = []
        #: The last step's torque as applied ``S^T tau`` (nv,) and acceleration ``qdd`` (nv,).
        self.last_torque = np.zeros(robot.nv)
        self.last_acceleration = np.zeros(robot.nv)
        self._models: Any = None
        self._datas: Any = None

    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Set the state and hold every contact where it is in it; returns copies of ``(q, qd)``."""
        self.q = self.robot.check_configuration(q0, "q0").copy()
        self.qd = np.array(qd0, dtype=float)
        self._models, self._datas = self._constraints(self.q)
        self.wrenches = []
        return self.q, self.qd

    def _constraints(self, q: np.ndarray) -> tuple[Any, Any]:
        """Pinocchio's rigid constraints of the contacts, each holding its frame's placement at ``q``."""
        model, data = self.model, self.data
        pin.framesForwardKinematics(model, data, q)
        models = pin.StdVec_RigidConstraintModel()
        for contact in self.contacts:
            fid = self.robot.frame_id(contact.frame)
            frame = model.frames[fid]
            kind = pin.ContactType.CONTACT_6D if isinstance(contact, SoleContact) else pin.ContactType.CONTACT_3D
            constraint = pin.RigidConstraintModel(
                kind, model, frame.parentJoint, frame.placement, 0, data.oMf[fid], pin.ReferenceFrame.LOCAL
            )
            constraint.name = contact.name
            constraint.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(*self.corrector))
            models.append(constraint)
        datas = pin.StdVec_RigidConstraintData()
        for constraint in models:
            datas.append(constraint.createData())
        pin.initConstraintDynamics(model, data, models, datas)
        return models, datas

    def step(self, u: np.ndarray, kin: Any = None, step: int = -1) -> tuple[np.ndarray, np.ndarray]:
        """Advance one control period under torques ``u`` (nv,) [N.m]: only the actuated
        joints' entries act (``S^T S u``).

        Raises:
            Fall: When a contact's wrench breaks one of its conditions (naming both).
            SimulationDiverged: On a non-finite state or a speed above ``max_speed``.
        """
        if self._models is None:
            raise ConfigurationError("reset the contact simulator before stepping it")
        h = self.dt / self.substeps
        q, qd = self.q, self.qd
        applied = np.where(self.actuated, np.asarray(u, dtype=float), 0.0)
        for _ in range(self.substeps):
            tau = applied - self.damping * qd
            qdd = pin.constraintDynamics(self.model, self.data, q, qd, tau, self._models, self._datas)
            self.wrench = np.concatenate([d.contact_force.vector[: c.size] for d, c in zip(self._datas, self.contacts)])
            if not np.all(np.isfinite(qdd)):
                raise SimulationDiverged("state became non-finite", step)
            self.check_contacts(self.wrench, step)
            self.last_torque, self.last_acceleration = tau, qdd
            qd = qd + h * qdd
            q = pin.integrate(self.model, q, h * qd)
        check_speed(qd, self.max_speed, step)
        self.wrenches.append(self.wrench.copy())
        self.q, self.qd = q, qd
        return q, qd

    # -- the symbolic form -----------------------------------------------------------------------
    def parameters(self) -> np.ndarray:
        """What the symbolic step reads as parameters: the friction (nv,), ``max_speed``, then
        where each contact holds (its frame's world rotation, column by column, and position:
        12 numbers), set at :meth:`reset`."""
        if self._models is None:
            raise ConfigurationError("reset the contact simulator before reading its parameters")
        holds = [np.r_[c.joint2_placement.rotation.T.ravel(), c.joint2_placement.translation] for c in self._models]
        return np.concatenate([self.damping, [self.max_speed], *holds])

    def symbolic_step(self, skin: Any, u: ca.SX, params: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """The same step on a :class:`~softprio_qp.symbolic.SymbolicKinematics` state, from the
        control step's one pass (``M``, ``f``, the contacts' Jacobians and drifts):
        ``(theta+, qd+, diverged, margins)``. The contact forces solve
        ``J_c M^-1 J_c^T f = a* - Jdot_c qd - J_c M^-1 (tau - h)`` with Baumgarte's
        ``a* = -Kd v_c - Kp log6(M_ref^-1 M_c)`` (the error Pinocchio's constrained dynamics
        corrects, in the contact's frame); ``margins`` are every contact's conditions as the
        rows ``d - C f`` (:meth:`~softprio_qp.contacts.SoleContact.rows`): the step falls where
        one is negative. One substep, 6-D contacts."""
        if self.substeps != 1 or not all(isinstance(c, SoleContact) for c in self.contacts):
            raise ConfigurationError("the compiled contact step takes one substep and sole (6-D) contacts")
        nv, h = self.robot.nv, self.dt
        damping, max_speed = params[:nv], params[nv]
        qd = skin.qd
        tau = u * ca.DM(self.actuated.astype(float)) - damping * qd
        jacobians, desired = [], []
        kp, kd = self.corrector
        for k, contact in enumerate(self.contacts):
            fid = self.robot.frame_id(contact.frame)
            hold = params[nv + 1 + 12 * k : nv + 13 + 12 * k]
            turn = ca.reshape(hold[:9], 3, 3).T @ skin.frame_rotation(fid)  # M_ref^-1 M_c
            shift = ca.reshape(hold[:9], 3, 3).T @ (skin.frame_position(fid) - hold[9:])
            jacobian = skin.frame_local_jacobian(fid)
            jacobians.append(jacobian)
            error = log6(turn, shift)
            desired.append(-kd * (jacobian @ qd) - kp * error - skin.frame_local_drift(fid, False))
        jacobian = ca.vertcat(*jacobians)
        mapped, free = skin.solve_inertia(jacobian.T), skin.solve_inertia(tau - skin.bias)
        force = cholesky_solve(jacobian @ mapped, ca.vertcat(*desired) - jacobian @ free)
        qd_next = qd + h * (free + mapped @ force)
        theta_next = skin.sym.integrate(skin.theta, h * qd_next)
        diverged = ca.logic_not(ca.mmax(ca.fabs(qd_next)) <= max_speed)
        rows = [(c.rows(), force[self.offsets[k] : self.offsets[k + 1]]) for k, c in enumerate(self.contacts)]
        margins = ca.vertcat(*[ca.DM(d) - ca.DM(C) @ f for (C, d), f in rows])
        return theta_next, qd_next, diverged, margins

    def check_contacts(self, wrench: np.ndarray, step: int = -1) -> None:
        """Raise :class:`Fall` at the first contact whose share of ``wrench`` breaks a condition."""
        for k, contact in enumerate(self.contacts):
            margins = contact.margins(wrench[self.offsets[k] : self.offsets[k + 1]])
            for condition, margin in margins.items():
                if not margin >= 0.0:
                    raise Fall(contact.name, condition, f"margin {margin:.3g}", step)
