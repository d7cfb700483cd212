"""A repeller: pushes a control point away from a (moving) obstacle's centre."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import casadi as ca
import numpy as np

from ..errors import ConfigurationError
from ..kinematics import Kinematics
from ..symbolic import SymbolicKinematics
from ..twins import Twin
from .base import FrameTask, pd_law

#: Smallest centre distance the direction is taken at [m] (keeps both forms finite).
EPS = 1e-9


def repeller_rhs(
    kp: Twin, kd: Twin, safe: float, dist: Twin | float, ddot: Twin | float, bend: Twin | float,
    fmax: Callable[[Twin | float, float], Twin | float],
) -> Twin:  # fmt: skip
    """The repeller's desired acceleration of the control point along the direction away from
    the centre, less what the motion gives by itself (``bend``: the drift of the distance),
    plain arithmetic for both forms: ``Kp max(d_s - d, 0) - Kd d' - bend``."""
    push: Twin = pd_law(kp, kd, 0.0, 0.0, fmax(safe - dist, 0.0), ddot, 0.0) - bend
    return push


class RepellerTask(FrameTask):
    """Push a frame's origin away from an obstacle: the authors' repeller task (learnOptimWBC).

    One row along ``n = (p - c) / |p - c|``, the direction from the obstacle's centre ``c(t)`` to
    the control point ``p``: ``A = n^T J_p``, and a rectified PD law on the centre distance
    ``d = |p - c|``::

        d'' = Kp max(d_s - d, 0) - Kd d'

    a one-sided spring (a linear repulsive potential) with damping: inside the safety distance
    ``d_s`` the point is pushed out, everywhere its speed toward or away from the centre is
    damped, and it is never pulled toward the obstacle from rest. (Leaving out the damping
    outside ``d_s`` would ask ``d'' = 0`` there: the point would keep receding at whatever speed
    the push gave it.) ``b`` subtracts the distance's drift,
    ``n^T (Jdot qd - c'') + |(I - n n^T)(p' - c')|^2 / d``, so that ``A qdd = b`` gives that
    ``d''`` exactly. The obstacle's motion (``motion(times)``: centre, velocity, acceleration,
    e.g. a :class:`~softprio_qp.obstacles.MovingSphere`) is the task's reference, sampled over
    the horizon like every reference; the repeller reads the obstacle it was given. How much it
    counts, and when, is the priorities' business.

    Args:
        frame: The control point's frame.
        obstacle: What to move away from; anything with ``motion(times)``.
        safe_distance: ``d_s``, centre to control point [m] (the obstacle's radius, the link's
            and a margin).
        gains: ``kp``, ``kd``, ``name`` (:class:`FrameTask`).
    """

    dim = 1
    ref_size = 9  # the obstacle's centre, velocity and acceleration

    def __init__(self, frame: str, obstacle: Any, safe_distance: float, *args: Any, **gains: Any) -> None:
        super().__init__(frame, "repeller", *args, **gains)
        if not callable(getattr(obstacle, "motion", None)):
            kind = type(obstacle).__name__
            raise ConfigurationError(f"{self.name}: the obstacle must have motion(times), got a {kind}")
        if not (np.isfinite(safe_distance) and safe_distance > 0.0):
            raise ConfigurationError(f"{self.name}: safe_distance must be a positive distance [m], got {safe_distance}")
        self.obstacle = obstacle
        self.safe_distance = float(safe_distance)
        self._now = self._motion_at(0.0)  # the obstacle at the step last written (numeric form)

    def reference_values(self, kin: Kinematics, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        centre, velocity, acceleration = self.obstacle.motion(times)
        zeros = np.zeros((len(times), 1))
        return np.hstack([centre, velocity, acceleration]), zeros, zeros

    def _motion_at(self, t: float) -> np.ndarray:
        """The obstacle's centre, velocity and acceleration at time ``t`` (9,)."""
        return np.concatenate([part[0] for part in self.obstacle.motion(np.array([t]))])

    def structure(self) -> tuple[object, ...]:
        return (*super().structure(), self.safe_distance)

    # -- numeric form ------------------------------------------------------------------------
    def _radial(self, kin: Kinematics, motion: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        """``n``, ``d``, ``d'`` and the drift of ``d`` at the state in ``kin``, the obstacle at ``motion``."""
        p = kin.frame_position(self.frame_id)
        jac = kin.frame_jacobian(self.frame_id)[:3]
        r = p - motion[:3]
        dist = float(np.sqrt(r @ r + EPS**2))
        n = r / dist
        w = jac @ kin.qd - motion[3:6]
        ddot = float(n @ w)
        bend = float(n @ (kin.frame_bias_acceleration(self.frame_id)[:3] - motion[6:9]) + (w @ w - ddot**2) / dist)
        return n, dist, ddot, bend

    def write_terms(self, kin: Kinematics, step: int, A: np.ndarray, b: np.ndarray) -> None:
        self._now = self.ref[step, :9]
        n, dist, ddot, bend = self._radial(kin, self._now)
        A[:] = n @ kin.frame_jacobian(self.frame_id)[:3]
        b[:] = repeller_rhs(self.kp, self.kd, self.safe_distance, dist, ddot, bend, np.maximum)

    def jacobian(self, kin: Kinematics) -> np.ndarray:
        """``n^T J_p`` (1, nv), the obstacle where the last step written put it."""
        return cast("np.ndarray", (self._radial(kin, self._now)[0] @ kin.frame_jacobian(self.frame_id)[:3])[None, :])

    def drift(self, kin: Kinematics) -> np.ndarray:
        return np.array([self._radial(kin, self._now)[3]])

    def error_to(self, kin: Kinematics, x_ref: np.ndarray, step: int) -> np.ndarray:
        """How far inside the safety distance the point is, the obstacle at ``x_ref`` [m]."""
        r = kin.frame_position(self.frame_id) - np.asarray(x_ref)[:3]
        return np.array([max(self.safe_distance - float(np.linalg.norm(r)), 0.0)])

    def error(self, kin: Kinematics) -> np.ndarray:
        """How far inside the safety distance the point is, the obstacle where its motion ends [m]."""
        return self.error_to(kin, self._motion_at(np.inf), -1)

    # -- symbolic form -----------------------------------------------------------------------
    def symbolic_form(self) -> str | None:
        return None  # its rows are symbolic_terms, below

    def symbolic_terms(self, skin: SymbolicKinematics, ref: ca.SX, kp: ca.SX, kd: ca.SX) -> tuple[ca.SX, ca.SX]:
        p = skin.frame_position(self.frame_id)
        jac = skin.frame_jacobian(self.frame_id)[:3, :]
        r = p - ref[:3]
        dist = ca.sqrt(ca.dot(r, r) + EPS**2)
        n = r / dist
        w = jac @ skin.qd - ref[3:6]
        ddot = ca.dot(n, w)
        bend = ca.dot(n, skin.frame_bias_acceleration(self.frame_id)[:3] - ref[6:9]) + (ca.dot(w, w) - ddot**2) / dist
        return n.T @ jac, repeller_rhs(kp, kd, self.safe_distance, dist, ddot, bend, ca.fmax)
