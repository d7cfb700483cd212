"""Groups of cover spheres under one bounding ball: a tight cover checked at a loose one's cost.

A cover fitted to the meshes (``cover_tolerance``) holds 50-200 small balls per link where the
capsule cover holds 2-16, and checking every ball against every obstacle at every step made a
compiled episode 4-41x slower. Most of those balls are far from everything most of the time.
So the balls of a link are grouped (:func:`group_spheres`: split along their principal axis
until a group holds at most :data:`LEAF`), and each group gets a ball that contains its
members. Every obstacle's signed distance is 1-Lipschitz, so the group ball's margin
``d(C) - R`` is at most every member's ``d(c_i) - r_i``.

The rule, the same in both forms (:meth:`~softprio_qp.constraints.Limits.clearances` and the
compiled step, where a group's members are a branch the generated code skips):

* a group whose ball's margin is at least :data:`EXACT_BELOW` stands for its members with that
  margin (a lower bound of theirs, itself at least ``EXACT_BELOW``);
* any other group's members give their own margins.

So a state's worst margin is exact whenever it is below ``EXACT_BELOW`` (5 cm) and otherwise a
lower bound no smaller than it; a violation (a negative margin) and its penalty are always the
members' own, and feasibility is exactly the ungrouped check's. Links with at most
:data:`GROUP_FROM` spheres (every capsule cover) are not grouped: their margins are exact.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import casadi as ca
import numpy as np

#: Below this margin [m] a group's members are checked one by one (so margins below it are exact).
EXACT_BELOW = 0.05
#: A link with more spheres than this (per exemption pattern) has them grouped.
GROUP_FROM = 24
#: The most spheres a group holds.
LEAF = 12


@dataclass(frozen=True)
class SphereGroups:
    """Groups of cover spheres, each under a ball that contains its members.

    Attributes:
        members: The sphere indices of each group.
        joint: Joint index each group moves with, (g,).
        centre: The bounding ball's centre in its joint frame, (g, 3) [m].
        radius: The bounding ball's radius, (g,) [m].
        checks: ``checks[g, k]``: the group's members are checked against obstacle ``k`` (none
            of them is exempt from it), (g, n_obstacles).
    """

    members: tuple[np.ndarray, ...]
    joint: np.ndarray
    centre: np.ndarray
    radius: np.ndarray
    checks: np.ndarray

    def __len__(self) -> int:
        return len(self.members)

    def group_of(self, n_spheres: int) -> np.ndarray:
        """Each sphere's group, ``-1`` for one in none, (n_spheres,)."""
        out = np.full(n_spheres, -1, dtype=int)
        for g, part in enumerate(self.members):
            out[part] = g
        return out

    @property
    def grouped(self) -> np.ndarray:
        """The sphere indices in some group, sorted."""
        return np.sort(np.concatenate(self.members)) if self.members else np.zeros(0, dtype=int)


def bounding_ball(centres: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, float]:
    """A ball ``(C, R)`` containing every ball ``(centres[i], radii[i])``: of the centroid and the
    middle of the balls' bounding box, the centre whose ball is the smaller."""
    low, high = (centres - radii[:, None]).min(axis=0), (centres + radii[:, None]).max(axis=0)
    best: tuple[np.ndarray, float] | None = None
    for centre in (centres.mean(axis=0), 0.5 * (low + high)):
        radius = float(np.max(np.linalg.norm(centres - centre, axis=1) + radii))
        if best is None or radius < best[1]:
            best = (centre, radius)
    assert best is not None
    return best[0], best[1] * (1.0 + 1e-12) + 1e-12  # containment kept against rounding


def _split(indices: np.ndarray, centres: np.ndarray) -> list[np.ndarray]:
    """``indices`` cut at the median of their centres' principal axis until each part holds at
    most :data:`LEAF`."""
    if len(indices) <= LEAF:
        return [indices]
    points = centres[indices] - centres[indices].mean(axis=0)
    axis = np.linalg.svd(points, full_matrices=False)[2][0]
    order = indices[np.argsort(points @ axis, kind="stable")]
    half = len(order) // 2
    return _split(order[:half], centres) + _split(order[half:], centres)


