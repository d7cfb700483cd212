"""A repeller: pushes a control point away from a (moving) obstacle's centre."""

from __future__ import annotations

from typing import Any, NamedTuple, TypeVar

import casadi as ca
import numpy as np

from ..errors import ConfigurationError
from ..forms import dot, fmax, row, sqrt
from ..references import Motion
from ..twins import StepKinematics
from .base import Task, TaskError

M = TypeVar("M", np.ndarray, ca.SX)

#: Smallest centre distance the direction is taken at [m] (keeps both forms finite).
EPS = 1e-9


class Radial(NamedTuple):
    """The control point seen from the obstacle's centre, in one form: the direction ``n``
    (3,), the distance ``d``, its rate ``d'`` and its drift (``d''`` at ``qdd = 0``)."""

    direction: Any
    distance: Any
    rate: Any
    drift: Any


def radial(kin: StepKinematics[M], frame_id: int, x_ref: M) -> Radial:
    """A frame's origin seen from an obstacle at ``x_ref`` (centre, velocity, acceleration), in
    ``kin``'s form, computed once per state and obstacle (:meth:`StepKinematics.memo`)."""

    def make() -> Radial:
        p, jac = kin.frame_position(frame_id), kin.frame_jacobian(frame_id)[:3, :]
        r = p - x_ref[:3]
        dist = sqrt(dot(r, r) + EPS**2)
        n = r / dist
        w = jac @ kin.qd - x_ref[3:6]
        rate = dot(n, w)
        bias = kin.frame_bias_acceleration(frame_id)[:3]
        return Radial(n, dist, rate, dot(n, bias - x_ref[6:9]) + (dot(w, w) - rate**2) / dist)

    key = ("radial", frame_id, x_ref.tobytes() if isinstance(x_ref, np.ndarray) else id(x_ref))
    return kin.memo(key, make)


class RepellerTask(Task):
    """Push a frame's origin away from an obstacle: the authors' repeller task (learnOptimWBC).

    One row along ``n = (p - c) / |p - c|``, the direction from the obstacle's centre ``c(t)`` to
    the control point ``p``: ``A = n^T J_p``, and a rectified PD law on the centre distance
    ``d = |p - c|``::

        d'' = Kp max(d_s - d, 0) - Kd d'

    a one-sided spring (a linear repulsive potential) with damping: inside the safety distance
    ``d_s`` the point is pushed out, everywhere its speed toward or away from the centre is
    damped, and it is never pulled toward the obstacle from rest. (Leaving out the damping
    outside ``d_s`` would ask ``d'' = 0`` there: the point would keep receding at whatever speed
    the push gave it.) The error is ``max(d_s - d, 0)`` with the distance's own rate
    ``d' = n^T (J_p qd - c')`` (a :class:`~softprio_qp.tasks.TaskError`: the centre moves by
    itself), and the drift is the distance's, ``n^T (Jdot qd - c'') + |(I - n n^T)(p' - c')|^2 / d``,
    so that ``A qdd = b`` gives that ``d''`` exactly. The obstacle's motion (``motion(times)``:
    centre, velocity, acceleration, e.g. a :class:`~softprio_qp.obstacles.MovingSphere`) is the
    task's reference (:class:`~softprio_qp.references.Motion`), sampled over the horizon like
    every reference. How much it counts, and when, is the priorities' business.

    Args:
        frame: The control point's frame.
        obstacle: What to move away from; anything with ``motion(times)``.
        safe_distance: ``d_s``, centre to control point [m] (the obstacle's radius, the link's
            and a margin).
        kp, kd, name: As for :class:`~softprio_qp.tasks.FramePositionTask`.
    """

    dim = 1
    constants = ("safe_distance",)

    def __init__(
        self,
        frame: str,
        obstacle: Any,
        safe_distance: float,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        name: str | None = None,
    ) -> None:
        label = name or f"{frame} repeller"
        if not callable(getattr(obstacle, "motion", None)):
            raise ConfigurationError(f"{label}: the obstacle must have motion(times), got a {type(obstacle).__name__}")
        if not (np.isfinite(safe_distance) and safe_distance > 0.0):
            raise ConfigurationError(f"{label}: safe_distance must be a positive distance [m], got {safe_distance}")
        self.safe_distance = float(safe_distance)
        super().__init__(Motion(obstacle), kp, kd, name=label, frame=frame)

    def twin_error(self, kin: StepKinematics[M], x_ref: M) -> TaskError:
        point = radial(kin, self.frame_id, x_ref)
        return TaskError(fmax(self.safe_distance - point.distance, 0.0), point.rate)

    def twin_jacobian(self, kin: StepKinematics[M], x_ref: M) -> M:
        return row(radial(kin, self.frame_id, x_ref).direction, kin.frame_jacobian(self.frame_id)[:3, :])

    def twin_drift(self, kin: StepKinematics[M], x_ref: M) -> M:
        drift: M = radial(kin, self.frame_id, x_ref).drift
        return drift
