"""How far a robot's collision cover reaches past its links, checked two ways.

* :func:`cover_excess`: per link, the largest excess of its spheres over the convex hull of the
  link's collision geometry (``r - depth``, exact from the hull's facets): in no direction does
  the cover reach further past the link's hull, so against a half-space (a floor, a wall) the
  cover's margin is the link's true distance minus at most this.
* :func:`compare_with_coal`: at sampled configurations, each link's cover margin against coal's
  exact distance from the link's collision meshes to an obstacle (a half-space of random normal
  and a box at a random place). A cover must never claim more clearance than coal finds (that
  would hide a contact); how much less it claims is the price of the cover.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from .robots.cover import link_triangles
from .robots.cover_fit import convex_hull

if TYPE_CHECKING:
    from .robots.robot import Robot


@dataclass(frozen=True)
class LinkExcess:
    """One link's cover against the link.

    Attributes:
        link: The link's name.
        spheres: How many spheres cover it.
        excess: How far the cover reaches past the link's convex hull, at most [m].
    """

    link: str
    spheres: int
    excess: float


@dataclass(frozen=True)
class LinkAgainstCoal:
    """One link's cover margins against coal's mesh distances over sampled configurations.

    Attributes:
        link: The link's name.
        samples: Link-obstacle pairs compared.
        overclaims: Pairs where the cover's margin exceeds coal's distance by more than 1e-9 m
            (a cover that is not a superset; must be 0).
        plane_gap: The largest ``coal distance - cover margin`` to the half-spaces where coal
            finds the link clear [m]: never more than the link's excess (a half-space's distance
            to a link is its hull's).
        box_gap: The same to the boxes [m]: up to the excess plus how far a box reaches into the
            link's hollows (its distance to the mesh exceeds that to the hull there).
    """

    link: str
    samples: int
    overclaims: int
    plane_gap: float
    box_gap: float


def cover_excess(robot: Robot) -> list[LinkExcess]:
    """Per covered link: its spheres and their largest excess over the link's convex hull."""
    if robot.geometry_model is None:
        return []
    parts = link_triangles(robot.geometry_model)
    cover, rows = robot.cover, []
    for k, capsule in enumerate(cover.capsules):
        hull = convex_hull(parts[capsule.joint_id].hull_points())
        mine = np.flatnonzero(cover.sphere_link == k)
        excess = cover.sphere_radius[mine] - hull.depth(cover.sphere_center[mine])
        rows.append(LinkExcess(capsule.link, len(mine), float(max(0.0, excess.max()))))
    return rows


def random_configurations(robot: Robot, count: int, seed: int = 0) -> np.ndarray:
    """``count`` configurations (count, nq): every joint uniform in its range (``[-pi, pi]``
    where it has none), a floating base at the origin."""
    rng = np.random.default_rng(seed)
    low = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    high = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    qd_like = rng.uniform(low, high, size=(count, robot.nv))
    if robot.floating:
        qd_like[:, :6] = 0.0
    neutral = pin.neutral(robot.model)
    return np.array([pin.integrate(robot.model, neutral, v) for v in qd_like])


def compare_with_coal(robot: Robot, configurations: np.ndarray, seed: int = 0) -> list[LinkAgainstCoal]:
    """Each link's cover margin against coal's mesh distance, at every configuration, to a
    half-space of random normal through a point 0.5-1.5 m from the root and to a box of sides
    5-50 cm placed uniformly within 1 m of it (one of each per configuration, seeded)."""
    import coal

    from .constraints import Limits
    from .obstacles import Box, HalfSpace

    if robot.geometry_model is None:
        return []
    rng = np.random.default_rng(seed)
    model, geometry = robot.model, robot.geometry_model
    data, geometry_data = model.createData(), geometry.createData()
    cover, links, limits = robot.cover, [c.joint_id for c in robot.cover.capsules], Limits(robot)
    stats = {j: [0, 0, 0.0, 0.0] for j in links}
    request = coal.DistanceRequest()
    for q in configurations:
        centres = limits.sphere_centres(_cover_placements(robot, data, limits.cover_joints, q))
        pin.updateGeometryPlacements(model, data, geometry, geometry_data)
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        plane = HalfSpace(normal, -rng.uniform(0.5, 1.5))
        half = rng.uniform(0.025, 0.25, size=3)
        box = Box(
            rng.uniform(-1.0, 1.0, size=3), half, rotation=pin.Quaternion(rng.normal(size=4)).normalized().matrix()
        )
        for slot, obstacle in enumerate((plane, box), start=2):
            margins = obstacle.signed_distance(centres) - limits.sphere_radius
            shape, placement = _coal_shape(obstacle, 0.0) or (None, None)  # a box and a half-space: never None
            exact = _mesh_distances(geometry, geometry_data, shape, placement, request)
            for k, joint in enumerate(links):
                if joint not in exact:
                    continue
                margin = float(margins[cover.sphere_link == k].min())
                _tally(stats[joint], slot, margin, exact[joint])
    return [
        LinkAgainstCoal(c.link, int(s[0]), int(s[1]), float(s[2]), float(s[3]))
        for c, s in ((c, stats[c.joint_id]) for c in cover.capsules)
    ]


