"""The constraints a rollout is checked against: names, scales, margins in both forms.

A *margin* is ``>= 0`` when the constraint holds: the distance of a joint angle to its range
bound [rad], the slack of a joint speed [rad/s] or torque [N.m] under its limit, the signed
clearance of a cover sphere to the nearest obstacle [m]. :class:`Limits` gives every margin in
a numeric form (NumPy, vectorised over states) and a symbolic one (CasADi, one state); the
small formulas are written once with :func:`minimum` and :func:`absolute`, which serve both.
:func:`first_failure` is the one rule that decides which failure of a rollout is reported.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, cast

import casadi as ca
import numpy as np

from .forms import is_symbolic
from .obstacles import HalfSpace, Obstacle
from .robots import Robot
from .sphere_groups import (
    SymbolicGroups,
    SymbolicPairs,
    group_pairs,
    group_spheres,
    numeric_rule,
    pair_clearance,
    sphere_pairs,
)
from .symbolic_qp import SymbolicQP

#: Constraints a scenario may enforce; each has a per-rollout worst margin (>= 0 satisfied).
CONSTRAINTS = ("collision", "joint-limit", "torque-limit", "velocity-limit")
#: Reasons a rollout can be infeasible: a violated constraint or a failure of the loop (a
#: contact that cannot hold is a fall).
REASONS = CONSTRAINTS + ("diverged", "qp-failed", "fall")
#: Margin scales: a violation of one scale unit counts as one (m, rad, N.m, rad/s).
SCALES = {"collision": 0.01, "joint-limit": 0.1, "torque-limit": 1.0, "velocity-limit": 0.1}
#: Which failure is reported when several happen at the same step: a violated constraint
#: before a failed QP before a fall before divergence.
REASON_ORDER = ("torque-limit", "joint-limit", "velocity-limit", "collision", "qp-failed", "fall", "diverged")
#: Stands for an infinite limit inside compiled code.
BIG = 1e300


def first_failure(events: Iterable[tuple[Any, ...]]) -> tuple[Any, ...] | None:
    """The event ``(index, reason, ...)`` that comes first: lowest index, ties by :data:`REASON_ORDER`.

    Indices count states (a torque violation of step ``k`` is at ``k + 1``, a failed QP or a
    divergence of step ``k`` at ``k``). Events with a negative index did not happen.
    """
    happened = [e for e in events if e[0] >= 0]
    if not happened:
        return None
    return min(happened, key=lambda e: (e[0], REASON_ORDER.index(e[1])))


def minimum(a: Any, b: Any) -> Any:
    """Element-wise minimum of NumPy arrays or CasADi expressions."""
    return ca.fmin(a, b) if is_symbolic(a, b) else np.minimum(a, b)


def absolute(a: Any) -> Any:
    """Element-wise absolute value of a NumPy array or a CasADi expression."""
    return ca.fabs(a) if is_symbolic(a) else np.abs(a)


def squared_violation(margins: Any) -> Any:
    """``sum_i min(margin_i, 0)^2``: per row of a NumPy array (non-finite margins count as
    satisfied), or of a symbolic column."""
    if is_symbolic(margins):
        return ca.sumsqr(ca.fmin(margins, 0))
    below = np.minimum(margins, 0.0)
    total = np.einsum("ij,ij->i", below, below)
    odd = ~np.isfinite(total)  # a row with a -inf or NaN margin: those count as satisfied
    if odd.any():
        rows = np.minimum(np.where(np.isfinite(margins[odd]), margins[odd], 0.0), 0.0)
        total[odd] = np.einsum("ij,ij->i", rows, rows)
    return total


def worst(margins: Any) -> Any:
    """The smallest margin: per row of a NumPy array, or of a symbolic column."""
    return ca.mmin(margins) if is_symbolic(margins) else margins.min(axis=-1)


class Limits:
    """The margins of a robot's limits and of its collision cover against obstacles.

    The collision margin covers the obstacles and, for the given pairs of links, the robot's
    own body: the clearance of two cover spheres is ``|c_a - c_b| - r_a - r_b`` (a lower bound of
    the links' distance, as against an obstacle).

    A cover sphere whose clearance to a half-space is the same in every configuration is not
    checked against it (:func:`invariant_clearances`): a link turned only about the floor's
    normal by the joints below it (a UR5's shoulder on the floor it is bolted to) touches that
    floor in every motion or in none, so the margin would say nothing of the motion.

    Args:
        robot: The robot (ranges, speed and effort limits, cover spheres).
        obstacles: The obstacles of the scenario.
        self_collision: Pairs of link names (as in ``robot.cover.capsules``) whose covers must
            not overlap.

    Raises:
        UnknownNameError: For a link with no cover (listing the covered links).
    """

    def __init__(
        self, robot: Robot, obstacles: Sequence[Obstacle] = (), self_collision: Sequence[tuple[str, str]] = ()
    ) -> None:
        self.robot = robot
        self.obstacles = list(obstacles)
        self.bounded = np.flatnonzero(robot.bounded)
        self.bounded_q = robot.angle_q_index[robot.bounded]
        self.lower = robot.lower[robot.bounded]
        self.upper = robot.upper[robot.bounded]
        self.effort = np.asarray(robot.effort_limit, dtype=float)
        self.velocity_limit = np.asarray(robot.velocity_limit, dtype=float)
        cover = robot.cover
        self.cover_joints = [int(j) for j in cover.joints]
        self._sphere_slot = np.searchsorted(self.cover_joints, cover.sphere_joint)
        self._sphere_center_h = np.hstack([cover.sphere_center, np.ones((len(cover.sphere_center), 1))])
        self.sphere_radius = np.asarray(cover.sphere_radius, dtype=float)
        #: Sphere indices of the self-collision pairs, (p,) each.
        self.pair_a, self.pair_b, link_pairs = sphere_pairs(
            [c.link for c in cover.capsules], cover.sphere_link, self_collision
        )
        self.self_collision = [tuple(p) for p in self_collision]
        #: ``exempt[s, k]``: sphere ``s`` is not checked against obstacle ``k`` (its clearance to it
        #: does not depend on the configuration), (s, n_obstacles).
        self.exempt = invariant_clearances(robot, self.obstacles)
        #: The spheres of a link fitted to its meshes, grouped under bounding balls
        #: (:mod:`~softprio_qp.sphere_groups`: a group far from every obstacle stands for them).
        self.groups = group_spheres(cover.sphere_joint, cover.sphere_center, self.sphere_radius, self.exempt)
        self._group_slot = np.searchsorted(self.cover_joints, self.groups.joint)
        self._group_center_h = np.hstack([self.groups.centre, np.ones((len(self.groups), 1))])
        self._group_of = self.groups.group_of(len(self.sphere_radius))
        self._symbolic_groups = SymbolicGroups(
            self.groups,
            cover.sphere_center,
            self.sphere_radius,
            [len(o.parameters()) for o in self.obstacles],
            self._symbolic_nearest,
            squared_violation,
        )
        #: The self-collision pairs of a fitted link, grouped by the groups of the two links'
        #: spheres (a unit of two balls far apart stands for its member pairs).
        self.pair_groups = group_pairs(link_pairs, cover.sphere_joint, cover.sphere_center, self.sphere_radius)
        self._pair_slot = np.searchsorted(self.cover_joints, self.pair_groups.joint)
        self._pair_center_h = np.concatenate([self.pair_groups.centre, np.ones((len(self.pair_groups), 2, 1))], axis=2)
        self._pair_group_of = self.pair_groups.group_of(len(self.pair_a))
        self._symbolic_pairs = SymbolicPairs(
            self.pair_groups, cover.sphere_center, self.sphere_radius, squared_violation
        )

    @property
    def grouped(self) -> bool:
        """Whether some margins are grouped (:mod:`~softprio_qp.sphere_groups`): a worst collision
        margin of :data:`~softprio_qp.sphere_groups.EXACT_BELOW` or more is then a lower bound."""
        return len(self.groups) + len(self.pair_groups) > 0

    @property
    def group_joints(self) -> list[int]:
        """The joints the groups' balls move with."""
        return [int(j) for j in np.unique(np.concatenate([self.groups.joint, self.pair_groups.joint.ravel()]))]

    @property
    def checks_collision(self) -> bool:
        """Whether there is anything to collide with (obstacles or self-collision pairs)."""
        return bool(self.obstacles) or len(self.pair_a) > 0

    def clearance_links(self, index: int) -> tuple[str, str | None]:
        """The link of clearance ``index`` (of :meth:`clearances`) and the other link of a
        self-collision pair (``None`` for an obstacle clearance)."""
        cover, s = self.robot.cover, len(self.sphere_radius)
        link = cover.sphere_link
        if index < s:
            return cover.capsules[link[index]].link, None
        k = index - s
        return cover.capsules[link[self.pair_a[k]]].link, cover.capsules[link[self.pair_b[k]]].link

    def nearest_obstacle(self, placements: np.ndarray, index: int, t: float | None = None) -> str:
        """Name of the obstacle nearest to cover sphere ``index`` (of :meth:`clearances`) at one
        state's placements, at time ``t`` [s]."""
        centre = self.sphere_centres(placements)[index]
        gaps = [
            np.inf
            if self.exempt[index, k]
            else float(obstacle.signed_distance_at(centre[None, :], None if t is None else [t])[0])
            for k, obstacle in enumerate(self.obstacles)
        ]
        return self.obstacles[int(np.argmin(gaps))].name

    def describe_clearance(self, index: int) -> str:
        """What clearance ``index`` is between, e.g. ``"l_hand and chest"``."""
        link, other = self.clearance_links(index)
        return f"{link} and {other or 'an obstacle'}"

    # -- one definition for both forms ------------------------------------------------------
    def joint(self, angles: Any) -> Any:
        """Distance of each bounded joint angle to its range [rad]: (k, nb) or a column (nb,)."""
        lower, upper = (ca.DM(v) for v in (self.lower, self.upper)) if is_symbolic(angles) else (self.lower, self.upper)
        return minimum(angles - lower, upper - angles)

    def velocity(self, qd: Any) -> Any:
        """Speed slack of each joint [rad/s]."""
        limit = ca.DM(np.minimum(self.velocity_limit, BIG)) if is_symbolic(qd) else self.velocity_limit
        return limit - absolute(qd)

    def torque(self, u: Any) -> Any:
        """Effort slack of each joint [N.m]."""
        limit = ca.DM(np.minimum(self.effort, BIG)) if is_symbolic(u) else self.effort
        return limit - absolute(u)

    # -- the cover against the obstacles: numeric ---------------------------------------------
    def sphere_centres(self, placements: np.ndarray) -> np.ndarray:
        """World centres (..., s, 3) [m] of the cover spheres from the homogeneous placements of
        the cover joints (..., J, 4, 4)."""
        per_sphere = placements[..., self._sphere_slot, :3, :]  # (..., s, 3, 4)
        return cast("np.ndarray", np.einsum("...sij,sj->...si", per_sphere, self._sphere_center_h))

    def clearances(self, placements: np.ndarray, times: Any = None) -> np.ndarray:
        """Signed distance of every cover sphere to the nearest obstacle (..., s), then of every
        self-collision sphere pair (..., p) [m]; ``times`` [s] (broadcast to the placements'
        leading shape) place the moving obstacles. A group of spheres whose bounding ball is
        :data:`~softprio_qp.sphere_groups.EXACT_BELOW` or more from every obstacle gives its
        members the ball's margin, and a unit of grouped pairs that far apart its member pairs
        (:mod:`~softprio_qp.sphere_groups`)."""
        if times is not None:
            times = np.asarray(times, dtype=float).reshape(np.shape(times) + (1,))  # over the spheres
        centres = None if len(self.groups) else self.sphere_centres(placements)
        if centres is None:
            clear = self._grouped_clearances(placements, times)
        else:
            clear = self._nearest(centres, times, self.exempt) - self.sphere_radius
        if not len(self.pair_a):
            return clear
        if len(self.pair_groups):
            return np.concatenate([clear, self._grouped_pairs(placements)], axis=-1)
        centres = self.sphere_centres(placements) if centres is None else centres
        every = np.arange(len(self.pair_a))
        own = self._pair_clearances(centres[..., self.pair_a, :], centres[..., self.pair_b, :], every)
        return np.concatenate([clear, own], axis=-1)

    def _pair_clearances(self, centres_a: np.ndarray, centres_b: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        """The clearances (..., k) of the self-collision pairs ``pairs`` (k,) from the world
        centres of their first and of their second spheres (..., k, 3)."""
        radii = self.sphere_radius[self.pair_a[pairs]] + self.sphere_radius[self.pair_b[pairs]]
        return cast("np.ndarray", pair_clearance(centres_a, centres_b, radii))

    def _grouped_pairs(self, placements: np.ndarray) -> np.ndarray:
        """The self-collision pairs' clearances (..., p) by the groups' rule."""
        units = placements[..., self._pair_slot, :3, :]  # (..., u, 2, 3, 4)
        balls = np.einsum("...uvij,uvj->...uvi", units, self._pair_center_h)
        unit = pair_clearance(balls[..., 0, :], balls[..., 1, :], self.pair_groups.radius.sum(axis=1))

        def measure(need: np.ndarray) -> np.ndarray:
            ends_a, ends_b = (self._centres_of(placements, side[need]) for side in (self.pair_a, self.pair_b))
            return self._pair_clearances(ends_a, ends_b, need)

        return numeric_rule(unit, self._pair_group_of, measure)

    def _grouped_clearances(self, placements: np.ndarray, times: Any) -> np.ndarray:
        """The spheres' margins (..., s) by the groups' rule: only the members of a group whose
        ball is near in some state are measured one by one."""
        balls = np.einsum("...gij,gj->...gi", placements[..., self._group_slot, :3, :], self._group_center_h)
        ball = self._nearest(balls, times, ~self.groups.checks) - self.groups.radius  # (..., g)

        def measure(need: np.ndarray) -> np.ndarray:
            centres = self._centres_of(placements, need)
            return cast("np.ndarray", self._nearest(centres, times, self.exempt[need]) - self.sphere_radius[need])

        return numeric_rule(ball, self._group_of, measure)

    def _centres_of(self, placements: np.ndarray, spheres: np.ndarray) -> np.ndarray:
        """World centres (..., k, 3) of the cover spheres ``spheres`` (k,)."""
        per_sphere = placements[..., self._sphere_slot[spheres], :3, :]
        return cast("np.ndarray", np.einsum("...sij,sj->...si", per_sphere, self._sphere_center_h[spheres]))

    def _nearest(self, centres: np.ndarray, times: Any, exempt: np.ndarray) -> np.ndarray:
        """Signed distance of centres (..., n, 3) to the nearest obstacle, leaving out obstacle
        ``k`` for centre ``i`` where ``exempt[i, k]`` (``inf`` when none is left)."""
        distance = np.full(centres.shape[:-1], np.inf)
        for k, obstacle in enumerate(self.obstacles):
            to_obstacle = obstacle.signed_distance_at(centres, times)
            if exempt[:, k].any():
                to_obstacle = np.where(exempt[:, k], np.inf, to_obstacle)
            distance = np.minimum(distance, to_obstacle)
        return distance

    # -- ... and symbolic ---------------------------------------------------------------------
    def symbolic_clearances(
        self,
        placements: list[tuple[ca.SX, ca.SX]],
        obstacle_params: list[ca.SX],
        t: Any = 0.0,
        recorder: SymbolicQP | None = None,
    ) -> tuple[ca.SX, ca.SX]:
        """The clearances of :meth:`clearances`, symbolic, from the world placements of all
        joints (index 0 the universe) and each obstacle's parameter vector, the moving obstacles
        placed at time ``t`` [s].

        Returns:
            ``(margins, groups)``: the margins of the ungrouped cover spheres and self-collision
            pairs [m], and per group of spheres, then per unit of grouped pairs, ``[least
            margin; sum of squared violations]`` (2, g + u). With a ``recorder``, the groups and
            the units are a call each recorded on it
            (:func:`~softprio_qp.sphere_groups.groups_function`: a far group's members are
            skipped in the generated code); without, the same rule inline.
        """
        grouped = set(self.groups.grouped.tolist())
        clear: list[Any] = []
        centres = [self._symbolic_centre(placements, s) for s in range(len(self.sphere_radius))]
        for s, centre in enumerate(centres):
            if s in grouped:
                continue
            kept = [k for k in range(len(self.obstacles)) if not self.exempt[s, k]]
            distance = self._symbolic_nearest(centre, kept, obstacle_params, t)
            clear.append(ca.SX(BIG) if distance is None else distance - float(self.sphere_radius[s]))
        paired = set(self.pair_groups.grouped.tolist())
        for k, (a, b) in enumerate(zip(self.pair_a, self.pair_b)):
            if k in paired:
                continue
            clear.append(pair_clearance(centres[a], centres[b], float(self.sphere_radius[a] + self.sphere_radius[b])))
        groups = self._symbolic_groups.obstacle_margins(placements, obstacle_params, t, recorder)
        pairs = self._symbolic_pairs.margins(placements, [], recorder)
        return ca.vertcat(*clear), ca.horzcat(groups, pairs)

    def _symbolic_centre(self, placements: list[tuple[ca.SX, ca.SX]], s: int) -> ca.SX:
        """The world centre of cover sphere ``s``."""
        rotation, origin = placements[int(self.robot.cover.sphere_joint[s])]
        return origin + rotation @ ca.DM(self.robot.cover.sphere_center[s])

    def _symbolic_nearest(self, point: ca.SX, kept: Sequence[int], obstacle_params: list[Any], t: Any) -> Any:
        """The signed distance of ``point`` to the nearest of the obstacles ``kept`` (``None``
        for none), ``obstacle_params`` the parameters of every obstacle."""
        distance: Any = None
        for k in kept:
            value = self.obstacles[k].symbolic_signed_distance_at(point, obstacle_params[k], t)
            distance = value if distance is None else ca.fmin(distance, value)
        return distance


#: Configurations sampled to find the clearances that do not depend on the configuration.
INVARIANCE_SAMPLES = 16


def invariant_clearances(robot: Robot, obstacles: Sequence[Obstacle]) -> np.ndarray:
    """``exempt[s, k]``: the height of cover sphere ``s`` above half-space ``k`` is the same in
    every configuration (within 1e-9 m over :data:`INVARIANCE_SAMPLES` seeded random ones and
    the neutral one): the joints that carry the sphere only turn it about the half-space's
    normal. Boxes are never exempt. Shape (s, n_obstacles)."""
    import pinocchio as pin

    cover = robot.cover
    exempt = np.zeros((len(cover.sphere_radius), len(obstacles)), dtype=bool)
    planes = [k for k, o in enumerate(obstacles) if isinstance(o, HalfSpace)]
    if not planes or not len(cover.sphere_radius):
        return exempt
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(0)
    low = np.where(robot.bounded, robot.lower, -np.pi)
    high = np.where(robot.bounded, robot.upper, np.pi)
    centres = []
    for angles in [np.zeros(robot.nv), *rng.uniform(low, high, (INVARIANCE_SAMPLES, robot.nv))]:
        pin.forwardKinematics(model, data, robot.configuration(angles))
        centres.append([data.oMi[int(j)].act(c) for j, c in zip(cover.sphere_joint, cover.sphere_center)])
    points = np.asarray(centres)  # (samples, s, 3)
    for k in planes:
        heights = points @ obstacles[k].normal  # type: ignore[attr-defined]
        exempt[:, k] = np.ptp(heights, axis=0) <= 1e-9
    return exempt


class ConstraintLog:
    """Per-state margins of a rollout, filled block by block from its logs (numeric form).

    Args:
        limits: The robot's limits and the obstacles.
        enforced: Constraints whose first violation is looked for.
        times: Times of the control steps [s].
        n_steps: Steps of the horizon.
    """

    def __init__(self, limits: Limits, enforced: Sequence[str], times: np.ndarray, n_steps: int) -> None:
        self.limits = limits
        self.enforced = frozenset(enforced)
        self.joint = np.full(n_steps + 1, np.inf)  # per state [rad]
        self.velocity = np.full(n_steps + 1, np.inf)  # per state [rad/s]
        self.clearance = np.full(n_steps + 1, np.inf)  # per state [m]
        self.torque = np.full(n_steps, np.inf)  # per step [N.m]
        # per state (step for torques): sum over joints / spheres of min(margin, 0)^2
        self.squared = {name: np.zeros(n_steps + 1) for name in ("collision", "joint-limit", "velocity-limit")}
        self.squared["torque-limit"] = np.zeros(n_steps)
        self.first: tuple[int, str, str] | None = None
        self._times = np.asarray(times)
        self._dt = float(times[1] - times[0]) if len(times) > 1 else 0.0

    def check(self, k0: int, k1: int, q: np.ndarray, qd: np.ndarray, u: np.ndarray, placements: np.ndarray) -> None:
        """Margins of states ``k0..k1`` and torques ``k0..k1-1``; remember the first violation."""
        limits = self.limits
        states = slice(k0, k1 + 1)
        if len(limits.bounded_q):
            joint = limits.joint(q[states][:, limits.bounded_q])
            self.joint[states] = worst(joint)
            self.squared["joint-limit"][states] = squared_violation(joint)
        velocity = limits.velocity(qd[states])
        self.velocity[states] = worst(velocity)
        self.squared["velocity-limit"][states] = squared_violation(velocity)
        if limits.checks_collision:
            clearance = limits.clearances(placements[states], np.arange(k0, k1 + 1) * self._dt)
            self.clearance[states] = worst(clearance)
            self.squared["collision"][states] = squared_violation(clearance)
        if k1 > k0:
            torque = limits.torque(u[k0:k1])
            self.torque[k0:k1] = worst(torque)
            self.squared["torque-limit"][k0:k1] = squared_violation(torque)
        if self.first is None:
            self._find_first(k0, k1, q, qd, u, placements)

    def _find_first(
        self, k0: int, k1: int, q: np.ndarray, qd: np.ndarray, u: np.ndarray, placements: np.ndarray
    ) -> None:
        limits, robot = self.limits, self.limits.robot
        found: list[tuple[int, str, str]] = []

        def first_negative(values: np.ndarray, offset: int) -> int | None:
            bad = np.flatnonzero(values < 0.0)
            return int(bad[0]) + offset if len(bad) else None

        if "torque-limit" in self.enforced and k1 > k0:
            i = first_negative(self.torque[k0:k1], k0)
            if i is not None:
                j = int(np.argmin(limits.torque(u[i])))
                text = (
                    f"{robot.joint_names[j]} torque {u[i, j]:.3g} N.m exceeds "
                    f"{limits.effort[j]:g} N.m at t = {self._times[i]:.2f} s"
                )
                found.append((i + 1, "torque-limit", text))
        for name, values in (
            ("joint-limit", self.joint),
            ("velocity-limit", self.velocity),
            ("collision", self.clearance),
        ):
            if name not in self.enforced:
                continue
            i = first_negative(values[k0 : k1 + 1], k0)
            if i is None:
                continue
            t = i * self._dt
            if name == "collision":
                per_sphere = limits.clearances(placements[i], t)
                index = int(np.argmin(per_sphere))
                link, other = limits.clearance_links(index)
                depth = f"{-values[i] * 1000:.1f} mm at t = {t:.2f} s"
                if other is None:
                    text = f"{link} penetrates the {limits.nearest_obstacle(placements[i], index, t)} by {depth}"
                else:
                    text = f"the covers of {link} and {other} overlap by {depth}"
            elif name == "joint-limit":
                angles = q[i, limits.bounded_q]
                j = int(np.argmin(limits.joint(angles)))
                joint = int(limits.bounded[j])
                text = (
                    f"{robot.joint_names[joint]} at {angles[j]:.3f} rad is outside "
                    f"[{limits.lower[j]:.3f}, {limits.upper[j]:.3f}] at t = {t:.2f} s"
                )
            else:
                j = int(np.argmin(limits.velocity(qd[i])))
                text = (
                    f"{robot.joint_names[j]} moves at {abs(qd[i, j]):.3g} rad/s, above its limit "
                    f"{limits.velocity_limit[j]:.3g} rad/s at t = {t:.2f} s"
                )
            found.append((i, name, text))
        first = first_failure(found)
        if first is not None:
            self.first = (int(first[0]), str(first[1]), str(first[2]))

    def violations(self, steps: int) -> dict[str, float]:
        """Sum over states ``0..steps`` (torques ``0..steps-1``) and over joints or cover spheres
        of the squared violations ``min(margin, 0)^2``."""
        return {
            name: float(values[: steps if name == "torque-limit" else steps + 1].sum())
            for name, values in self.squared.items()
        }

    def margins(self, steps: int) -> dict[str, float]:
        """Worst margin of each constraint over states ``0..steps`` and torques ``0..steps-1``."""
        return {
            "collision": float(self.clearance[: steps + 1].min()),
            "joint-limit": float(self.joint[: steps + 1].min()),
            "torque-limit": float(self.torque[:steps].min()) if steps else float("inf"),
            "velocity-limit": float(self.velocity[: steps + 1].min()),
        }
