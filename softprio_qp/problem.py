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
from typing import Any

from .controllers import Compensated, Controller, for_scenario
from .errors import ConfigurationError
from .priorities import Priorities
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
        """Length of one priority parameter vector."""
        return self.priorities.n_params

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
    """The priority family of ``controller``'s profiles on ``scenario``'s grid: built here only."""
    return scenario.priorities_for(controller.profiles(len(scenario.tasks)))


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
