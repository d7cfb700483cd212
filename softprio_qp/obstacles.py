"""Obstacles: boxes, half-spaces and moving spheres, with signed distances to points in two forms.

``signed_distance`` is the numeric form (NumPy, vectorised over points);
``symbolic_signed_distance`` the CasADi form of one point, with the obstacle's pose and size
as a parameter vector (``parameters()``), so a moved obstacle needs no new compilation.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .errors import ShapeError
from .forms import missing_symbolic
from .references import minimum_jerk_path, symbolic_minimum_jerk_phase


class Obstacle(ABC):
    """A rigid obstacle, fixed in the world unless ``moving``."""

    name: str
    #: Whether the obstacle moves (its distances then depend on the time).
    moving: bool = False

    @abstractmethod
    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (k, 3) to the surface [m]: negative inside."""

    def signed_distance_at(self, points: np.ndarray, times: ArrayLike | None) -> np.ndarray:
        """Signed distance of points (..., 3) at ``times`` (broadcast to ``points.shape[:-1]``)
        [m]; a fixed obstacle ignores the time."""
        return self.signed_distance(points)

    @abstractmethod
    def as_dict(self) -> dict[str, object]:
        """A JSON-friendly description."""

    def parameters(self) -> np.ndarray:
        """The obstacle's pose and size as the flat vector its symbolic form reads."""
        raise NotImplementedError(f"obstacle {type(self).__name__} has no symbolic form")

    def symbolic_signed_distance(self, point: ca.SX, params: ca.SX) -> ca.SX:
        """Signed distance of one symbolic point (3,) [m], the obstacle given by ``params``."""
        raise NotImplementedError(f"obstacle {type(self).__name__} has no symbolic form")

    def symbolic_signed_distance_at(self, point: ca.SX, params: ca.SX, t: ca.SX) -> ca.SX:
        """:meth:`symbolic_signed_distance` at time ``t`` [s]; a fixed obstacle ignores it."""
        return self.symbolic_signed_distance(point, params)

    def structure(self) -> tuple[object, ...]:
        """What of this obstacle the compiled code holds as constants (its kind): two obstacles
        of equal structure run on one compiled library, their poses and sizes being inputs."""
        return (type(self).__name__,)

    def symbolic_form(self) -> str | None:
        """Why this obstacle cannot be compiled (``None`` when it can)."""
        label = f"obstacle {self.name!r} ({type(self).__name__})"
        return missing_symbolic(self, Obstacle, ["symbolic_signed_distance"], label)


class Box(Obstacle):
    """An oriented box.

    Args:
        center: Centre in the world, shape (3,) [m].
        half_extents: Half side lengths along the box axes, shape (3,) [m].
        rotation: Orientation of the box axes in the world, shape (3, 3).
        name: Label.
    """

    def __init__(
        self,
        center: ArrayLike,
        half_extents: ArrayLike,
        rotation: ArrayLike | None = None,
        name: str = "box",
    ) -> None:
        self.center = np.asarray(center, dtype=float)
        self.half_extents = np.asarray(half_extents, dtype=float)
        self.rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        if self.center.shape != (3,) or self.half_extents.shape != (3,):
            raise ShapeError(f"box {name!r}: center and half_extents must have 3 entries [m]")
        if not np.all(np.isfinite(self.center)):
            raise ShapeError(f"box {name!r}: center must be finite [m], got {self.center}")
        if np.any(self.half_extents <= 0.0) or not np.all(np.isfinite(self.half_extents)):
            raise ShapeError(f"box {name!r}: half_extents must be positive, got {self.half_extents}")
        if self.rotation.shape != (3, 3) or not np.allclose(self.rotation @ self.rotation.T, np.eye(3), atol=1e-6):
            raise ShapeError(f"box {name!r}: rotation must be a 3x3 rotation matrix")
        self.name = name

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        local = (np.asarray(points, dtype=float) - self.center) @ self.rotation  # (k, 3) box frame
        excess = np.abs(local) - self.half_extents
        outside = np.linalg.norm(np.maximum(excess, 0.0), axis=-1)
        inside = np.minimum(excess.max(axis=-1), 0.0)
        return cast("np.ndarray", outside + inside)

    @property
    def axis_aligned(self) -> bool:
        """Whether the box's axes are the world's (its compiled distance then skips the rotation)."""
        return bool(np.array_equal(self.rotation, np.eye(3)))

    def structure(self) -> tuple[object, ...]:
        return ("Box", self.axis_aligned)

    def parameters(self) -> np.ndarray:
        return np.concatenate([self.center, self.rotation.ravel(), self.half_extents])

    def symbolic_signed_distance(self, point: ca.SX, params: ca.SX) -> ca.SX:
        center, half = params[:3], params[12:15]
        local = point - center
        if not self.axis_aligned:  # an axis-aligned box (the structure) needs no rotation
            local = ca.reshape(params[3:12], 3, 3) @ local  # rotation^T (row-major parameters)
        excess = ca.fabs(local) - half
        # exact signed distance, with a derivative that stays finite at the surface
        squared = ca.sumsqr(ca.fmax(excess, 0))
        positive = squared > 0
        outside = ca.if_else(positive, ca.sqrt(ca.if_else(positive, squared, 1)), 0)
        return outside + ca.fmin(ca.mmax(excess), 0)

    def as_dict(self) -> dict[str, object]:
        return {
            "type": "box",
            "name": self.name,
            "center": self.center.tolist(),
            "half_extents": self.half_extents.tolist(),
            "rotation": self.rotation.tolist(),
        }


