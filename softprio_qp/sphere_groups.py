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

Self-collision is checked sphere pair by sphere pair, ``|c_a - c_b| - r_a - r_b``; two fitted
links hold thousands of pairs (an iCub's hand and chest, 47 x 68). The same rule serves them
(:func:`group_pairs`): each link's spheres are split into groups, and two groups' balls give
``|C_a - C_b| - R_a - R_b``, at most every member pair's clearance by the triangle inequality
(``|c - C| <= R - r`` for a member of a ball). A pair of balls that far apart stands for its
member pairs; the others' member pairs give their own clearances. Pairs of links with at most
:data:`GROUP_FROM` sphere pairs (two small capsule covers) are not grouped.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import casadi as ca
import numpy as np

from .errors import UnknownNameError
from .forms import is_symbolic

#: Below this margin [m] a group's members are checked one by one (so margins below it are exact).
EXACT_BELOW = 0.05
#: A link with more spheres than this (per exemption pattern) has them grouped.
GROUP_FROM = 24
#: The most spheres a group holds.
LEAF = 12


@dataclass(frozen=True)
class Groups:
    """Groups of margins, each standing for its ``members`` (their indices among the margins)
    when far: the rule of the module."""

    members: tuple[np.ndarray, ...]

    def __len__(self) -> int:
        return len(self.members)

    def group_of(self, n_members: int) -> np.ndarray:
        """Each member's group, ``-1`` for one in none, (n_members,)."""
        out = np.full(n_members, -1, dtype=int)
        for g, part in enumerate(self.members):
            out[part] = g
        return out

    @property
    def grouped(self) -> np.ndarray:
        """The member indices in some group, sorted."""
        return np.sort(np.concatenate(self.members)) if self.members else np.zeros(0, dtype=int)


@dataclass(frozen=True)
class SphereGroups(Groups):
    """Groups of cover spheres, each under a ball that contains its members.

    Attributes:
        members: The sphere indices of each group.
        joint: Joint index each group moves with, (g,).
        centre: The bounding ball's centre in its joint frame, (g, 3) [m].
        radius: The bounding ball's radius, (g,) [m].
        checks: ``checks[g, k]``: the group's members are checked against obstacle ``k`` (none
            of them is exempt from it), (g, n_obstacles).
    """

    joint: np.ndarray
    centre: np.ndarray
    radius: np.ndarray
    checks: np.ndarray


@dataclass(frozen=True)
class PairGroups(Groups):
    """Self-collision sphere pairs grouped by the groups of their two links' spheres.

    Attributes:
        members: The indices of each unit's member pairs in the list of sphere pairs.
        spheres: Each unit's two groups of spheres (their indices in the cover).
        joint: The joints the two balls of each unit move with, (u, 2).
        centre: The two balls' centres in their joint frames, (u, 2, 3) [m].
        radius: The two balls' radii, (u, 2) [m].
    """

    spheres: tuple[tuple[np.ndarray, np.ndarray], ...]
    joint: np.ndarray
    centre: np.ndarray
    radius: np.ndarray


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


def pair_clearance(centres_a: Any, centres_b: Any, radii: Any) -> Any:
    """``|c_a - c_b| - (r_a + r_b)`` of two balls, ``radii`` their radii's sum: numeric over the
    last axis (..., 3), or symbolic over the rows of columns or blocks (3, n)."""
    if is_symbolic(centres_a, centres_b):
        return ca.sqrt(ca.sum1((centres_a - centres_b) ** 2)) - radii
    return np.linalg.norm(centres_a - centres_b, axis=-1) - radii


def sphere_pairs(
    links: Sequence[str], sphere_link: np.ndarray, link_pairs: Sequence[tuple[str, str]]
) -> tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray, int]]]:
    """The sphere pairs of the self-collision pairs of links ``link_pairs``: their first and
    second spheres (p,) each, every link pair's pairs ``spheres_a``'s major, and per link pair
    ``(spheres_a, spheres_b, first)`` as :func:`group_pairs` takes them.

    Raises:
        UnknownNameError: For a link not in ``links`` (the covered links, listed).
    """
    pair_a: list[np.ndarray] = [np.zeros(0, dtype=int)]
    pair_b: list[np.ndarray] = [np.zeros(0, dtype=int)]
    spans: list[tuple[np.ndarray, np.ndarray, int]] = []
    for a, b in link_pairs:
        for name in (a, b):
            if name not in links:
                raise UnknownNameError("covered link", name, list(links))
        spheres_a, spheres_b = (np.flatnonzero(np.asarray(sphere_link) == links.index(n)) for n in (a, b))
        spans.append((spheres_a, spheres_b, sum(len(v) for v in pair_a)))
        pair_a.append(np.repeat(spheres_a, len(spheres_b)))
        pair_b.append(np.tile(spheres_b, len(spheres_a)))
    return np.concatenate(pair_a).astype(int), np.concatenate(pair_b).astype(int), spans


