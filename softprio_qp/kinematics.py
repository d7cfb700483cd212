"""Kinematics: everything a control step needs about one state, from one Pinocchio pass.

``Kinematics.update(q, qd)`` runs ``computeAllTerms`` (forward kinematics, joint Jacobians,
``M`` by CRBA, ``f`` by RNEA at zero acceleration, which also leaves the bias accelerations
``Jdot qd`` in ``data.a``) and ``updateFramePlacements``, then factorises ``M`` by Cholesky.
Tasks, controllers, the simulator and the collision check all read from it; frame
quantities are computed on first request and cached until the next update.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import TypeVar, cast

import numpy as np
import pinocchio as pin
from scipy.linalg import blas, lapack

from .errors import SimulationDiverged
from .robots import Robot

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LOCAL = pin.ReferenceFrame.LOCAL
T = TypeVar("T")


class Kinematics:
    """Per-step dynamics and kinematics of a :class:`Robot`, computed once and shared.

    Attributes (valid after :meth:`update`):
        q: Configuration, shape (nq,).
        qd: Joint velocities, shape (nv,) [rad/s].
        inertia_upper: Joint-space inertia ``M`` (nv, nv) with only the upper triangle valid
            (as CRBA fills it); ``inertia`` gives the full symmetric matrix.
        bias: ``f = C(q, qd) qd + g(q)``, shape (nv,) [N.m].
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        nv = robot.nv
        self._lower = np.tril_indices(nv, -1)
        self.q = np.zeros(robot.nq)
        self.qd = np.zeros(nv)
        self.inertia_upper = np.zeros((nv, nv))
        self._inertia_full: np.ndarray | None = None
        self.bias = np.zeros(nv)
        self._chol = np.zeros((nv, nv))
        self._jacobians: dict[int, np.ndarray] = {}
        self._bias_acc: dict[int, np.ndarray] = {}
        self._positions: dict[int, np.ndarray] = {}
        self._rotations: dict[int, np.ndarray] = {}
        self._minv: np.ndarray | None = None
        self._angles: np.ndarray | None = None
        self._com_drift: np.ndarray | None = None
        self._momentum_drift: np.ndarray | None = None
        self._momentum_data: pin.Data | None = None  # the momentum rate's own pass, made on first use
        self._memo: dict[Hashable, object] = {}
        self._selections: dict[tuple[int, ...] | None, np.ndarray] = {}
        # References into data.oMi / data.oMf stay valid and follow every update; holding them
        # avoids Pinocchio's per-access container lookup (0.4 us of a 0.6 us read).
        self._joint_refs = [self.data.oMi[j] for j in range(robot.model.njoints)]
        self._frame_refs: dict[int, pin.SE3] = {}

    def _frame_ref(self, frame_id: int) -> pin.SE3:
        ref = self._frame_refs.get(frame_id)
        if ref is None:
            ref = self._frame_refs[frame_id] = self.data.oMf[frame_id]
        return ref

    def update(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Recompute everything for the state ``(q, qd)``: the one dynamics pass of a step.

        Raises:
            SimulationDiverged: If ``M`` is not positive definite (a non-finite state).
        """
        self.q, self.qd = q, qd
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, qd)
        pin.updateFramePlacements(model, data)
        self.inertia_upper = data.M  # upper triangle filled by CRBA
        self._inertia_full = None
        self.bias = data.nle
        chol, info = lapack.dpotrf(data.M, lower=0)
        if info != 0:
            raise SimulationDiverged("inertia matrix is not positive definite", step=-1)
        self._chol = chol
        self._jacobians.clear()
        self._bias_acc.clear()
        self._positions.clear()
        self._rotations.clear()
        self._minv = None
        self._angles = None
        self._com_drift = None
        self._momentum_drift = None
        if self._memo:
            self._memo.clear()

    # -- dynamics ----------------------------------------------------------------------
    @property
    def inertia(self) -> np.ndarray:
        """Joint-space inertia ``M``, shape (nv, nv), full and symmetric."""
        if self._inertia_full is None:
            full = self.inertia_upper.copy()
            full[self._lower] = full.T[self._lower]
            self._inertia_full = full
        return self._inertia_full

    def inertia_times(self, x: np.ndarray) -> np.ndarray:
        """``M x`` for a vector ``x`` (nv,), from the upper triangle (BLAS ``dsymv``)."""
        return cast("np.ndarray", blas.dsymv(1.0, self.inertia_upper, x, lower=0))

    def solve_inertia(self, rhs: np.ndarray) -> np.ndarray:
        """``M^-1 rhs`` for a vector (nv,) or a matrix (nv, k), by the cached Cholesky factor."""
        x, info = lapack.dpotrs(self._chol, rhs, lower=0)
        return cast("np.ndarray", x)

    @property
    def inertia_inverse(self) -> np.ndarray:
        """``M^-1``, shape (nv, nv), from the cached factor."""
        if self._minv is None:
            inv, _ = lapack.dpotri(self._chol, lower=0)
            inv[self._lower] = inv.T[self._lower]
            self._minv = inv
        return self._minv

    @property
    def cholesky(self) -> np.ndarray:
        """Upper Cholesky factor ``R`` of ``M = R^T R`` (lower triangle is not meaningful)."""
        return self._chol

    # -- joints ------------------------------------------------------------------------
    @property
    def joint_angles(self) -> np.ndarray:
        """Joint angles (nv,) [rad or m] of the state: ``q`` itself for a robot whose
        configuration is its angles, else ``atan2(sin, cos)`` of its continuous joints."""
        if self._angles is None:
            robot = self.robot
            self._angles = self.q if robot.plain_angles else robot.joint_angles_trajectory(self.q)[0]
        return self._angles

    def joint_selection(self, index: Sequence[int] | None = None) -> np.ndarray:
        """The Jacobian of the joint angles ``index`` (all of them when ``None``): rows of the
        identity, shape (k, nv); a constant, built once."""
        key = None if index is None else tuple(int(i) for i in index)
        rows = self._selections.get(key)
        if rows is None:
            eye = np.eye(self.robot.nv)
            rows = self._selections[key] = eye if key is None else eye[list(key)]
        return rows

    def memo(self, key: Hashable, make: Callable[[], T]) -> T:
        """``make()``, computed once per state: what several methods of a part share within a step
        (forgotten at the next :meth:`update`)."""
        try:
            return cast("T", self._memo[key])
        except KeyError:
            value = self._memo[key] = make()
            return value

    # -- frames ------------------------------------------------------------------------
    def frame_position(self, frame_id: int) -> np.ndarray:
        """World position of a frame, shape (3,) [m]."""
        p = self._positions.get(frame_id)
        if p is None:
            p = self._positions[frame_id] = self._frame_ref(frame_id).translation
        return p

    def frame_rotation(self, frame_id: int) -> np.ndarray:
        """World orientation of a frame, shape (3, 3)."""
        r = self._rotations.get(frame_id)
        if r is None:
            r = self._rotations[frame_id] = self._frame_ref(frame_id).rotation
        return r

    def frame_jacobian(self, frame_id: int) -> np.ndarray:
        """Jacobian of the frame in the world-aligned frame at its origin, shape (6, nv).

        Rows 0-2 map ``qd`` to the linear velocity of the origin [m/s], rows 3-5 to the
        angular velocity [rad/s].
        """
        j = self._jacobians.get(frame_id)
        if j is None:
            j = self._jacobians[frame_id] = pin.getFrameJacobian(self.model, self.data, frame_id, _LWA)
        return j

    def frame_bias_acceleration(self, frame_id: int) -> np.ndarray:
        """``Jdot qd`` of the frame (classical acceleration at ``qdd = 0``), shape (6,)."""
        a = self._bias_acc.get(frame_id)
        if a is None:
            acc = pin.getFrameClassicalAcceleration(self.model, self.data, frame_id, _LWA)
            a = self._bias_acc[frame_id] = acc.vector
        return a

    def frame_local_jacobian(self, frame_id: int) -> np.ndarray:
        """Jacobian of the frame in its own frame (Pinocchio's ``LOCAL``), shape (6, nv), linear
        rows first: what a contact's wrench, in the contact's frame, acts through."""
        return cast("np.ndarray", pin.getFrameJacobian(self.model, self.data, frame_id, _LOCAL))

    def frame_local_drift(self, frame_id: int, classical: bool) -> np.ndarray:
        """The frame's acceleration at ``qdd = 0`` in its own frame, shape (6,): the spatial one
        (what a 6-D contact holds at zero), or with ``classical`` the origin's classical
        acceleration in the linear rows (what a point contact holds)."""
        get = pin.getFrameClassicalAcceleration if classical else pin.getFrameAcceleration
        return cast("np.ndarray", get(self.model, self.data, frame_id, _LOCAL).vector)

    # -- the whole body ----------------------------------------------------------------------
    def com_position(self) -> np.ndarray:
        """World position of the centre of mass, shape (3,) [m] (from the step's one pass)."""
        return cast("np.ndarray", self.data.com[0])

    def com_jacobian(self) -> np.ndarray:
        """Jacobian of the centre of mass, shape (3, nv) (from the step's one pass)."""
        return cast("np.ndarray", self.data.Jcom)

    def com_bias_acceleration(self) -> np.ndarray:
        """``Jdot_com qd``, the centre of mass's acceleration at ``qdd = 0``, shape (3,): from the
        bias accelerations the step's pass left, without another pass of the kinematics."""
        if self._com_drift is None:
            com = self.data.com[0].copy()
            pin.centerOfMass(self.model, self.data, pin.KinematicLevel.ACCELERATION, False)
            self._com_drift = self.data.acom[0].copy()
            self.data.com[0] = com
        return self._com_drift

    def centroidal_map(self) -> np.ndarray:
        """The centroidal momentum matrix ``A_g`` (6, nv): ``h_g = A_g qd``, the whole body's linear
        then angular momentum about its centre of mass (from the step's one pass)."""
        return cast("np.ndarray", self.data.Ag)

    def centroidal_bias(self) -> np.ndarray:
        """``Adot_g qd`` (6,), the momentum's rate at ``qdd = 0`` (one forward pass of its own,
        computed once per step when a task asks)."""
        if self._momentum_drift is None:
            if self._momentum_data is None:
                self._momentum_data = self.model.createData()
            data = self._momentum_data
            zero = np.zeros(self.robot.nv)
            pin.computeCentroidalMomentumTimeVariation(self.model, data, self.q, self.qd, zero)
            self._momentum_drift = data.dhg.vector.copy()
        return self._momentum_drift

    def joint_placements(self, joint_ids: Sequence[int] | np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Homogeneous world placements of joints, shape (k, 4, 4), written into ``out``."""
        refs = self._joint_refs
        if out is None:
            out = np.empty((len(joint_ids), 4, 4))
        for i, j in enumerate(joint_ids):
            out[i] = refs[j].homogeneous
        return out
