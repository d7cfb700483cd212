"""Any controller with model-error compensation: its torques minus the disturbance observer's
estimate of the torque the model misses (:mod:`softprio_qp.compensation`).

The option ``observer_gain`` (``K`` [1/s], 0 for none) of every controller builds one::

    ctrl = controllers.make("uf-qp", observer_gain=30.0)   # or --option observer_gain=30

It is the inner controller in every respect (name, profiles, options, its symbolic form) but the
torque it sends, ``clip(u - r)``, and a state that it carries from one step to the next of a
rollout (reset with the rollout). The compiled step carries the same state
(:func:`~softprio_qp.compensation.symbolic_compensate`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..compensation import MomentumObserver, ObserverState, symbolic_compensate
from ..errors import ConfigurationError
from ..kinematics import Kinematics
from ..robots import Robot
from ..stack import SymbolicTaskStack, TaskStack
from ..symbolic import SymbolicKinematics
from ..symbolic_qp import SymbolicQP
from ..tasks import Task
from .base import Controller, StatedQP, Torques, as_torques

#: The option that adds the observer to a controller.
OBSERVER_OPTION = "observer_gain"
#: The option that learns the observer's gain with the priority profile, from ``observer_gain``.
LEARN_OPTION = "learn_observer_gain"


class Compensated(Controller):
    """``inner``'s torques with the momentum observer's estimate fed forward.

    Args:
        inner: The controller.
        gain: The observer's ``K`` [1/s] (``0 < K dt <= 1``, checked at :meth:`reset`).
        friction: The joint friction the mission states (its ``joint_damping``, nv): part of the
            model, not of its error. :class:`~softprio_qp.problem.Problem` sets it from the
            scenario (:meth:`knowing`).
        learned: Learn the gain with the priority profile, ``gain`` its starting point: the
            problem's candidates then end with the gain's parameter
            (:func:`~softprio_qp.compensation.learned_gain`), which each episode runs with
            (:meth:`use_gain`; in the compiled step, :meth:`symbolic_sent`'s ``gain``).
    """

    def __init__(
        self, inner: Controller, gain: float, friction: np.ndarray | None = None, learned: bool = False
    ) -> None:
        self.inner = inner
        self.friction = None if friction is None else np.array(friction, dtype=float)
        self.start_gain = float(gain)
        self.learned = bool(learned)
        self.observer = MomentumObserver(gain, self.friction)
        self.name = inner.name
        self.smooth_in_priorities = inner.smooth_in_priorities
        self.stands_on_contacts = False
        self.compiles_on_contacts = False

    def knowing(self, scenario: Any) -> Compensated:
        """This controller with ``scenario``'s joint friction as part of the observer's model."""
        nv = scenario.robot.nv
        friction = np.broadcast_to(np.asarray(scenario.joint_damping, dtype=float), (nv,))
        return Compensated(self.inner, self.start_gain, friction, self.learned)

    @property
    def gain(self) -> float:
        """The observer's ``K`` [1/s] (learned: the gain of the last episode's candidate)."""
        return self.observer.gain

    def use_gain(self, gain: float) -> None:
        """Run the next episodes at ``gain`` [1/s] (a learned gain's candidate value; checked
        against the control period at :meth:`reset`)."""
        self.observer.gain = float(gain)

    @property
    def enforces(self) -> frozenset[str]:
        """The inner controller's: the sent torque is clipped to the effort limits, and the
        limits the inner controller plans for hold on the robot as far as the estimate is right."""
        return self.inner.enforces

    def profiles(self, n_tasks: int) -> int:
        return self.inner.profiles(n_tasks)

    def reset(self, robot: Robot, tasks: Sequence[Task], dt: float) -> None:
        self.inner.reset(robot, tasks, dt)
        self.observer.reset(robot.nv, dt, robot.effort_limit)

    def hold_contacts(self, contacts: Sequence[Any]) -> None:
        """Refuses contacts: on a floating base the residual's base rows hold the contact
        wrenches, which the observer would take for model error."""
        if contacts:
            raise ConfigurationError(
                f"observer_gain: the disturbance observer is for fixed-base robots; {self.name!r} on contacts "
                "takes none (set observer_gain=0)"
            )

    def torques(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> Torques:
        u, failure = as_torques(self.inner.torques(kin, terms, alpha))
        return Torques(self.observer.compensate(kin, np.asarray(u, dtype=float)), failure)

    def options(self) -> dict[str, Any]:
        learned = {LEARN_OPTION: True} if self.learned else {}
        return {**self.inner.options(), OBSERVER_OPTION: self.start_gain, **learned}

    def stated_qp(self, kin: Kinematics, terms: TaskStack, alpha: np.ndarray) -> StatedQP | None:
        """None: the torque sent is not the optimum of one step's QP (it carries the estimate)."""
        return None

    def parameters(self, n_tasks: int) -> np.ndarray:
        """The inner controller's numbers, then the stated friction (nv) and the observer's gain:
        parameters of the compiled step (another gain needs no recompilation)."""
        friction = np.zeros(self.observer.effort.size) if self.friction is None else self.friction
        return np.concatenate([self.inner.parameters(n_tasks), friction, [self.gain]])

    def symbolic_torques(
        self, skin: SymbolicKinematics, terms: SymbolicTaskStack, alpha: ca.SX, params: ca.SX, qp: SymbolicQP
    ) -> ca.SX:
        """The inner controller's symbolic torques, before the observer: the compiled step adds
        it with its state (:meth:`symbolic_sent`)."""
        own = skin.qd.shape[0] + 1  # the friction (nv) and the gain end the parameters
        return self.inner.symbolic_torques(skin, terms, alpha, params[: params.shape[0] - own], qp)

    def symbolic_sent(
        self, state: ca.SX, u: ca.SX, skin: SymbolicKinematics, params: ca.SX, dt: float, gain: ca.SX | None = None
    ) -> tuple[ca.SX, ca.SX]:
        """``(sent torque, next observer state)`` from the observer's ``state``
        (:attr:`state_size` entries, laid out as :meth:`ObserverState.as_vector`), the inner
        controller's symbolic ``u`` and the controller's parameters ``params``; a learned gain
        comes as ``gain`` (:meth:`~softprio_qp.problem.Problem.symbolic_gain`), else it is the
        parameters' last entry."""
        n, nv = params.shape[0], u.shape[0]
        friction = params[n - 1 - nv : n - 1]
        gain = params[n - 1] if gain is None else gain
        return symbolic_compensate(state, u, skin.inertia, skin.qd, skin.bias, gain, dt, self.observer.effort, friction)

    def state_size(self, nv: int) -> int:
        """Entries of the observer's state in the compiled step."""
        return ObserverState.zero(nv).as_vector().size

    def symbolic_form(self) -> str | None:
        return self.inner.symbolic_form()

    def __getattr__(self, name: str) -> Any:
        # what else the inner controller offers (its lambda, its QP options) reads through
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


def with_observer(controller: Controller, gain: float, learned: bool = False) -> Controller:
    """``controller`` with the observer at ``gain`` [1/s] (its start when ``learned``), or itself
    when ``gain`` is 0.

    Raises:
        ConfigurationError: On a gain to learn that is 0 (a learned gain starts above 0).
    """
    if isinstance(controller, Compensated):
        controller = controller.inner
    if float(gain) == 0.0:
        if learned:
            raise ConfigurationError(
                f"{LEARN_OPTION}: a learned gain starts at observer_gain, which is 0 (off); give it a start "
                "above 1 [1/s], e.g. observer_gain=10"
            )
        return controller
    return Compensated(controller, gain, learned=learned)