def _mesh_distances(
    geometry: pin.GeometryModel,
    geometry_data: pin.GeometryData,
    shape: object,
    placement: object,
    request: object,
    joints: set[int] | None = None,
) -> dict[int, float]:
    """Per moving joint (of ``joints``, default all), coal's distance from its collision objects
    to one obstacle shape."""
    import coal

    out: dict[int, float] = {}
    for index, obj in enumerate(geometry.geometryObjects):
        if obj.parentJoint == 0 or (joints is not None and obj.parentJoint not in joints):
            continue
        where = coal.Transform3s(geometry_data.oMg[index].rotation, geometry_data.oMg[index].translation)
        d = coal.distance(obj.geometry, where, shape, placement, request, coal.DistanceResult())
        out[obj.parentJoint] = min(out.get(obj.parentJoint, np.inf), float(d))
    return out


def _tally(stat: list[Any], slot: int, margin: float, exact: float) -> None:
    """One link-obstacle pair into ``[samples, overclaims, plane gap, box gap]`` (its gap at ``slot``)."""
    stat[0] += 1
    if margin > (exact if exact > 0.0 else 0.0) + 1e-9:
        stat[1] += 1
    if exact > 0.0:
        stat[slot] = max(stat[slot], exact - margin)


def mesh_clearances(
    robot: Robot, obstacles: Sequence[Any], configurations: np.ndarray, times: np.ndarray
) -> dict[str, float]:
    """Per obstacle, the smallest distance coal finds from the robot's collision meshes over the
    configurations (k, nq) at times (k,) [s] — the exact figure the cover's margins bound from
    below (negative: the meshes overlap). The links the margins leave out are left out here too:
    those fixed to the world, and a link whose height above a half-space no joint changes (a
    shoulder turning on the floor it is bolted to: :func:`~softprio_qp.constraints.invariant_clearances`).

    Exact and cheap by branch and bound: every (step, link)'s cover margin is a lower bound of
    its mesh distance, so coal is asked in the order of those bounds and no more once the next
    bound is above the smallest distance found."""
    if robot.geometry_model is None or not obstacles:
        return {}
    import coal

    bounds = _cover_bounds(robot, obstacles, configurations, times)  # (steps, links, obstacles)
    links = [c.joint_id for c in robot.cover.capsules]
    model, geometry = robot.model, robot.geometry_model
    data, geometry_data = model.createData(), geometry.createData()
    request, out = coal.DistanceRequest(), {}
    posed = -1  # the step geometry_data holds
    for k, obstacle in enumerate(obstacles):
        best, bound = np.inf, bounds[:, :, k]
        for flat in np.argsort(bound, axis=None):
            step, link = divmod(int(flat), len(links))
            if not bound[step, link] < best:
                break
            placed = _coal_shape(obstacle, float(times[step]))
            if placed is None:  # an obstacle of a user's own kind: no exact shape to ask coal about
                break
            if step != posed:
                pin.forwardKinematics(model, data, configurations[step])
                pin.updateGeometryPlacements(model, data, geometry, geometry_data)
                posed = step
            distances = _mesh_distances(geometry, geometry_data, *placed, request, joints={links[link]})
            best = min(best, distances.get(links[link], np.inf))
        if np.isfinite(best):
            out[obstacle.name] = float(best)
    return out


def _cover_bounds(robot: Robot, obstacles: Sequence[Any], configurations: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Each link's cover margin to each obstacle at each configuration (steps, links, obstacles)
    [m]; ``inf`` where the margins leave the pair out (:func:`~softprio_qp.constraints.invariant_clearances`)."""
    from .constraints import Limits

    limits = Limits(robot, obstacles)
    data, cover = robot.model.createData(), robot.cover
    placements = np.array([_cover_placements(robot, data, limits.cover_joints, q) for q in configurations])
    centres = limits.sphere_centres(placements)  # (steps, spheres, 3)
    bounds = np.full((len(configurations), len(cover.capsules), len(obstacles)), np.inf)
    at = np.asarray(times, dtype=float)[:, None]
    for k, obstacle in enumerate(obstacles):
        margins = obstacle.signed_distance_at(centres, at) - limits.sphere_radius
        margins = np.where(limits.exempt[:, k], np.inf, margins)
        for link in range(len(cover.capsules)):
            mine = cover.sphere_link == link
            if mine.any():
                bounds[:, link, k] = margins[:, mine].min(axis=1)
    return bounds


def _cover_placements(robot: Robot, data: pin.Data, joints: list[int], q: np.ndarray) -> np.ndarray:
    """The cover joints' world placements (J, 4, 4) at ``q`` (``data`` holds its kinematics after)."""
    pin.forwardKinematics(robot.model, data, q)
    return np.array([data.oMi[j].homogeneous for j in joints])


def _coal_shape(obstacle: Any, t: float) -> tuple[Any, Any] | None:
    """Coal's shape of an obstacle and its placement at time ``t`` [s] (``None``: a kind coal
    has no shape for). A moving ball is its own radius, without the clearance it asks for."""
    import coal

    from .obstacles import Box, HalfSpace, MovingSphere

    if isinstance(obstacle, Box):
        return coal.Box(*(2.0 * obstacle.half_extents)), coal.Transform3s(obstacle.rotation, obstacle.center)
    if isinstance(obstacle, HalfSpace):
        return coal.Halfspace(obstacle.normal, obstacle.offset), coal.Transform3s()
    if isinstance(obstacle, MovingSphere):
        return coal.Sphere(obstacle.radius), coal.Transform3s(np.eye(3), obstacle.centre_at([t])[0])
    return None