def group_spheres(
    sphere_joint: np.ndarray, sphere_center: np.ndarray, sphere_radius: np.ndarray, exempt: np.ndarray
) -> SphereGroups:
    """Group the spheres of every joint, per pattern of exemptions (a row of ``exempt``), that
    has more than :data:`GROUP_FROM` of them; spheres exempt from every obstacle stay out."""
    members: list[np.ndarray] = []
    joints, centres, radii, checks = [], [], [], []
    n_obstacles = exempt.shape[1]
    patterns = [tuple(row) for row in exempt]
    for joint in np.unique(sphere_joint):
        on_joint = np.flatnonzero(sphere_joint == joint)
        for pattern in sorted({patterns[i] for i in on_joint}):
            same = np.array([i for i in on_joint if patterns[i] == pattern], dtype=int)
            if len(same) <= GROUP_FROM or all(pattern):  # no obstacle (or exempt from all): nothing to check
                continue
            for part in _split(same, sphere_center):
                centre, radius = bounding_ball(sphere_center[part], sphere_radius[part])
                members.append(part)
                joints.append(int(joint))
                centres.append(centre)
                radii.append(radius)
                checks.append(~np.asarray(pattern, dtype=bool))
    return SphereGroups(
        tuple(members),
        np.asarray(joints, dtype=int),
        np.asarray(centres, dtype=float).reshape(-1, 3),
        np.asarray(radii, dtype=float),
        np.asarray(checks, dtype=bool).reshape(len(members), n_obstacles),
    )


