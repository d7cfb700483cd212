"""The Controller interface and the controller registry.

A controller turns the per-step kinematics, the stacked task rows and the current priority
values into joint torques. Register a new one by decorator (or by an entry point in the group
``softprio_qp.controllers``)::

    from softprio_qp.controllers import Controller, register

    @register("my-ctrl")                       # sets MyController.name = "my-ctrl"
    class MyController(Controller):
        def profiles(self, n_tasks): return n_tasks
        def reset(self, robot, tasks, dt): ...  # once per rollout
        def torques(self, kin, terms, alpha): ...

The numeric form, :meth:`Controller.torques`, runs on the numpy backend. A controller that also
gives :meth:`Controller.symbolic_torques` (the same law as CasADi expressions of a
:class:`~softprio_qp.symbolic.SymbolicKinematics`, the stacked symbolic task rows, the priority
values and its :meth:`Controller.parameters`) is compiled by the casadi backend like the
built-in ones; a QP inside it goes through the ``qp`` argument (DAQP in the generated code).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as ca
import numpy as np
from scipy.linalg import blas

from ..errors import ConfigurationError
from ..forms import missing_symbolic
from ..kinematics import Kinematics
from ..registry import Registry
from ..robots import Robot
from ..stack import SymbolicTaskStack, TaskStack
from ..symbolic import SymbolicKinematics
from ..symbolic_qp import SymbolicQP
from ..tasks import Task


@dataclass(frozen=True)
class StatedQP:
    """The problem a QP controller says one step solves, in ``x = qdd``::

        min 1/2 x^T H x + g^T x   s.t.   lower <= M x <= upper,   lbx <= x <= ubx

    (``M x + f`` the torques, ``M`` the step's inertia), and its torques ``u = clip(M x + f)``
    (:meth:`torques`). :func:`softprio_qp.testing.check_controller` solves it with another
    solver to check that the controller's torques are the optimum of what it states.
    """

    H: np.ndarray
    g: np.ndarray
    mass: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    bias: np.ndarray
    effort: np.ndarray

    def torques(self, x: np.ndarray) -> np.ndarray:
        """The torques of a solution ``x``, clipped to the effort limits (``M x`` from the upper
        triangle, as :meth:`~softprio_qp.kinematics.Kinematics.inertia_times` computes it)."""
        return np.asarray(np.clip(blas.dsymv(1.0, self.mass, x, lower=0) + self.bias, -self.effort, self.effort))


class Torques(NamedTuple):
    """A control step's torques [N.m] and, when the step failed (a QP without a solution), why."""

    u: np.ndarray
    failure: str | None = None


def as_torques(value: Torques | np.ndarray) -> Torques:
    """What ``Controller.torques`` returned, as :class:`Torques` (a bare array did not fail)."""
    return value if isinstance(value, Torques) else Torques(value)


class Controller(ABC):
    """Torque controller combining elementary tasks with soft priorities."""

    name: str = "controller"
    #: Whether the torques change smoothly with the priority parameters, so that a fitness's
    #: gradient says something (``False`` for a controller that only reads them through a step
    #: function, as ``hqp``'s switching times).
    smooth_in_priorities: bool = True
    #: Whether :meth:`hold_contacts` takes contacts (a floating robot standing on them).
    stands_on_contacts: bool = False
    #: Whether its symbolic form (:meth:`symbolic_torques`) stands on contacts too.
    compiles_on_contacts: bool = False
    #: Whether ``backend="auto"`` compiles it on contacts (``False`` where the compiled episode
    #: is measured no faster than the numeric one, so the compilation would not pay).
    auto_compiles_on_contacts: bool = True

    @property
    def enforces(self) -> frozenset[str]:
        """The robot limits this controller guarantees (names from ``fitness.CONSTRAINTS``)."""
        return frozenset()

    def profiles(self, n_tasks: int) -> int:
        """How many priority profiles this controller needs for ``n_tasks`` tasks."""
        return n_tasks

    def reset(self, robot: Robot, tasks: Sequence[Task], dt: float) -> None:  # noqa: B027 - optional hook
        """Prepare for a rollout of ``robot`` with ``tasks`` at control period ``dt`` [s]
        (allocate buffers, warm starts, limits over the next period)."""

    def hold_contacts(self, contacts: Sequence[Any]) -> None:
        """Stand on ``contacts`` (:mod:`softprio_qp.contacts`) from the next :meth:`reset` on: the
        contact wrenches become unknowns of the step, with each contact's conditions.

        Raises:
            ConfigurationError: This controller cannot (``uf``, ``uf-qp``, ``ghc`` and ``hqp`` can;
                all four compiled too, :attr:`compiles_on_contacts`).
        """
        if contacts:
            raise ConfigurationError(
                f"controller {self.name!r} cannot stand on contacts yet (uf, uf-qp, ghc and hqp can)"
            )

    @abstractmethod
    def torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Torques | np.ndarray:
        """Joint torques (nv,) [N.m] for this step, or :class:`Torques` with the reason when the
        step failed (the torques applied then are the controller's fallback).

        Args:
            kin: Kinematics of the current state.
            terms: Stacked task rows of this step.
            alpha: Priority values of this step, shape (profiles(n_tasks),), in [0, 1].
        """

    def options(self) -> dict[str, Any]:
        """The options this controller was built with (for result files)."""
        return {}

    # -- symbolic form (optional) ---------------------------------------------------------------
    def parameters(self, n_tasks: int) -> np.ndarray:
        """Numbers the symbolic form reads as parameters (changing them needs no recompilation)."""
        return np.zeros(0)

    def symbolic_torques(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, params: ca.SX, qp: SymbolicQP
    ) -> ca.SX:
        """Joint torques (nv,) as a CasADi expression.

        Args:
            skin: :class:`~softprio_qp.symbolic.SymbolicKinematics` of the state.
            terms: :class:`~softprio_qp.stack.SymbolicTaskStack` of the step.
            alpha: Priority values (profiles,) of the step.
            params: The vector :meth:`parameters` gave, as a symbol.
            qp: :class:`~softprio_qp.symbolic_qp.SymbolicQP`: ``qp.solve(H, g, C, lower, upper,
                lbx, ubx, carry)`` returns ``(x, failed, carry)`` for one QP per step.
        """
        raise NotImplementedError(f"controller {self.name!r} has no symbolic form")

    def stated_qp(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> StatedQP | None:
        """The QP this controller says one step solves, or ``None`` when it states none (a closed
        form, a cascade). :func:`softprio_qp.testing.check_controller` checks its torques are that
        QP's optimum."""
        return None

    def symbolic_form(self) -> str | None:
        """Why this controller cannot be compiled (``None`` when it can): every part of a
        scenario answers this question with the same signature."""
        label = f"controller {self.name!r} ({type(self).__name__})"
        return missing_symbolic(self, Controller, ["symbolic_torques"], label)


REGISTRY: Registry[Controller] = Registry("controller", "softprio_qp.controllers")
register = REGISTRY.register


def names() -> list[str]:
    """Names of the registered controllers."""
    return REGISTRY.names()