def group_pairs(
    links: Sequence[tuple[np.ndarray, np.ndarray, int]],
    sphere_joint: np.ndarray,
    sphere_center: np.ndarray,
    sphere_radius: np.ndarray,
) -> PairGroups:
    """Group the sphere pairs of every pair of links ``(spheres_a, spheres_b, first)`` that
    holds more than :data:`GROUP_FROM` sphere pairs; that link pair's sphere pairs are numbered
    from ``first``, ``spheres_a``'s major (pair ``first + i * len(spheres_b) + j``). Each link's
    spheres are split as :func:`group_spheres` splits them; each two parts make a unit."""
    members: list[np.ndarray] = []
    spheres: list[tuple[np.ndarray, np.ndarray]] = []
    joints, centres, radii = [], [], []
    for spheres_a, spheres_b, first in links:
        if len(spheres_a) * len(spheres_b) <= GROUP_FROM:
            continue
        joint_a, joint_b = (int(sphere_joint[s[0]]) for s in (spheres_a, spheres_b))
        assert np.all(sphere_joint[spheres_a] == joint_a) and np.all(sphere_joint[spheres_b] == joint_b)
        parts_a, parts_b = (_split(np.arange(len(s)), sphere_center[s]) for s in (spheres_a, spheres_b))
        for part_a in parts_a:
            for part_b in parts_b:
                members.append((first + part_a[:, None] * len(spheres_b) + part_b[None, :]).ravel())
                spheres.append((spheres_a[part_a], spheres_b[part_b]))
                balls = [bounding_ball(sphere_center[s[p]], sphere_radius[s[p]]) for s, p in
                         ((spheres_a, part_a), (spheres_b, part_b))]  # fmt: skip
                joints.append([joint_a, joint_b])
                centres.append([balls[0][0], balls[1][0]])
                radii.append([balls[0][1], balls[1][1]])
    return PairGroups(
        tuple(members),
        tuple(spheres),
        np.asarray(joints, dtype=int).reshape(-1, 2),
        np.asarray(centres, dtype=float).reshape(-1, 2, 3),
        np.asarray(radii, dtype=float).reshape(-1, 2),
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
    members: Callable[[int], tuple[ca.Function, list[ca.DM]]],
    slots: Sequence[Sequence[int]],
) -> ca.Function:
    """:func:`group_rule` for every group as one function ``(placements (3, 4 J), *rest) ->
    (2, g)``, whose generated code runs each group's members only when its ball is near:
    ``balls(*inputs)`` gives the balls' margins (g,) from SX inputs; ``members(g)`` is
    ``(near, tables)``, group ``g``'s ``[least; sum of squared violations]`` being
    ``near(*placements, *tables, *rest)``, ``placements`` its joints' placements (3, 4) at
    column blocks ``slots[g]`` of the first input. Groups that share ``near`` share its code
    (one function and one switch; each group's tables are constants handed in)."""
    sx_in = [ca.SX.sym(f"{name}_in{i}", *shape) for i, shape in enumerate(shapes)]
    balls_f = ca.Function(f"{name}_balls", sx_in, [balls(*sx_in)], {"cse": True})
    mx_in = [ca.MX.sym(f"{name}_in{i}", *shape) for i, shape in enumerate(shapes)]
    margins = balls_f(*mx_in)
    switches: dict[str, ca.Function] = {}
    columns = []
    for g, slot in enumerate(slots):
        near, tables = members(g)
        if near.name() not in switches:
            switches[near.name()] = _switch(f"{name}_switch{len(switches)}", near)
        args: list[Any] = [margins[g] < EXACT_BELOW, margins[g], *[mx_in[0][:, 4 * j : 4 * j + 4] for j in slot]]
        columns.append(switches[near.name()].call([*args, *tables, *mx_in[1:]])[0])
    return ca.Function(name, mx_in, [ca.horzcat(*columns)])


