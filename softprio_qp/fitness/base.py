"""The fitness contract: a numeric form over the recorded trajectory, and a symbolic one as
accumulators carried through the episode."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np


class Fitness(ABC):
    """A mission fitness ``phi(q_1..T, u_1..T)``."""

    @abstractmethod
    def __call__(self, end_effector: np.ndarray, torques: np.ndarray, dt: float) -> float:
        """Fitness of a trajectory.

        Args:
            end_effector: End-effector positions, shape (T, 3) [m].
            torques: Joint torques, shape (T, nv) [N.m].
            dt: Control period [s].
        """

    def as_dict(self) -> dict[str, object]:
        """A JSON-friendly description."""
        return {"type": type(self).__name__}

    def completed(self, end_effector: np.ndarray) -> bool:
        """Whether the path (T, 3) did what the mission asks on the way, besides ending at its
        goal (e.g. passed its via points in order); ``True`` for a fitness that asks nothing
        on the way."""
        return True

    # -- symbolic form (optional) -------------------------------------------------------------
    #: Names of the accumulators of the symbolic form.
    accumulators: tuple[str, ...] = ()

    def symbolic_form(self) -> str | None:
        """Why this fitness cannot be compiled (``None`` when it can)."""
        if not self.accumulators:
            return f"fitness {type(self).__name__} has no symbolic form"
        return None

    def initial_accumulators(self) -> np.ndarray:
        """The accumulators before the first state."""
        raise NotImplementedError

    def parameters(self) -> np.ndarray:
        """What the symbolic form reads as parameters (a goal, ...)."""
        return np.zeros(0)

    def symbolic_state(self, acc: list[Any], end_effector: Any, weight: Any, params: Any) -> None:
        """Update ``acc`` in place with one state (``weight`` 0 for the initial one)."""
        raise NotImplementedError

    def symbolic_control(self, acc: list[Any], torques: Any) -> None:
        """Update ``acc`` in place with one step's torques."""
        raise NotImplementedError

    def from_accumulators(self, acc: Any) -> Any:
        """The fitness (numeric, clipped) or its smooth part (symbolic: ``phi`` unclipped)."""
        raise NotImplementedError

    @property
    def max_norm_effort(self) -> bool:
        """Whether the effort term is a maximum over the episode (a kink for a gradient)."""
        return False

    def smoothed(self, acc: Any, effort: Any) -> Any:
        """The symbolic fitness with ``effort`` (same units, a smooth maximum) in place of a
        max-norm effort term; :meth:`from_accumulators` when the effort is not one."""
        return self.from_accumulators(acc)
