"""Reaching a goal with little effort: the paper's fitness (Sec. III-A and III-D)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import casadi as ca
import numpy as np

from ..errors import ConfigurationError, ShapeError
from ..forms import is_symbolic
from .base import Fitness


@dataclass(frozen=True)
class ReachingFitness(Fitness):
    """Reaching with little effort (paper Sec. III-A and III-D).

    ``effort="sum-squared"`` (Jaco)::

        phi = -1/2 ( sum_t |p_t - p*| / eps_max + sum_t |u_t|^2 / (2 u_max) )

    ``effort="max-inf"`` (KUKA)::

        phi = -1/2 ( sum_t |p_t - p*| / eps_max + max_t |u_t|_inf / u_max )

    The sums run over the ``T`` control steps, so ``eps_max`` is in [m x steps] and, for the
    squared effort, ``u_max`` in [N^2 m^2 x steps]. The result is clipped to [-1, 0]. With a
    goal of ``3 k`` entries the fitness reads ``k`` points (the end effector, then the scenario's
    ``fitness_frames``) and ``|p_t - p*|`` is the sum of their distances to their goals.

    Attributes:
        goal: Goal position ``p*``, shape (3,) [m], or one per point read, (3 k,).
        eps_max: Distance scale of the sum of distances.
        u_max: Effort scale.
        effort: ``"sum-squared"`` or ``"max-inf"``.
    """

    goal: np.ndarray
    eps_max: float
    u_max: float
    effort: str = "sum-squared"

    def __post_init__(self) -> None:
        goal = np.asarray(self.goal, dtype=float).reshape(-1)
        if goal.size == 0 or goal.size % 3:
            raise ShapeError(f"fitness goal must have 3 entries [m] per point, got shape {goal.shape}")
        if not np.all(np.isfinite(goal)):
            raise ShapeError(f"fitness goal must be finite [m], got {goal}")
        object.__setattr__(self, "goal", goal)
        if not (0.0 < self.eps_max < np.inf and 0.0 < self.u_max < np.inf):
            raise ConfigurationError(
                f"eps_max and u_max must be positive and finite, got {self.eps_max} and {self.u_max}"
            )
        if self.effort not in ("sum-squared", "max-inf"):
            raise ConfigurationError(f"effort must be 'sum-squared' or 'max-inf', got {self.effort!r}")

    def terms(self, end_effector: np.ndarray, torques: np.ndarray) -> tuple[float, float]:
        """The distance term and the effort term, before the factor -1/2."""
        points = np.asarray(end_effector, dtype=float).reshape(len(end_effector), -1, 3)
        distance = float(np.sum(np.linalg.norm(points - self.goal.reshape(-1, 3), axis=2)))
        if self.effort == "sum-squared":
            effort = float(np.sum(torques**2))
        else:
            effort = float(np.max(np.abs(torques))) if len(torques) else 0.0
        return self._scaled(distance, effort)

    def _scaled(self, distance_sum: Any, effort: Any) -> tuple[Any, Any]:
        """``sum |p - p*|`` and the raw effort (``sum |u|^2`` or ``max |u|_inf``) over their scales."""
        scale = 2.0 * self.u_max if self.effort == "sum-squared" else self.u_max
        return distance_sum / self.eps_max, effort / scale

    @staticmethod
    def _clipped(value: float) -> float:
        return float(np.clip(value, -1.0, 0.0)) if np.isfinite(value) else -1.0

    @staticmethod
    def _phi(terms: tuple[Any, Any]) -> Any:
        """``phi = -1/2 (distance term + effort term)``, numeric or symbolic, unclipped."""
        return -0.5 * (terms[0] + terms[1])

    def __call__(self, end_effector: np.ndarray, torques: np.ndarray, dt: float) -> float:
        return self._clipped(self._phi(self.terms(end_effector, torques)))

    # -- symbolic form: two accumulators ---------------------------------------------------------
    accumulators: tuple[str, ...] = (
        "distance",
        "effort",
    )  # sum_t |p_t - p*| [m]; sum |u|^2 [N^2 m^2] or max |u|_inf [N.m]

    def initial_accumulators(self) -> np.ndarray:
        return np.zeros(2)

    def parameters(self) -> np.ndarray:
        return cast("np.ndarray", self.goal.copy())

    def symbolic_state(self, acc: list[Any], end_effector: Any, weight: Any, params: Any) -> None:
        for i in range(0, self.goal.size, 3):  # one point (3 entries) after the other
            acc[0] += weight * ca.norm_2(end_effector[i : i + 3] - params[i : i + 3])

    def symbolic_control(self, acc: list[Any], torques: Any) -> None:
        if self.effort == "sum-squared":
            acc[1] += ca.sumsqr(torques)
        else:
            acc[1] = ca.fmax(acc[1], ca.mmax(ca.fabs(torques)))

    def from_accumulators(self, acc: Any) -> Any:
        value = self._phi(self._scaled(acc[0], acc[1]))
        if is_symbolic(value):
            return value
        return self._clipped(float(value))

    @property
    def max_norm_effort(self) -> bool:
        return self.effort == "max-inf"

    def smoothed(self, acc: Any, effort: Any) -> Any:
        return self._phi(self._scaled(acc[0], effort if self.max_norm_effort else acc[1]))

    def as_dict(self) -> dict[str, object]:
        return {
            "type": "ReachingFitness",
            "goal": self.goal.tolist(),
            "eps_max": self.eps_max,
            "u_max": self.u_max,
            "effort": self.effort,
        }