def numeric_rule(ball: np.ndarray, group_of: np.ndarray, measure: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """The rule, numeric: every sphere's margin (..., s) from the groups' ball margins ``ball``
    (..., g), each sphere's group ``group_of`` (s,; -1 for none) and ``measure(spheres)``, the own
    margins (..., k) of the spheres asked for — only the ungrouped ones and the members of a group
    near in some state."""
    near: np.ndarray = np.asarray(ball < EXACT_BELOW)
    group = np.maximum(group_of, 0)
    clear = ball[..., group]  # the ungrouped are all measured below
    near_somewhere = np.asarray(near.reshape(-1, ball.shape[-1]).any(axis=0))
    need = np.flatnonzero((group_of < 0) | near_somewhere[group])
    own = measure(need)
    stands_in = (group_of[need] >= 0) & ~near[..., group[need]]
    clear[..., need] = np.where(stands_in, clear[..., need], own)
    return clear


def group_rule(ball: Any, members: Any) -> Any:
    """The rule for one group, inline (SX; both branches computed): ``[least margin; sum of
    squared violations]``, the members' ``members`` (2,) when the ball's margin ``ball`` is below
    :data:`EXACT_BELOW`, else ``[ball; 0]``."""
    return ca.if_else(ball >= EXACT_BELOW, ca.vertcat(ball, 0.0), members)


def groups_function(
    name: str,
    shapes: Sequence[tuple[int, int]],
    balls: Callable[..., Any],
    members: Callable[..., Any],
    slot: Sequence[int],
) -> ca.Function:
    """:func:`group_rule` for every group as one function ``(placements (3, 4 J), obstacle
    parameters, t) -> (2, g)``, whose generated code runs each group's members only when its
    ball is near: ``balls(*inputs)`` gives the balls' margins (g,) from SX inputs,
    ``members(g, placement, *rest)`` group ``g``'s ``[least; sum of squared violations]`` from
    MX ones, its joint's placement (3, 4) at column block ``slot[g]`` of the placements."""
    sx_in = [ca.SX.sym(f"{name}_in{i}", *shape) for i, shape in enumerate(shapes)]
    balls_f = ca.Function(f"{name}_balls", sx_in, [balls(*sx_in)], {"cse": True})
    mx_in = [ca.MX.sym(f"{name}_in{i}", *shape) for i, shape in enumerate(shapes)]
    margins = balls_f(*mx_in)
    margin, placement = ca.MX.sym(f"{name}_margin"), ca.MX.sym(f"{name}_placement", 3, 4)
    rest = [ca.MX.sym(f"{name}_rest{i}", *shape) for i, shape in enumerate(shapes[1:])]
    inputs = [margin, placement, *rest]
    far = ca.Function(f"{name}_far", inputs, [ca.vertcat(margin, 0.0)])
    columns = []
    for g, j in enumerate(slot):
        # a switch of two functions of explicit inputs: the ball's margin is handed in, not
        # recomputed inside the branch (an if_else would rebuild it from the inputs)
        near = ca.Function(f"{name}_members{g}", inputs, [members(g, placement, *rest)])
        switch = ca.Function.if_else(f"{name}_switch{g}", near, far)
        args = [margins[g], mx_in[0][:, 4 * j : 4 * j + 4], *mx_in[1:]]
        columns.append(switch(margins[g] < EXACT_BELOW, *args))
    return ca.Function(name, mx_in, [ca.horzcat(*columns)])


class SymbolicGroups:
    """The rule in symbolic form for one cover's groups against one scenario's obstacles.

    Args:
        groups: The groups.
        sphere_center: The cover spheres' centres in their joint frames (s, 3) [m].
        sphere_radius: Their radii (s,) [m].
        param_sizes: The size of each obstacle's parameter vector.
        nearest: ``nearest(point, kept, params, t)``: the signed distance of ``point`` to the
            nearest of the obstacles ``kept``, ``params`` every obstacle's parameters.
        penalty: The sum of squared violations of a column of margins.
    """

    def __init__(
        self,
        groups: SphereGroups,
        sphere_center: np.ndarray,
        sphere_radius: np.ndarray,
        param_sizes: Sequence[int],
        nearest: Callable[..., Any],
        penalty: Callable[[Any], Any],
    ) -> None:
        self.groups = groups
        self.sphere_center, self.sphere_radius = sphere_center, sphere_radius
        self.bounds = np.cumsum([0, *param_sizes]).tolist()
        self.nearest, self.penalty = nearest, penalty
        self.joints = np.unique(groups.joint).tolist()
        self.slot = [self.joints.index(int(j)) for j in groups.joint]
        self.function: ca.Function | None = None
        self._sphere_maps: dict[tuple[int, ...], ca.Function] = {}

    def margins(self, placements: list[tuple[Any, Any]], obstacle_params: list[Any], t: Any, recorder: Any) -> ca.SX:
        """Every group's ``[least margin; sum of squared violations]`` (2, g) from the world
        placements of all joints and each obstacle's parameters; with a ``recorder``
        (:class:`~softprio_qp.symbolic_qp.SymbolicQP`) one call of :func:`groups_function`."""
        if not len(self.groups):
            return ca.SX(2, 0)
        inputs = [
            ca.horzcat(*[ca.horzcat(*placements[j]) for j in self.joints]),
            ca.vertcat(*[ca.vec(v) for v in obstacle_params]),
            ca.SX(t),
        ]
        if recorder is None:
            balls = self.balls(*inputs)
            columns = [
                group_rule(balls[g], self.members(g, inputs[0][:, 4 * j : 4 * j + 4], *inputs[1:]))
                for g, j in enumerate(self.slot)
            ]
            return cast("ca.SX", ca.horzcat(*columns))
        if self.function is None:
            shapes = [v.shape for v in inputs]
            self.function = groups_function("softprio_cover_groups", shapes, self.balls, self.members, self.slot)
        return cast("ca.SX", recorder.call(self.function, None, inputs)[0])

    def _split(self, params: Any) -> list[Any]:
        """Each obstacle's parameters from their concatenation."""
        return [params[a:b] for a, b in zip(self.bounds[:-1], self.bounds[1:])]

    def balls(self, placements: Any, params: Any, t: Any) -> Any:
        """The groups' bounding balls' margins (g,) from the group joints' placements (3, 4 J)."""
        per_obstacle = self._split(params)
        margins = []
        for g, j in enumerate(self.slot):
            rotation, origin = placements[:, 4 * j : 4 * j + 3], placements[:, 4 * j + 3]
            centre = origin + rotation @ ca.DM(self.groups.centre[g])
            kept = np.flatnonzero(self.groups.checks[g]).tolist()
            margins.append(self.nearest(centre, kept, per_obstacle, t) - float(self.groups.radius[g]))
        return ca.vertcat(*margins)

    def members(self, g: int, placement: Any, params: Any, t: Any) -> Any:
        """Group ``g``'s members' ``[least margin; sum of squared violations]`` (2,) from its
        joint's placement (3, 4), the obstacles' parameters and the time (SX or MX): one sphere's
        margin written once per set of obstacles and mapped over the group's table of centres and
        radii (padded to :data:`LEAF` with balls of radius -1 km, whose margins are neither least
        nor violated), so the C holds a loop and a table instead of every sphere unrolled."""
        kept = tuple(np.flatnonzero(self.groups.checks[g]).tolist())
        members = self.groups.members[g]
        pad = LEAF - len(members)
        centres = np.vstack([self.sphere_center[members], np.repeat(self.sphere_center[members[:1]], pad, axis=0)])
        radii = np.concatenate([self.sphere_radius[members], np.full(pad, -1000.0)])
        margins = self._sphere_map(kept)(placement, ca.DM(centres.T), ca.DM(radii[None, :]), params, t)
        return ca.vertcat(ca.mmin(margins), self.penalty(margins.T))

    def _sphere_map(self, kept: tuple[int, ...]) -> ca.Function:
        """One sphere's margin against the obstacles ``kept``, mapped over :data:`LEAF` spheres
        (the placement, parameters and time shared)."""
        if kept not in self._sphere_maps:
            placement, centre, radius = ca.SX.sym("placement", 3, 4), ca.SX.sym("centre", 3), ca.SX.sym("radius")
            params, t = ca.SX.sym("params", self.bounds[-1]), ca.SX.sym("t")
            point = placement[:, 3] + placement[:, :3] @ centre
            margin = self.nearest(point, list(kept), self._split(params), t) - radius
            name = f"softprio_cover_sphere{len(self._sphere_maps)}"
            one = ca.Function(name, [placement, centre, radius, params, t], [margin], {"cse": True})
            self._sphere_maps[kept] = one.map(f"{name}_map", "serial", LEAF, [0, 3, 4], [])
        return self._sphere_maps[kept]
