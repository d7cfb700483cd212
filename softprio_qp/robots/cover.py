"""Collision covers: per link, a capsule that contains the link's collision geometry, and a set
of spheres that contains the capsule.

Containment is by construction, not by approximation:

* every collision primitive of a link is reduced to points plus an inflation radius (mesh
  vertices with 0, box corners with 0, a sphere's centre with its radius, ...), so the convex
  hull of the points inflated by the radius contains the primitive;
* the capsule radius is the largest distance of a point from the capsule's segment plus its
  inflation, so the capsule (a convex set) contains the hull and therefore the geometry;
* spheres of radius ``r + h / 2`` centred every ``h`` along the segment contain the capsule,
  because every point of the segment is within ``h / 2`` of a centre.

The spheres are what the per-step collision check uses: their signed distances to an obstacle
are lower bounds of the link's true distance, so a positive margin proves no contact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import pinocchio as pin

from ..errors import ConfigurationError
from .cover_fit import box_corners, cached_fit, primitive_balls, primitive_triangles


@dataclass(frozen=True)
class Capsule:
    """A segment ``[a, b]`` swept by a ball of ``radius``, in the frame of joint ``joint_id``.

    Attributes:
        link: Name of the link (the first body frame of the joint).
        joint_id: Pinocchio joint index the capsule moves with.
        a: First end of the segment, shape (3,) [m].
        b: Second end of the segment, shape (3,) [m].
        radius: Radius [m].
    """

    link: str
    joint_id: int
    a: np.ndarray
    b: np.ndarray
    radius: float

    def distance_to_points(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (k, 3), in the joint frame, to the capsule surface [m]."""
        axis = self.b - self.a
        length2 = float(axis @ axis)
        if length2 == 0.0:
            s = np.zeros(len(points))
        else:
            s = np.clip((points - self.a) @ axis / length2, 0.0, 1.0)
        nearest = self.a + s[:, None] * axis
        return cast("np.ndarray", np.linalg.norm(points - nearest, axis=1) - self.radius)


@dataclass(frozen=True)
class CollisionCover:
    """The collision cover of a robot: capsules per link and the spheres the checks use.

    Attributes:
        capsules: One capsule per moving link.
        sphere_joint: Joint index of each sphere, shape (s,).
        sphere_center: Centre of each sphere in its joint frame, shape (s, 3) [m].
        sphere_radius: Radius of each sphere, shape (s,) [m].
        sphere_link: Index into ``capsules`` of each sphere, shape (s,).
    """

    capsules: tuple[Capsule, ...]
    sphere_joint: np.ndarray
    sphere_center: np.ndarray
    sphere_radius: np.ndarray
    sphere_link: np.ndarray

    @property
    def links(self) -> list[str]:
        """Names of the covered links, in order."""
        return [c.link for c in self.capsules]

    @property
    def joints(self) -> np.ndarray:
        """The distinct joint indices the spheres move with, sorted."""
        return np.unique(self.sphere_joint)


def _primitive_points(geometry: Any) -> tuple[np.ndarray, float]:
    """Points and an inflation radius whose inflated hull contains ``geometry`` (own frame)."""
    name = type(geometry).__name__
    if hasattr(geometry, "vertices") and hasattr(geometry, "num_vertices"):
        return np.asarray(geometry.vertices(), dtype=float).reshape(-1, 3), 0.0
    if name == "Box":
        half = np.asarray(geometry.halfSide, dtype=float)
        return box_corners(half), 0.0
    if name == "Sphere":
        return np.zeros((1, 3)), float(geometry.radius)
    if name == "Capsule":
        h = float(geometry.halfLength)
        return np.array([[0.0, 0.0, -h], [0.0, 0.0, h]]), float(geometry.radius)
    if name == "Cylinder":
        # Rim points of a regular n-gon; the polygon misses the circle by r (1 - cos(pi / n)).
        h, r, n = float(geometry.halfLength), float(geometry.radius), 32
        angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        ring = np.stack([r * np.cos(angles), r * np.sin(angles)], axis=1)
        top = np.column_stack([ring, np.full(n, h)])
        bottom = np.column_stack([ring, np.full(n, -h)])
        return np.vstack([top, bottom]), r * (1.0 - np.cos(np.pi / n)) + 1e-9
    raise ConfigurationError(f"cannot cover collision geometry of type {name}")