def _switch(name: str, near: ca.Function) -> ca.Function:
    """``(near?, margin, *inputs) -> near(*inputs)`` if ``near?`` else ``[margin; 0]``: a switch
    of two functions of explicit inputs (the ball's margin is handed in, not recomputed inside
    the branch, as an if_else of expressions would)."""
    margin = ca.MX.sym(f"{name}_margin")
    inputs = [ca.MX.sym(f"{name}_in{i}", *near.size_in(i)) for i in range(near.n_in())]
    members = ca.Function(f"{name}_near", [margin, *inputs], [near.call(inputs)[0]])
    far = ca.Function(f"{name}_far", [margin, *inputs], [ca.vertcat(margin, 0.0)])
    return ca.Function.if_else(name, members, far)


def table(sphere_center: np.ndarray, sphere_radius: np.ndarray, spheres: np.ndarray) -> list[ca.DM]:
    """The centres (3, LEAF) and radii (1, LEAF) of ``spheres`` as a group's constant table,
    padded to :data:`LEAF` with balls of radius -1 km (whose margins are neither least nor
    violated)."""
    pad = LEAF - len(spheres)
    centres = np.vstack([sphere_center[spheres], np.repeat(sphere_center[spheres[:1]], pad, axis=0)])
    radii = np.concatenate([sphere_radius[spheres], np.full(pad, -1000.0)])
    return [ca.DM(centres.T), ca.DM(radii[None, :])]


class SymbolicRule:
    """The rule in symbolic form for a set of groups whose balls move with some joints: a
    subclass gives :meth:`balls` and :meth:`members`.

    Args:
        name: The generated function's name.
        joints: The joint of each group's balls, (g, n_placements).
    """

    def __init__(self, name: str, joints: np.ndarray) -> None:
        self.name = name
        self.n_groups = joints.shape[0]
        self.joints = np.unique(joints).tolist()
        self.slots = [[self.joints.index(int(j)) for j in row] for row in joints]
        self.function: ca.Function | None = None

    def margins(self, placements: list[tuple[Any, Any]], rest: list[Any], recorder: Any) -> ca.SX:
        """Every group's ``[least margin; sum of squared violations]`` (2, g) from the world
        placements of all joints and the further inputs ``rest``; with a ``recorder``
        (:class:`~softprio_qp.symbolic_qp.SymbolicQP`) one call of :func:`groups_function`."""
        if not self.n_groups:
            return ca.SX(2, 0)
        inputs = [ca.horzcat(*[ca.horzcat(*placements[j]) for j in self.joints]), *rest]
        if recorder is None:
            balls = self.balls(*inputs)
            columns = []
            for g, slot in enumerate(self.slots):
                near, tables = self.members(g)
                placements_g = [inputs[0][:, 4 * j : 4 * j + 4] for j in slot]
                columns.append(group_rule(balls[g], near.call([*placements_g, *tables, *inputs[1:]])[0]))
            return cast("ca.SX", ca.horzcat(*columns))
        if self.function is None:
            shapes = [v.shape for v in inputs]
            self.function = groups_function(self.name, shapes, self.balls, self.members, self.slots)
        return cast("ca.SX", recorder.call(self.function, None, inputs)[0])

    def placement(self, placements: Any, g: int, i: int = 0) -> tuple[Any, Any]:
        """The rotation and origin of group ``g``'s ``i``-th joint from the group joints'
        placements (3, 4 J)."""
        j = self.slots[g][i]
        return placements[:, 4 * j : 4 * j + 3], placements[:, 4 * j + 3]

    def balls(self, placements: Any, *rest: Any) -> Any:
        """The groups' balls' margins (g,)."""
        raise NotImplementedError

    def members(self, g: int) -> tuple[ca.Function, list[ca.DM]]:
        """``(near, tables)``: group ``g``'s members' ``[least margin; sum of squared
        violations]`` (2,) is ``near(*placements, *tables, *rest)``."""
        raise NotImplementedError


