"""What the engines need of a controller, stated as a protocol below both.

The compiled engine (:mod:`softprio_qp.compiled`) composes a controller's symbolic form into the
generated step; the problem (:mod:`softprio_qp.problem`) asks it for its number of profiles.
Neither needs the controllers' package for that: :class:`ControlLaw` is what they read, and every
:class:`~softprio_qp.controllers.Controller` satisfies it (mypy holds it to it:
:mod:`softprio_qp.twin_checks`). So the controllers import nothing of the engines, and the engines
nothing of the controllers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import casadi as ca
import numpy as np

from .robots import Robot
from .stack import SymbolicTaskStack
from .symbolic import SymbolicKinematics
from .symbolic_qp import SymbolicQP
from .tasks import Task


class ControlLaw(Protocol):
    """A controller as the engines see it."""

    @property
    def name(self) -> str:
        """The registered name."""

    @property
    def smooth_in_priorities(self) -> bool:
        """Whether the torques change smoothly with the priority parameters."""

    def profiles(self, n_tasks: int) -> int:
        """How many priority profiles it needs for ``n_tasks`` tasks."""

    def reset(self, robot: Robot, tasks: Sequence[Task], dt: float) -> None:
        """Prepare for a rollout."""

    def parameters(self, n_tasks: int) -> np.ndarray:
        """Numbers its symbolic form reads as parameters."""

    def symbolic_torques(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, params: ca.SX, qp: SymbolicQP
    ) -> ca.SX:
        """Joint torques (nv,) as a CasADi expression."""

    def symbolic_form(self) -> str | None:
        """Why it cannot be compiled (``None`` when it can)."""
