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

from .controllers import Controller, for_scenario
from .errors import ConfigurationError
from .priorities import Priorities
from .scenarios import Scenario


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
        scenario: Scenario,
        controller: Controller | str = "uf",
        *,
        stop_on_violation: bool = True,
        controller_options: dict[str, Any] | None = None,
    ) -> Problem:
        """The problem of ``scenario`` under ``controller`` (a registered name is built with the
        scenario's tuned options, ``controller_options`` over them).

        Raises:
            ConfigurationError: On a scenario that is not a Scenario, or a controller that is
                neither a Controller nor a registered name.
        """
        if not isinstance(scenario, Scenario):
            raise ConfigurationError(f"scenario must be a Scenario, got {scenario!r}")
        if isinstance(controller, str):
            controller = for_scenario(scenario, controller, controller_options)
        elif not isinstance(controller, Controller):
            raise ConfigurationError(f"controller must be a Controller or a registered name, got {controller!r}")
        priorities = scenario.priorities_for(controller.profiles(len(scenario.tasks)))
        return cls(scenario, controller, priorities, bool(stop_on_violation))

    @property
    def n_params(self) -> int:
        """Length of one priority parameter vector."""
        return self.priorities.n_params

    def with_stop(self, stop_on_violation: bool) -> Problem:
        """The same problem under another stop rule."""
        return dataclasses.replace(self, stop_on_violation=bool(stop_on_violation))


def problem_of(
    scenario: Scenario | Problem, controller: Controller | str | None, stop_on_violation: bool | None
) -> Problem:
    """An engine's problem from what it was given: a :class:`Problem` (its stop rule unless
    ``stop_on_violation`` is given), or a scenario and a controller (``"uf"`` when ``None``;
    stopping at a violation unless told otherwise).

    Raises:
        ConfigurationError: On a problem given together with a controller.
    """
    if isinstance(scenario, Problem):
        if controller is not None:
            raise ConfigurationError("give a Problem or a scenario and a controller, not a Problem and a controller")
        return scenario if stop_on_violation is None else scenario.with_stop(stop_on_violation)
    stop = True if stop_on_violation is None else stop_on_violation
    return Problem.of(scenario, "uf" if controller is None else controller, stop_on_violation=stop)
