"""Obstacles: boxes and half-spaces, with signed distances to points in two forms.

``signed_distance`` is the numeric form (NumPy, vectorised over points);
``symbolic_signed_distance`` the CasADi form of one point, with the obstacle's pose and size
as a parameter vector (``parameters()``), so a moved obstacle needs no new compilation.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .errors import ShapeError
from .forms import missing_symbolic


class Obstacle(ABC):
    """A rigid obstacle fixed in the world."""

    name: str

    @abstractmethod
    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (k, 3) to the surface [m]: negative inside."""

    @abstractmethod
    def as_dict(self) -> dict[str, object]:
        """A JSON-friendly description."""

    def parameters(self) -> np.ndarray:
        """The obstacle's pose and size as the flat vector its symbolic form reads."""
        raise NotImplementedError(f"obstacle {type(self).__name__} has no symbolic form")

    def symbolic_signed_distance(self, point: ca.SX, params: ca.SX) -> ca.SX:
        """Signed distance of one symbolic point (3,) [m], the obstacle given by ``params``."""
        raise NotImplementedError(f"obstacle {type(self).__name__} has no symbolic form")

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
        return outside + inside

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
        if normal.shape != (3,) or not norm > 0.0:
            raise ShapeError(f"half-space {name!r}: normal must be a non-zero 3-vector")
        self.normal = normal / norm
        self.offset = float(offset)
        self.name = name

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=float) @ self.normal - self.offset

    def parameters(self) -> np.ndarray:
        return np.concatenate([self.normal, [self.offset]])

    def symbolic_signed_distance(self, point: ca.SX, params: ca.SX) -> ca.SX:
        return ca.dot(params[:3], point) - params[3]

    def as_dict(self) -> dict[str, object]:
        return {"type": "half-space", "name": self.name, "normal": self.normal.tolist(), "offset": self.offset}
