"""A problem: the mission, the controller, its priority family and the stop rule, built once.

Every engine that runs episodes — the Pinocchio loop (:class:`~softprio_qp.rollout.RolloutEngine`),
the compiled one (:class:`~softprio_qp.compiled.rollout.CasadiRollout`), the candidate
evaluators, a run's configuration — works on one :class:`Problem` instead of a scenario and a
controller carried side by side: the priority family the controller's profiles give on the
scenario's grid is built here, once, and nowhere else.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, cast

import casadi as ca
import numpy as np

from .compensation import gain_logit, learned_gain
from .controllers import Compensated, Controller, for_scenario
from .controllers.compensated import OBSERVER_OPTION
from .errors import ConfigurationError
from .priorities import Priorities, WithLearned
from .scenarios import Scenario
from .scenarios import make as make_scenario


@dataclass(frozen=True, eq=False)
class Problem:
    """What one set of episodes runs: build it with :meth:`of`.

    Attributes:
        scenario: The mission.
        controller: The controller (an instance: its options fixed).
        priorities: The priority family of ``controller.profiles(n_tasks)`` profiles on the
            scenario's grid; the parameter vectors it takes are the candidates.
        stop_on_violation: The stop rule: end an episode at its first violated enforced
            constraint (``False``: run to the horizon, so margins cover the whole episode).
    """

    scenario: Scenario
    controller: Controller
    priorities: Priorities
    stop_on_violation: bool = True

    @classmethod
    def of(
        cls,
        scenario: Scenario | str,
        controller: Controller | str = "uf",
        *,
        stop_on_violation: bool = True,
        controller_options: dict[str, Any] | None = None,
    ) -> Problem:
        """The problem of ``scenario`` (a Scenario or a registered name) under ``controller`` (a
        registered name is built with the scenario's tuned options, ``controller_options`` over them).

        Raises:
            ConfigurationError: On a scenario that is neither a Scenario nor a registered name, or a
                controller that is neither a Controller nor a registered name.
            UnknownNameError: On a name not registered (listing the names there are).
        """
        if isinstance(scenario, str):
            scenario = make_scenario(scenario)
        if not isinstance(scenario, Scenario):
            raise ConfigurationError(f"scenario must be a Scenario or a registered name, got {scenario!r}")
        if isinstance(controller, str):
            controller = for_scenario(scenario, controller, controller_options)
        elif not isinstance(controller, Controller):
            raise ConfigurationError(f"controller must be a Controller or a registered name, got {controller!r}")
        controller = _knowing(controller, scenario)
        return cls(scenario, controller, _priorities(scenario, controller), bool(stop_on_violation))

    @property
    def n_params(self) -> int:
        """Length of one candidate: the priority parameters, then any the controller learns
        with them (a learned observer gain: :attr:`learned`)."""
        return self.priorities.n_params

    @property
    def learned(self) -> tuple[str, ...]:
        """What the candidates carry after the priority parameters, one name per entry: the
        observer gain's parameter when the controller learns it (``learn_observer_gain``)."""
        return self.priorities.labels if isinstance(self.priorities, WithLearned) else ()

    @property
    def n_profile_params(self) -> int:
        """Length of the priority part of a candidate."""
        return self.n_params - len(self.learned)

    def extend(self, profile_params: np.ndarray) -> np.ndarray:
        """A candidate from priority parameters: the learned entries at their starting values
        (the observer gain's: :func:`~softprio_qp.compensation.gain_logit` of ``observer_gain``)."""
        profile_params = np.asarray(profile_params, dtype=float)
        if not self.learned:
            return profile_params
        controller = cast(Compensated, self.controller)
        return np.append(profile_params, gain_logit(controller.start_gain, self.scenario.dt))

    def manual(self) -> np.ndarray | None:
        """The scenario's manual profile for the controller as a candidate (:meth:`extend`), or
        ``None`` when it has none.

        Raises:
            ConfigurationError: When the manual profile's length is not the controller's.
        """
        manual = self.scenario.manual_for(self.controller.name, self.n_profile_params)
        return None if manual is None else self.extend(manual)

    def learned_values(self, candidate: np.ndarray) -> dict[str, float]:
        """What a candidate's learned entries stand for, by name: ``{"observer_gain": K}`` [1/s]."""
        if not self.learned:
            return {}
        z = cast(WithLearned, self.priorities).learned_part(np.asarray(candidate, dtype=float))
        return {OBSERVER_OPTION: learned_gain(float(z[0]), self.scenario.dt)}

    def apply(self, candidate: np.ndarray) -> None:
        """Give the controller the numbers a (checked) candidate carries for the next episode:
        a learned observer gain (nothing otherwise)."""
        if self.learned:
            cast(Compensated, self.controller).use_gain(self.learned_values(candidate)[OBSERVER_OPTION])

    def symbolic_gain(self, pi: ca.SX) -> ca.SX | None:
        """The observer gain a symbolic candidate ``pi`` carries, or ``None`` when the gain is
        not learned (the compiled step then reads it from the controller's parameters)."""
        if not self.learned:
            return None
        return cast(ca.SX, learned_gain(cast(WithLearned, self.priorities).learned_part(pi)[0], self.scenario.dt))

    def with_stop(self, stop_on_violation: bool) -> Problem:
        """The same problem under another stop rule."""
        return dataclasses.replace(self, stop_on_violation=bool(stop_on_violation))

    def on(self, scenario: Scenario) -> Problem:
        """The same controller and stop rule on another scenario (a variant of this one, a run's
        learning base): its priority family built on that scenario's grid.

        Raises:
            ConfigurationError: On a scenario that is not a Scenario.
        """
        if not isinstance(scenario, Scenario):
            raise ConfigurationError(f"scenario must be a Scenario, got {scenario!r}")
        controller = _knowing(self.controller, scenario)
        return dataclasses.replace(
            self, scenario=scenario, controller=controller, priorities=_priorities(scenario, controller)
        )


def _knowing(controller: Controller, scenario: Scenario) -> Controller:
    """``controller``; with a disturbance observer, one whose model holds the scenario's stated
    joint friction (:meth:`~softprio_qp.controllers.compensated.Compensated.knowing`)."""
    return controller.knowing(scenario) if isinstance(controller, Compensated) else controller


def _priorities(scenario: Scenario, controller: Controller) -> Priorities:
    """The priority family of ``controller``'s profiles on ``scenario``'s grid, and after it the
    observer gain's parameter when the controller learns it: built here only.

    Raises:
        ConfigurationError: On a learned gain whose start is outside what the period allows.
    """
    priorities = scenario.priorities_for(controller.profiles(len(scenario.tasks)))
    if isinstance(controller, Compensated) and controller.learned:
        gain_logit(controller.start_gain, scenario.dt)  # the start is inside the range
        return WithLearned(priorities, ("the observer gain's parameter",))
    return priorities


def require_problem(value: object, who: str) -> Problem:
    """``value`` itself when it is a :class:`Problem`: what every engine and evaluator takes.

    Raises:
        ConfigurationError: Naming ``who`` and how to build one, on anything else (a scenario
            and a controller become a problem at the public entry points only: ``Problem.of``).
    """
    if not isinstance(value, Problem):
        raise ConfigurationError(
            f"{who} takes a Problem, got {type(value).__name__}: build one with "
            "softprio_qp.Problem.of(scenario, controller)"
        )
    return value