class SymbolicGroups(SymbolicRule):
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
        super().__init__("softprio_cover_groups", groups.joint.reshape(-1, 1))
        self.groups = groups
        self.sphere_center, self.sphere_radius = sphere_center, sphere_radius
        self.bounds = np.cumsum([0, *param_sizes]).tolist()
        self.nearest, self.penalty = nearest, penalty
        self._nears: dict[tuple[int, ...], ca.Function] = {}

    def obstacle_margins(
        self, placements: list[tuple[Any, Any]], obstacle_params: list[Any], t: Any, recorder: Any
    ) -> ca.SX:
        """:meth:`SymbolicRule.margins` against the obstacles of parameters ``obstacle_params``
        at time ``t``."""
        return self.margins(placements, [ca.vertcat(*[ca.vec(v) for v in obstacle_params]), ca.SX(t)], recorder)

    def _split(self, params: Any) -> list[Any]:
        """Each obstacle's parameters from their concatenation."""
        return [params[a:b] for a, b in zip(self.bounds[:-1], self.bounds[1:])]

    def balls(self, placements: Any, params: Any, t: Any) -> Any:
        """The groups' bounding balls' margins (g,) from the group joints' placements (3, 4 J)."""
        per_obstacle = self._split(params)
        margins = []
        for g in range(len(self.groups)):
            rotation, origin = self.placement(placements, g)
            centre = origin + rotation @ ca.DM(self.groups.centre[g])
            kept = np.flatnonzero(self.groups.checks[g]).tolist()
            margins.append(self.nearest(centre, kept, per_obstacle, t) - float(self.groups.radius[g]))
        return ca.vertcat(*margins)

    def members(self, g: int) -> tuple[ca.Function, list[ca.DM]]:
        """Group ``g``'s members: one sphere's margin written once per set of obstacles, mapped
        over the group's :func:`table`, so the C holds a loop and a table instead of every
        sphere unrolled."""
        kept = tuple(np.flatnonzero(self.groups.checks[g]).tolist())
        return self._near(kept), table(self.sphere_center, self.sphere_radius, self.groups.members[g])

    def _near(self, kept: tuple[int, ...]) -> ca.Function:
        """``(placement (3, 4), centres (3, LEAF), radii (1, LEAF), params, t) -> [least;
        penalty]`` of :data:`LEAF` spheres against the obstacles ``kept``."""
        if kept not in self._nears:
            placement, centre, radius = ca.SX.sym("placement", 3, 4), ca.SX.sym("centre", 3), ca.SX.sym("radius")
            params, t = ca.SX.sym("params", self.bounds[-1]), ca.SX.sym("t")
            point = placement[:, 3] + placement[:, :3] @ centre
            margin = self.nearest(point, list(kept), self._split(params), t) - radius
            name = f"softprio_cover_sphere{len(self._nears)}"
            one = ca.Function(name, [placement, centre, radius, params, t], [margin], {"cse": True})
            mapped = one.map(f"{name}_map", "serial", LEAF, [0, 3, 4], [])
            inputs = [ca.MX.sym(f"{name}_in{i}", *mapped.size_in(i)) for i in range(mapped.n_in())]
            margins = mapped.call(inputs)[0]
            least = ca.vertcat(ca.mmin(margins), self.penalty(margins.T))
            self._nears[kept] = ca.Function(f"{name}_near", inputs, [least])
        return self._nears[kept]


