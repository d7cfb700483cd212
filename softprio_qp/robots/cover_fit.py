"""Sphere covers fitted to a link's collision geometry, within a stated excess.

A link's geometry is reduced to triangles in its joint frame (mesh triangles as they are; a box
and a cylinder as the triangulated polyhedron that contains them: the cylinder's prism
circumscribes its circle) and split until no triangle edge is longer than ``max_edge``. The
triangles are then grouped top-down: a group is covered by one ball holding all of its
vertices, so the ball contains every triangle of the group (a ball is convex), and the union of
the balls contains the link's whole surface — the cover is a superset by construction.

*How far a ball reaches past the link* is measured against the link's convex hull ``H``: a ball
``B(c, r)`` with ``c`` inside ``H`` lies inside ``H`` dilated by ``e`` exactly when
``r - depth_H(c) <= e``, where ``depth_H(c)`` is the distance of ``c`` to the nearest hull facet
(from :class:`scipy.spatial.ConvexHull`'s facet equations; outside ``H``, minus the distance to
the nearest hull vertex, which never understates the excess). So ``r - depth_H(c)`` is the
ball's *excess*: in every direction the cover reaches past the hull by at most the largest
excess, and its distance to any convex obstacle is the hull's distance minus at most that. Each
ball's centre is where its excess is least (Nelder-Mead from the group's enclosing centre: the
excess is convex in the centre, a largest distance minus a concave depth). A group whose ball
has an excess above ``tolerance`` is halved at the median of its triangles along whichever of
its principal axes gives the halves the smaller excess.

Spheres (and capsules) of the URDF are not triangulated: a sphere is its own ball, a capsule
gets balls along its segment ``spacing`` apart, each ``spacing / 2`` larger than it.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError

from ..errors import ConfigurationError

#: Sides of the polygon whose prism circumscribes a cylinder: it reaches past the cylinder by
#: ``r (1 / cos(pi / n) - 1)``, 0.48 % of its radius.
CYLINDER_SIDES = 32


@dataclass(frozen=True)
class LinkFit:
    """The balls covering one link, in its joint frame.

    Attributes:
        centres: Ball centres, shape (k, 3) [m].
        radii: Ball radii, shape (k,) [m].
        excess: Per ball, how far it reaches past the link's convex hull [m] (``r - depth``;
            negative when the ball lies inside the hull).
    """

    centres: np.ndarray
    radii: np.ndarray
    excess: np.ndarray

    @property
    def largest_excess(self) -> float:
        """How far the cover reaches past the link's hull, at most [m] (0 when inside)."""
        return float(max(0.0, self.excess.max())) if len(self.excess) else 0.0


@dataclass(frozen=True)
class _Hull:
    """A convex hull's facets ``n . x + d <= 0`` (none for a flat set) and its vertices."""

    normals: np.ndarray
    offsets: np.ndarray
    vertices: np.ndarray

    def depth(self, centres: np.ndarray) -> np.ndarray:
        """Distance inside the hull of points (..., 3), exact (the nearest facet's); outside (and
        anywhere for a flat set), minus the distance to the nearest hull vertex (at least the
        true distance, so an excess ``r - depth`` is never understated)."""
        centres = np.asarray(centres, dtype=float)
        gaps = np.linalg.norm(centres[..., None, :] - self.vertices, axis=-1).min(axis=-1)
        if not len(self.offsets):
            return np.asarray(-gaps)
        inside = np.min(-(centres @ self.normals.T + self.offsets), axis=-1)
        return np.asarray(np.where(inside >= 0.0, inside, -gaps))


def convex_hull(points: np.ndarray) -> _Hull:
    """The hull of ``points``: its facets and vertices (a flat or tiny set: no facets, its points)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):  # a flat plate, a segment: no volume to be inside of
        return _Hull(np.zeros((0, 3)), np.zeros(0), points)
    return _Hull(hull.equations[:, :3], hull.equations[:, 3], points[hull.vertices])


def _enclosing_centre(points: np.ndarray, iterations: int = 60) -> np.ndarray:
    """An approximate centre of the smallest ball holding ``points`` (Badoiu and Clarkson's
    iteration); the ball's radius is then measured exactly, so containment never depends on it."""
    centre = points.mean(axis=0)
    for k in range(1, iterations + 1):
        far = points[np.argmax(np.einsum("ij,ij->i", points - centre, points - centre))]
        centre = centre + (far - centre) / (k + 1)
    return np.asarray(centre)


