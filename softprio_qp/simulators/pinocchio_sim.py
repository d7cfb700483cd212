"""Semi-implicit Euler integration of ``M qdd + f = u``: numeric (Pinocchio) and symbolic forms."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from ..errors import SimulationDiverged
from ..kinematics import Kinematics
from ..symbolic_linalg import cholesky_solve
from .base import Simulator, check_speed


class PinocchioSimulator(Simulator):
    """Rigid-body simulation by semi-implicit (symplectic) Euler, with joint viscous friction.

    ``M qdd = u - f - D qd`` is integrated as ``(M + h D) qd+ = M qd + h (u - f)`` (friction
    implicit, so it is stable for any ``D`` and step ``h``), then ``q+ = q (+) h qd+``. With one
    substep the step reuses ``M`` and ``f`` of the control step's :class:`Kinematics` (and its
    Cholesky factor when ``D = 0``), so a control step costs one dynamics pass; further substeps
    recompute ``M`` and ``f``. With a :class:`~softprio_qp.plant.Plant` of other bodies or drives,
    every substep computes ``M`` and ``f`` of the plant's model (the control step's are the
    controller's model's); its delay and noise act on the torques first.

    Takes the arguments of :class:`~softprio_qp.simulators.base.Simulator`.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        robot = self.robot
        self.model = self.plant_model
        self.data = self.model.createData()
        self._reuse = self.model is robot.model  # the control step's M and f are the plant's
        self._has_damping = bool(np.any(self.damping > 0.0))
        self._h_damping_matrix = np.diag(self.dt / self.substeps * self.damping)  # h D
        self._damped = np.zeros((robot.nv, robot.nv))
        self.q = pin.neutral(self.model)
        self.qd = np.zeros(robot.nv)
        self._actuated = robot.actuated if robot.floating else None  # no torque acts on a free base

    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Set the state; returns copies of ``(q, qd)``."""
        self.q = np.array(q0, dtype=float)
        self.qd = np.array(qd0, dtype=float)
        self.start_channel(self.q, self.qd)
        return self.q, self.qd

    def step(self, u: np.ndarray, kin: Kinematics | None = None, step: int = -1) -> tuple[np.ndarray, np.ndarray]:
        """Advance one control period under torques ``u`` (nv,) [N.m].

        Args:
            u: Joint torques held over the period (on a floating base, the base's six entries
                do not act).
            kin: Kinematics of the current state, to reuse its factorised ``M`` and ``f``.
            step: Control step index, reported on divergence.

        Raises:
            SimulationDiverged: On a non-finite state or a joint speed above ``max_speed``.
        """
        u = self.applied(u)
        if self._actuated is not None:
            u = np.where(self._actuated, u, 0.0)
        h = self.dt / self.substeps
        q, qd = self.q, self.qd
        kin = kin if self._reuse else None
        for sub in range(self.substeps):
            if sub == 0 and kin is not None:
                inertia_upper, bias = kin.inertia_upper, kin.bias
                if not self._has_damping:
                    qd = qd + h * kin.solve_inertia(u - bias)
            else:
                inertia_upper = pin.crba(self.model, self.data, q)  # upper triangle
                bias = pin.nonLinearEffects(self.model, self.data, q, qd)
            if self._has_damping or sub > 0 or kin is None:
                # (M + h D) qd+ = M qd + h (u - f): implicit viscous friction
                damped = np.add(inertia_upper, self._h_damping_matrix, out=self._damped)
                chol, info = lapack.dpotrf(damped, lower=0, overwrite_a=1)
                if info != 0:
                    raise SimulationDiverged("inertia matrix is not positive definite", step)
                qd = qd + h * lapack.dpotrs(chol, u - bias - self.damping * qd, lower=0)[0]
            q = pin.integrate(self.model, q, h * qd)
        check_speed(qd, self.max_speed, step)
        self.q, self.qd = q, qd
        return q, qd

    def parameters(self) -> np.ndarray:
        """What the symbolic step reads as parameters: the friction (nv,), ``max_speed`` and, with
        a plant, its mass scales, its drives' armature (nv,) and its delay [steps]."""
        values: list[np.ndarray | list[float]] = [self.damping, [self.max_speed]]
        if self.plant is not None:
            values += [self.plant.mass_scale, self.plant_model.armature, [self.plant.delay]]
        return np.concatenate(values)

    def symbolic_delay(self, params: ca.SX) -> ca.SX:
        """The plant's delay [steps] among the symbolic step's ``params``."""
        return params[params.shape[0] - 1]

    def symbolic_step(self, skin: Any, u: ca.SX, params: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """The same step on a :class:`~softprio_qp.symbolic.SymbolicKinematics` state:
        ``(theta+, qd+, diverged)`` with ``diverged`` true when a joint speed exceeds
        ``max_speed`` or is not a number. With a plant, ``M`` and ``f`` are its bodies' (their
        numbers read from ``params``) and ``u`` is the applied torque (the channel's output)."""
        nv = self.robot.nv
        damping, max_speed = params[:nv], params[nv]
        h = self.dt / self.substeps
        theta, qd = skin.theta, skin.qd
        sym = skin.sym
        if self.plant is None:
            mass, bias = skin.inertia, skin.bias
        else:
            n_bodies = self.plant.mass_scale.size
            scales, armature = params[nv + 1 : nv + 1 + n_bodies], params[nv + 1 + n_bodies : 2 * nv + 1 + n_bodies]
            sym = sym.scaled(scales, armature)
            mass, bias = sym.inertia(theta), sym.bias(theta, qd)
        for sub in range(self.substeps):
            if sub > 0:
                mass, bias = sym.inertia(theta), sym.bias(theta, qd)
            # (M + h D) qd+ = M qd + h (u - f): implicit viscous friction
            qd = qd + h * cholesky_solve(mass + h * ca.diag(damping), u - bias - damping * qd)
            theta = theta + h * qd
        return theta, qd, ca.logic_not(ca.mmax(ca.fabs(qd)) <= max_speed)