def fit_capsule(points: np.ndarray, inflation: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule ``(a, b, r)`` containing every ball ``(points[k], inflation[k])``.

    The axis is the principal direction of the points; the radius is the largest distance
    from that axis, and the segment is shortened as far as the end caps still cover the
    extreme points.
    """
    centre = points.mean(axis=0)
    centred = points - centre
    if len(points) >= 2 and np.ptp(centred, axis=0).max() > 0.0:
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        axis = vt[0]
    else:
        axis = np.array([0.0, 0.0, 1.0])
    t = centred @ axis  # (k,) axial coordinates
    radial = np.linalg.norm(centred - np.outer(t, axis), axis=1)
    radius = float(np.max(radial + inflation))
    reach = np.sqrt(np.maximum(radius**2 - (radial + inflation) ** 2, 0.0))
    low = float(np.min(t + reach))
    high = float(np.max(t - reach))
    if low > high:
        mid = 0.5 * (low + high)
        low = high = mid
    a, b = centre + low * axis, centre + high * axis
    # Make containment exact against rounding: grow the radius to the true worst distance.
    seg = b - a
    seg2 = float(seg @ seg)
    s = np.zeros(len(points)) if seg2 == 0.0 else np.clip((points - a) @ seg / seg2, 0.0, 1.0)
    worst = np.linalg.norm(points - (a + s[:, None] * seg), axis=1) + inflation
    radius = float(max(radius, worst.max())) * (1.0 + 1e-9) + 1e-9
    return a, b, radius


def build_cover(
    model: pin.Model,
    geometry_model: pin.GeometryModel,
    *,
    sphere_spacing: float = 0.03,
) -> CollisionCover:
    """Cover every moving link of ``model`` by a capsule and spheres.

    Args:
        model: The kinematic model.
        geometry_model: Its collision geometry (``pin.buildGeomFromUrdf(..., pin.COLLISION)``).
        sphere_spacing: Largest distance between sphere centres along a capsule [m]; the
            spheres are ``sphere_spacing / 2`` larger than the capsule.

    Returns:
        The cover. Links fixed to the world (joint 0) are not covered: they cannot move into
        an obstacle.
    """
    if sphere_spacing <= 0.0:
        raise ConfigurationError(f"sphere_spacing must be positive, got {sphere_spacing}")
    per_joint: dict[int, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    for obj in geometry_model.geometryObjects:
        if obj.parentJoint == 0:
            continue
        # A mesh's vertices are scaled already: Pinocchio's loader applies the URDF's scale
        # (``meshScale`` only records it). Scaling again mirrored back every link a URDF mirrors
        # with ``scale="1 -1 1"`` (the Talos's right legs and arm) until softprio check-robot
        # compared the cover with coal's distances.
        points, radius = _primitive_points(obj.geometry)
        placement = obj.placement
        points = points @ placement.rotation.T + placement.translation
        pts, infl = per_joint.setdefault(obj.parentJoint, ([], []))
        pts.append(points)
        infl.append(np.full(len(points), radius))

    capsules: list[Capsule] = []
    joints, centres, radii, link_index = [], [], [], []
    for joint_id in sorted(per_joint):
        points = np.vstack(per_joint[joint_id][0])
        inflation = np.concatenate(per_joint[joint_id][1])
        a, b, radius = fit_capsule(points, inflation)
        link = _link_name(model, joint_id)
        capsules.append(Capsule(link, joint_id, a, b, radius))
        length = float(np.linalg.norm(b - a))
        count = int(np.ceil(length / sphere_spacing)) + 1 if length > 0.0 else 1
        spacing = length / (count - 1) if count > 1 else 0.0
        for s in np.linspace(0.0, 1.0, count):
            joints.append(joint_id)
            centres.append(a + s * (b - a))
            radii.append(radius + 0.5 * spacing)
            link_index.append(len(capsules) - 1)
    return CollisionCover(
        capsules=tuple(capsules),
        sphere_joint=_frozen(np.asarray(joints, dtype=int)),
        sphere_center=_frozen(np.asarray(centres, dtype=float).reshape(-1, 3)),
        sphere_radius=_frozen(np.asarray(radii, dtype=float)),
        sphere_link=_frozen(np.asarray(link_index, dtype=int)),
    )


def link_triangles(geometry_model: pin.GeometryModel) -> dict[int, LinkGeometry]:
    """Per moving joint, its links' collision geometry in the joint frame: triangles (meshes,
    boxes, circumscribed cylinders) and balls (spheres, capsules)."""
    parts: dict[int, LinkGeometry] = {}
    for obj in geometry_model.geometryObjects:
        if obj.parentJoint == 0:
            continue
        link = parts.setdefault(obj.parentJoint, LinkGeometry())
        rotation, translation = obj.placement.rotation, obj.placement.translation
        triangles = primitive_triangles(obj.geometry)
        if triangles is None:
            centres, radii = primitive_balls(obj.geometry, spacing=0.01)
            link.add_balls(centres @ rotation.T + translation, radii)
            continue
        vertices, tris = triangles  # a mesh's already scaled by the loader (see build_cover)
        link.add_triangles(vertices @ rotation.T + translation, tris)
    return parts


class LinkGeometry:
    """The triangles and balls of one joint's links, gathered in its frame."""

    def __init__(self) -> None:
        self.vertices = np.zeros((0, 3))
        self.triangles = np.zeros((0, 3), dtype=int)
        self.ball_centres = np.zeros((0, 3))
        self.ball_radii = np.zeros(0)

    def add_triangles(self, vertices: np.ndarray, triangles: np.ndarray) -> None:
        self.triangles = np.vstack([self.triangles, triangles + len(self.vertices)])
        self.vertices = np.vstack([self.vertices, vertices])

    def add_balls(self, centres: np.ndarray, radii: np.ndarray) -> None:
        self.ball_centres = np.vstack([self.ball_centres, centres])
        self.ball_radii = np.concatenate([self.ball_radii, radii])

    def hull_points(self) -> np.ndarray:
        """Points whose hull lies inside the geometry: the vertices, and 512 points on each ball
        (a Fibonacci lattice, whose hull holds the ball shrunk by 0.73 %): the excess against
        this hull is never less than the true one."""
        k = np.arange(512) + 0.5
        polar, azimuth = np.arccos(1.0 - 2.0 * k / 512), np.pi * (1.0 + 5.0**0.5) * k
        lattice = np.column_stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)])
        on_balls = (self.ball_centres[:, None, :] + self.ball_radii[:, None, None] * lattice).reshape(-1, 3)
        return np.vstack([self.vertices, on_balls])