def _ball(points: np.ndarray, hull: _Hull) -> tuple[np.ndarray, float, float]:
    """The ball ``(c, r, excess)`` holding ``points`` whose excess ``r - depth(c)`` is least:
    Nelder-Mead from the points' enclosing centre (the excess is convex in ``c``; the radius is
    measured exactly at the centre found, so containment never depends on the search)."""
    points = _extreme_points(points)

    def excess_at(c: np.ndarray) -> float:
        d = points - c
        return float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d))) - hull.depth(c))

    start = _enclosing_centre(points)
    size = max(float(np.ptp(points, axis=0).max()), 1e-6)
    simplex = start + np.vstack([np.zeros(3), 0.25 * size * np.eye(3)])
    options = {"xatol": 1e-4, "fatol": 1e-5, "maxiter": 300, "initial_simplex": simplex}
    res = minimize(excess_at, start, method="Nelder-Mead", options=options)
    centre = np.asarray(res.x) if res.fun < excess_at(start) else start
    d = points - centre
    radius = float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d))))
    return centre, radius, radius - float(hull.depth(centre))


def _extreme_points(points: np.ndarray) -> np.ndarray:
    """The vertices of the points' convex hull (the same enclosing balls, fewer points)."""
    if len(points) < 64:
        return points
    try:
        return np.asarray(points[ConvexHull(points).vertices])
    except (QhullError, ValueError):
        return points


def _split(vertices: np.ndarray, triangles: np.ndarray, group: np.ndarray, hull: _Hull) -> list[np.ndarray]:
    """Halve a group of triangles at the median of their centroids along one of its principal
    axes: the one whose halves' balls reach least past the hull."""
    centroids = vertices[triangles[group]].mean(axis=1)
    centred = centroids - centroids.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    best: tuple[float, list[np.ndarray]] | None = None
    half = len(group) // 2
    for axis in vt:
        order = np.argsort(centred @ axis)
        halves = [group[order[:half]], group[order[half:]]]
        worst = max(_ball(vertices[np.unique(triangles[h])], hull)[2] for h in halves)
        if best is None or worst < best[0]:
            best = (worst, halves)
    assert best is not None
    return best[1]


def fit_balls(
    vertices: np.ndarray, triangles: np.ndarray, *, tolerance: float, hull_points: np.ndarray | None = None
) -> LinkFit:
    """Balls covering every triangle, each reaching at most ``tolerance`` past the hull (unless a
    single triangle is wider than that allows: its ball's excess is reported as it is).

    Args:
        vertices: Triangle corners (n, 3) [m].
        triangles: Corner indices (m, 3).
        tolerance: Largest excess a ball may have before its group is split [m].
        hull_points: Points whose hull the excess is measured against (default the vertices).
    """
    hull = convex_hull(vertices if hull_points is None else hull_points)
    centres, radii, excess = [], [], []
    stack = [np.arange(len(triangles))]
    while stack:
        group = stack.pop()
        c, r, e = _ball(vertices[np.unique(triangles[group])], hull)
        if e > tolerance and len(group) > 1:
            stack += _split(vertices, triangles, group, hull)
            continue
        centres.append(c)
        radii.append(r * (1.0 + 1e-9) + 1e-9)  # containment exact against rounding
        excess.append(e)
    return LinkFit(np.asarray(centres), np.asarray(radii), np.asarray(excess))


