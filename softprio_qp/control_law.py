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
from typing import Any, Protocol, runtime_checkable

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


@runtime_checkable
class CarriesState(Protocol):
    """A controller whose sent torque depends on a state carried from one step to the next (a
    disturbance observer, :class:`~softprio_qp.controllers.compensated.Compensated`): the compiled
    step holds the state among its accumulators and calls :meth:`symbolic_sent` after
    :meth:`ControlLaw.symbolic_torques`."""

    def state_size(self, nv: int) -> int:
        """Entries of the carried state (zeros before the first step)."""

    def symbolic_sent(
        self, state: ca.SX, u: ca.SX, skin: SymbolicKinematics, params: ca.SX, dt: float, gain: ca.SX | None = None
    ) -> tuple[ca.SX, ca.SX]:
        """``(sent torque, next state)`` from the state, the symbolic torques and the
        controller's parameters; ``gain``, when given, is a gain the candidate carries (learned
        with the profile) in place of the parameters' own."""


def carried_state(controller: Any) -> CarriesState | None:
    """``controller`` as a :class:`CarriesState`, or ``None`` when its step carries nothing."""
    return controller if isinstance(controller, CarriesState) else None