def build_fitted_cover(
    model: pin.Model, geometry_model: pin.GeometryModel, *, tolerance: float = 0.009, max_edge: float = 0.02
) -> CollisionCover:
    """Cover every moving link by balls fitted to its collision geometry
    (:func:`~softprio_qp.robots.cover_fit.fit_balls`): each ball reaches at most ``tolerance``
    past the link's convex hull, and the balls contain every triangle of the link.

    Args:
        model: The kinematic model.
        geometry_model: Its collision geometry.
        tolerance: The largest excess of a ball over its link's hull [m].
        max_edge: Triangles are split until no edge is longer [m] (a ball can be no tighter
            than the triangle it must hold).

    Returns:
        The cover; its capsules are :func:`build_cover`'s (they name the links, and a physics
        engine's replay collides with them).
    """
    if not (tolerance > 0.0 and max_edge > 0.0):
        raise ConfigurationError(f"tolerance and max_edge must be positive [m], got {tolerance} and {max_edge}")
    capsules = build_cover(model, geometry_model).capsules
    parts = link_triangles(geometry_model)
    joints, centres, radii, link_index = [], [], [], []
    for k, capsule in enumerate(capsules):
        fit = cached_fit(parts[capsule.joint_id], tolerance, max_edge)
        joints += [capsule.joint_id] * len(fit.radii)
        centres.append(fit.centres)
        radii.append(fit.radii)
        link_index += [k] * len(fit.radii)
    return CollisionCover(
        capsules=capsules,
        sphere_joint=_frozen(np.asarray(joints, dtype=int)),
        sphere_center=_frozen(np.vstack(centres).reshape(-1, 3) if centres else np.zeros((0, 3))),
        sphere_radius=_frozen(np.concatenate(radii) if radii else np.zeros(0)),
        sphere_link=_frozen(np.asarray(link_index, dtype=int)),
    )


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def _link_name(model: pin.Model, joint_id: int) -> str:
    for frame in model.frames:
        if frame.parentJoint == joint_id and frame.type == pin.FrameType.BODY:
            return str(frame.name)
    return str(model.names[joint_id])