def subdivide(vertices: np.ndarray, triangles: np.ndarray, max_edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Split every triangle at its longest edge's midpoint until no edge exceeds ``max_edge``
    (the union of the pieces is the triangle)."""
    points = [np.asarray(v, dtype=float) for v in vertices]
    out: list[tuple[int, int, int]] = []
    stack: list[tuple[int, int, int]] = [(int(t[0]), int(t[1]), int(t[2])) for t in triangles]
    while stack:
        tri = stack.pop()
        edges = [np.linalg.norm(points[tri[(k + 1) % 3]] - points[tri[(k + 2) % 3]]) for k in range(3)]
        k = int(np.argmax(edges))
        if edges[k] <= max_edge:
            out.append(tri)
            continue
        p, q, r = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
        points.append(0.5 * (points[q] + points[r]))
        stack += [(p, q, len(points) - 1), (p, len(points) - 1, r)]
    return np.asarray(points).reshape(-1, 3), np.asarray(out, dtype=int).reshape(-1, 3)


def primitive_triangles(geometry: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices and triangles (own frame) of a mesh, a box or a cylinder whose union contains it;
    ``None`` for a sphere or a capsule (covered by balls directly)."""
    name = type(geometry).__name__
    if hasattr(geometry, "num_tris") and hasattr(geometry, "tri_indices"):
        vertices = np.asarray(geometry.vertices(), dtype=float).reshape(-1, 3)
        tris = [geometry.tri_indices(i) for i in range(geometry.num_tris)]
        return vertices, np.asarray([[t[0], t[1], t[2]] for t in tris], dtype=int).reshape(-1, 3)
    if name == "Box":
        half = np.asarray(geometry.halfSide, dtype=float)
        points = box_corners(half)
    elif name == "Cylinder":
        h, r, n = float(geometry.halfLength), float(geometry.radius), CYLINDER_SIDES
        angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        ring = r / np.cos(np.pi / n) * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        points = np.vstack([np.column_stack([ring, np.full(n, z)]) for z in (-h, h)])
    elif name in ("Sphere", "Capsule"):
        return None
    else:
        raise ConfigurationError(
            f"cannot cover collision geometry of type {name} (meshes, boxes, cylinders, spheres, capsules)"
        )
    return points, ConvexHull(points).simplices


def box_corners(half_sides: np.ndarray) -> np.ndarray:
    """The 8 corners (8, 3) of a box centred at the origin with these half sides [m]."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    return np.asarray(signs * np.asarray(half_sides, dtype=float))


def primitive_balls(geometry: Any, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Balls (own frame) containing a sphere (itself) or a capsule (``spacing`` apart on its
    segment, each ``spacing / 2`` larger)."""
    radius = float(geometry.radius)
    if type(geometry).__name__ == "Sphere":
        return np.zeros((1, 3)), np.array([radius])
    h = float(geometry.halfLength)
    count = int(np.ceil(2.0 * h / spacing)) + 1
    z = np.linspace(-h, h, count)
    step = 2.0 * h / (count - 1) if count > 1 else 0.0
    return np.column_stack([np.zeros((count, 2)), z]), np.full(count, radius + 0.5 * step)


#: Bump when the fit changes: cached fits of another version are not read.
FIT_VERSION = 2


def fit_link(geometry: Any, tolerance: float, max_edge: float) -> LinkFit:
    """The balls of one link (a :class:`~softprio_qp.robots.cover.LinkGeometry`): its triangles'
    fitted balls, then its spheres' and capsules' own balls, every excess measured against the
    hull of :meth:`~softprio_qp.robots.cover.LinkGeometry.hull_points`."""
    hull_points = geometry.hull_points()
    hull = convex_hull(hull_points)
    centres, radii, excess = (
        [geometry.ball_centres],
        [geometry.ball_radii],
        [geometry.ball_radii - hull.depth(geometry.ball_centres)],
    )
    if len(geometry.triangles):
        vertices, triangles = subdivide(geometry.vertices, geometry.triangles, max_edge)
        fit = fit_balls(vertices, triangles, tolerance=tolerance, hull_points=hull_points)
        centres.append(fit.centres)
        radii.append(fit.radii)
        excess.append(fit.excess)
    return LinkFit(np.vstack(centres), np.concatenate(radii), np.concatenate(excess))


#: The fits of the shipped robots' links, shipped with the package: read before the user's cache
#: (``python benchmarks/ship_cover_fits.py`` writes them).
SHIPPED_FITS = Path(__file__).resolve().parent / "data" / "covers"


def fit_key(geometry: Any, tolerance: float, max_edge: float) -> str:
    """The name a fit is kept under: a hash of the options and of the link's geometry rounded to
    0.1 nm (a fit holds its triangles with 1 nm to spare, so it covers geometry that rounds the
    same; the rounding keeps the name where two BLAS builds differ in a placement's last bit)."""
    digest = hashlib.sha256(repr((FIT_VERSION, float(tolerance), float(max_edge))).encode())
    for array in (geometry.vertices, geometry.triangles, geometry.ball_centres, geometry.ball_radii):
        digest.update(np.ascontiguousarray(np.round(np.asarray(array, dtype=float), 10) + 0.0).tobytes())
    return digest.hexdigest()[:32]


def cached_fit(geometry: Any, tolerance: float, max_edge: float) -> LinkFit:
    """:func:`fit_link`, found among the shipped fits (:data:`SHIPPED_FITS`) or kept in
    ``<cache>/covers`` (:func:`~softprio_qp.cache.cache_dir`) under :func:`fit_key`: a robot's
    fit costs seconds once per machine. A kept file is data (three float arrays, read without
    pickle) and is refit when unreadable."""
    from ..cache import cache_dir

    name = f"{fit_key(geometry, tolerance, max_edge)}.npz"
    path = cache_dir() / "covers" / name
    for candidate in (SHIPPED_FITS / name, path):
        fit = _read_fit(candidate)
        if fit is not None:
            return fit
    fit = fit_link(geometry, tolerance, max_edge)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(f".{os.getpid()}.npz")
        np.savez(partial, centres=fit.centres, radii=fit.radii, excess=fit.excess)
        os.replace(partial, path)
    except OSError:  # a read-only or full cache: the fit is simply not kept
        pass
    return fit


def _read_fit(path: Path) -> LinkFit | None:
    """The fit kept in ``path``, or ``None`` when it is missing or not a fit's three arrays."""
    try:
        with np.load(path, allow_pickle=False) as saved:
            fit = LinkFit(saved["centres"], saved["radii"], saved["excess"])
    except (OSError, KeyError, ValueError):
        return None
    shaped = fit.centres.shape == (len(fit.radii), 3) and fit.excess.shape == fit.radii.shape
    return fit if shaped and np.all(np.isfinite(fit.centres)) and np.all(fit.radii > 0) else None
