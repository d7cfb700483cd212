"""Reaching through via points in order: a sequence of targets, each the current one until the
end effector passes within a radius of it (task sequencing)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ConfigurationError, ShapeError
from .reaching import ReachingFitness


@dataclass(frozen=True)
class ViaPointFitness(ReachingFitness):
    """Reach ``goal`` through the via points ``via`` in order, with little effort::

        phi = -1/2 ( sum_t |p_t - g_t| / eps_max + effort / scale )

    as :class:`ReachingFitness`, but ``|p_t - g_t|`` is the distance *still to go*: to the current
    target, then along the remaining legs of the sequence to the goal. The current target is
    the first via point until a state passes within ``pass_radius`` of it, then the next, and
    the goal once every via point is passed. A path that stops short of a via point pays the
    rest of the way over the whole horizon; one that skips a via point never gets credit for the
    goal. The success test (:meth:`completed`) asks for every via point passed, in order.

    Attributes:
        goal: Final goal, shape (3,) [m].
        eps_max, u_max, effort: As for :class:`ReachingFitness`.
        via: Via points in order, shape (k, 3) [m].
        pass_radius: Distance at which a via point counts as passed [m].
    """

    via: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    pass_radius: float = 0.03

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.goal.size != 3:
            raise ShapeError(
                f"a via-point fitness reads the end effector only: goal must have 3 entries, got {self.goal.size}"
            )
        via = np.asarray(self.via, dtype=float)
        if via.ndim != 2 or via.shape[1] != 3 or len(via) == 0 or not np.all(np.isfinite(via)):
            raise ShapeError(f"via must be finite points, shape (k >= 1, 3) [m], got shape {via.shape}")
        object.__setattr__(self, "via", via)
        if not (np.isfinite(self.pass_radius) and self.pass_radius > 0.0):
            raise ConfigurationError(f"pass_radius must be a positive distance [m], got {self.pass_radius}")

    @property
    def targets(self) -> np.ndarray:
        """The via points then the goal, (k + 1, 3) [m]."""
        return np.vstack([self.via, self.goal])

    @property
    def legs_to_go(self) -> np.ndarray:
        """Per target, the length of the sequence from it to the goal, (k + 1,) [m]."""
        legs = np.linalg.norm(np.diff(self.targets, axis=0), axis=1)
        return np.concatenate([np.cumsum(legs[::-1])[::-1], [0.0]])

    def distances(self, end_effector: np.ndarray) -> tuple[np.ndarray, int]:
        """Per state of the path (T, 3), the distance still to go [m] (to the current target, then
        along the remaining legs), and how many via points the path passed."""
        points = np.asarray(end_effector, dtype=float)[:, :3]
        out = np.empty(len(points))
        start, passed, n_via = 0, 0, len(self.via)
        while start < len(points):
            d = np.linalg.norm(points[start:] - self.targets[passed], axis=1)
            hits = np.flatnonzero(d <= self.pass_radius) if passed < n_via else np.zeros(0, dtype=int)
            if not len(hits):
                out[start:] = d + self.legs_to_go[passed]
                break
            stop = start + int(hits[0]) + 1  # the passing state still counts its distance to the via point
            out[start:stop] = d[: stop - start] + self.legs_to_go[passed]
            start, passed = stop, passed + 1
        return out, passed

    def completed(self, end_effector: np.ndarray) -> bool:
        return self.distances(end_effector)[1] == len(self.via)

    def terms(self, end_effector: np.ndarray, torques: np.ndarray) -> tuple[float, float]:
        distance = float(np.sum(self.distances(end_effector)[0]))
        if self.effort == "sum-squared":
            effort = float(np.sum(torques**2))
        else:
            effort = float(np.max(np.abs(torques))) if len(torques) else 0.0
        return self._scaled(distance, effort)

    # -- symbolic form: the distance, the effort and the stage (via points passed) -------------
    accumulators: tuple[str, ...] = ("distance", "effort", "stage")

    def initial_accumulators(self) -> np.ndarray:
        return np.zeros(3)

    def parameters(self) -> np.ndarray:
        return np.concatenate([self.targets.ravel(), self.legs_to_go, [self.pass_radius]])

    def symbolic_state(self, acc: list[Any], end_effector: Any, weight: Any, params: Any) -> None:
        n_via = len(self.via)
        stage, legs = acc[2], params[3 * (n_via + 1) : 4 * (n_via + 1)]
        target, rest = params[3 * n_via : 3 * n_via + 3], legs[n_via]  # the goal, every via point passed
        for k in reversed(range(n_via)):
            target = ca.if_else(stage < k + 0.5, params[3 * k : 3 * k + 3], target)
            rest = ca.if_else(stage < k + 0.5, legs[k], rest)
        d = ca.norm_2(end_effector[:3] - target)
        acc[0] += weight * (d + rest)
        passes = ca.logic_and(ca.logic_and(d <= params[-1], stage < n_via - 0.5), weight > 0.5)
        acc[2] = stage + ca.if_else(passes, 1.0, 0.0)

    def as_dict(self) -> dict[str, object]:
        extra = {"type": "ViaPointFitness", "via": self.via.tolist(), "pass_radius": self.pass_radius}
        return {**super().as_dict(), **extra}