class HalfSpace(Obstacle):
    """The solid ``{x : n . x <= offset}``; the ground is ``HalfSpace([0, 0, 1], 0)``.

    Args:
        normal: Outward normal (pointing into free space), shape (3,); normalised here.
        offset: ``n . x`` on the surface [m].
        name: Label.
    """

    def __init__(self, normal: ArrayLike = (0.0, 0.0, 1.0), offset: float = 0.0, name: str = "ground") -> None:
        normal = np.asarray(normal, dtype=float)
        norm = float(np.linalg.norm(normal))
        if normal.shape != (3,) or not (norm > 0.0 and np.isfinite(norm)):
            raise ShapeError(f"half-space {name!r}: normal must be a finite non-zero 3-vector")
        if not np.isfinite(offset):
            raise ShapeError(f"half-space {name!r}: offset must be finite [m], got {offset}")
        self.normal = normal / norm
        self.offset = float(offset)
        self.name = name

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        return cast("np.ndarray", np.asarray(points, dtype=float) @ self.normal - self.offset)

    def parameters(self) -> np.ndarray:
        return np.concatenate([self.normal, [self.offset]])

    def symbolic_signed_distance(self, point: ca.SX, params: ca.SX) -> ca.SX:
        return ca.dot(params[:3], point) - params[3]

    def as_dict(self) -> dict[str, object]:
        return {"type": "half-space", "name": self.name, "normal": self.normal.tolist(), "offset": self.offset}


class MovingSphere(Obstacle):
    """A sphere that moves through the workspace: at rest at ``start`` until ``t_start``, then
    along the straight line to ``end`` on a minimum-jerk schedule, at rest at ``end`` from
    ``t_end`` on. Its signed distance depends on the time (:meth:`signed_distance_at`); both
    forms read the same motion (:func:`~softprio_qp.references.minimum_jerk`).

    Args:
        start, end: Centre at the beginning and at the end of the motion, shape (3,) [m].
        radius: Radius [m] (of the body the pybullet and HTML replays move).
        clearance: Distance the robot's cover must keep from the ball besides [m]: its signed
            distance is to a sphere of ``radius + clearance`` (a safety margin: a replay that
            follows the path within a few millimetres does not touch the ball).
        t_start, t_end: When the motion begins and ends [s].
        name: Label.
    """

    moving = True

    def __init__(
        self,
        start: ArrayLike,
        end: ArrayLike,
        radius: float,
        t_start: float,
        t_end: float,
        name: str = "ball",
        clearance: float = 0.0,
    ) -> None:
        self.start = np.asarray(start, dtype=float)
        self.end = np.asarray(end, dtype=float)
        if self.start.shape != (3,) or self.end.shape != (3,):
            raise ShapeError(f"moving sphere {name!r}: start and end must have 3 entries [m]")
        if not (np.all(np.isfinite(self.start)) and np.all(np.isfinite(self.end))):
            raise ShapeError(f"moving sphere {name!r}: start and end must be finite [m]")
        if not (np.isfinite(radius) and radius > 0.0):
            raise ShapeError(f"moving sphere {name!r}: radius must be positive [m], got {radius}")
        if not (np.isfinite(t_start) and np.isfinite(t_end) and 0.0 <= t_start < t_end):
            raise ShapeError(f"moving sphere {name!r}: need 0 <= t_start < t_end [s], got {t_start}, {t_end}")
        if not (np.isfinite(clearance) and clearance >= 0.0):
            raise ShapeError(f"moving sphere {name!r}: clearance must be >= 0 [m], got {clearance}")
        self.radius, self.t_start, self.t_end = float(radius), float(t_start), float(t_end)
        self.clearance = float(clearance)
        self.name = name

    def motion(self, times: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centre, velocity and acceleration at ``times`` (T,): three (T, 3) arrays [m, m/s, m/s^2]."""
        elapsed = np.asarray(times, dtype=float) - self.t_start
        return minimum_jerk_path(self.start, self.end - self.start, elapsed, self.t_end - self.t_start)

    def centre_at(self, times: ArrayLike) -> np.ndarray:
        """Centre at ``times`` (any shape): (..., 3) [m]."""
        times = np.asarray(times, dtype=float)
        return self.motion(times.reshape(-1))[0].reshape(*times.shape, 3)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the sphere where it starts (at rest before ``t_start``)."""
        return self.signed_distance_at(points, np.zeros(np.shape(points)[:-1]))

    def signed_distance_at(self, points: np.ndarray, times: ArrayLike | None) -> np.ndarray:
        points = np.asarray(points, dtype=float)
        if times is None:
            raise ShapeError(f"moving sphere {self.name!r}: its distance needs the time")
        centre = self.centre_at(np.broadcast_to(np.asarray(times, dtype=float), points.shape[:-1]))
        return cast("np.ndarray", np.linalg.norm(points - centre, axis=-1) - (self.radius + self.clearance))

    def parameters(self) -> np.ndarray:
        return np.concatenate([self.start, self.end, [self.radius + self.clearance, self.t_start, self.t_end]])

    def symbolic_signed_distance(self, point: ca.SX, params: ca.SX) -> ca.SX:
        return self.symbolic_signed_distance_at(point, params, ca.SX(0.0))

    def symbolic_signed_distance_at(self, point: ca.SX, params: ca.SX, t: ca.SX) -> ca.SX:
        start, end, radius, t_start, t_end = params[:3], params[3:6], params[6], params[7], params[8]
        centre = start + symbolic_minimum_jerk_phase(t - t_start, t_end - t_start) * (end - start)
        return ca.norm_2(point - centre) - radius

    def as_dict(self) -> dict[str, object]:
        return {
            "type": "moving-sphere",
            "name": self.name,
            "start": self.start.tolist(),
            "end": self.end.tolist(),
            "radius": self.radius,
            "clearance": self.clearance,
            "t_start": self.t_start,
            "t_end": self.t_end,
        }