class SymbolicPairs(SymbolicRule):
    """The rule in symbolic form for one cover's self-collision units (:func:`group_pairs`).

    Args:
        pairs: The units.
        sphere_center: The cover spheres' centres in their joint frames (s, 3) [m].
        sphere_radius: Their radii (s,) [m].
        penalty: The sum of squared violations of a column of margins.
    """

    def __init__(
        self,
        pairs: PairGroups,
        sphere_center: np.ndarray,
        sphere_radius: np.ndarray,
        penalty: Callable[[Any], Any],
    ) -> None:
        super().__init__("softprio_cover_pairs", pairs.joint)
        self.pairs = pairs
        self.sphere_center, self.sphere_radius = sphere_center, sphere_radius
        self.penalty = penalty
        self._near_function: ca.Function | None = None

    def balls(self, placements: Any) -> Any:
        """The units' clearances ``|C_a - C_b| - R_a - R_b`` (u,)."""
        margins = []
        for g in range(len(self.pairs)):
            ends = []
            for i in range(2):
                rotation, origin = self.placement(placements, g, i)
                ends.append(origin + rotation @ ca.DM(self.pairs.centre[g, i]))
            margins.append(pair_clearance(ends[0], ends[1], float(self.pairs.radius[g].sum())))
        return ca.vertcat(*margins)

    def members(self, g: int) -> tuple[ca.Function, list[ca.DM]]:
        """Unit ``g``'s member pairs: each group's :func:`table` placed in the world, then one
        sphere's clearances to the other group's mapped over the first group, so the C holds two
        small tables and a loop instead of every pair unrolled."""
        spheres_a, spheres_b = self.pairs.spheres[g]
        tables = table(self.sphere_center, self.sphere_radius, spheres_a)
        return self._near(), tables + table(self.sphere_center, self.sphere_radius, spheres_b)

    def _near(self) -> ca.Function:
        """``(placement_a, placement_b (3, 4), centres_a (3, LEAF), radii_a (1, LEAF), centres_b,
        radii_b) -> [least; penalty]`` of the :data:`LEAF` x :data:`LEAF` sphere pairs."""
        if self._near_function is None:
            placement, point = ca.SX.sym("placement", 3, 4), ca.SX.sym("point", 3)
            placed = placement[:, 3] + placement[:, :3] @ point
            place = ca.Function("softprio_cover_place", [placement, point], [placed])
            place_map = place.map("softprio_cover_place_map", "serial", LEAF, [0], [])
            centre, radius = ca.SX.sym("centre", 3), ca.SX.sym("radius")
            others, radii = ca.SX.sym("others", 3, LEAF), ca.SX.sym("radii", 1, LEAF)
            gaps = pair_clearance(ca.repmat(centre, 1, LEAF), others, radius + radii)
            one = ca.Function("softprio_cover_pair", [centre, radius, others, radii], [gaps], {"cse": True})
            pair_map = one.map("softprio_cover_pair_map", "serial", LEAF, [2, 3], [])
            pa, pb = ca.MX.sym("placement_a", 3, 4), ca.MX.sym("placement_b", 3, 4)
            ca_, ra, cb, rb = (ca.MX.sym(f"table{i}", rows, LEAF) for i, rows in enumerate((3, 1, 3, 1)))
            margins = pair_map(place_map(pa, ca_), ra, place_map(pb, cb), rb)
            least = ca.vertcat(ca.mmin(margins), self.penalty(margins.T))
            self._near_function = ca.Function("softprio_cover_pairs_near", [pa, pb, ca_, ra, cb, rb], [least])
        return self._near_function
