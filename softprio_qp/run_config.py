"""The typed configuration of a learning run, and what it builds: the optimiser and the start."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from .contexts import ContextLearning, ContextPolicy, learning_base, space_of
from .controllers import Controller, for_scenario
from .errors import ConfigurationError, check_choice
from .optimizers import Method, Start, default_popsize
from .optimizers import build as build_optimizer
from .optimizers import resolve as resolve_optimizer
from .problem import Problem
from .scenarios import Scenario
from .scenarios import make as make_scenario


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything that fixes a learning run (a checkpoint stores it; a resumed run reuses it).

    Attributes:
        scenario: The mission.
        controller: The controller instance.
        controller_name: Its registered name (for the manual profile and the result files).
        optimizer: The optimiser's name.
        generations: Generations to run (iterations for a gradient optimiser).
        popsize: Candidates per generation, or ``None`` for the optimiser's default.
        sigma0: Initial exploration.
        seed: Seed of the random start and of the optimiser.
        init: ``"manual"``, ``"random"`` or a parameter vector (``"auto"`` is resolved to one of
            the first two by :meth:`create`).
        optimizer_options: Extra options of the optimiser.
        backend: Rollout backend asked for.
        contexts: Learning over contexts (:mod:`softprio_qp.contexts`), or ``None``: the
            scenario's own mission only.
    """

    scenario: Scenario
    controller: Controller
    controller_name: str
    optimizer: str
    generations: int
    popsize: int | None
    sigma0: float
    seed: int
    init: str | np.ndarray
    optimizer_options: dict[str, Any] = field(default_factory=dict)
    backend: str = "auto"
    contexts: ContextLearning | None = None

    @classmethod
    def create(
        cls,
        scenario: Scenario | str | None,
        controller: Controller | str,
        *,
        optimizer: str,
        generations: int,
        popsize: int | None,
        sigma0: float,
        seed: int,
        init: str | np.ndarray,
        controller_options: dict[str, Any] | None,
        optimizer_options: dict[str, Any] | None,
        backend: str,
        contexts: ContextLearning | int | None = None,
    ) -> RunConfig:
        """A checked configuration: names resolved, the controller built for the scenario.

        Raises:
            ConfigurationError: Without a scenario, on a negative number of generations, or on
                an unknown optimiser (listing the valid names).
        """
        if scenario is None:
            raise ConfigurationError("learn() needs a scenario (or resume=DIR)")
        if isinstance(scenario, str):
            scenario = make_scenario(scenario)
        elif not isinstance(scenario, Scenario):
            raise ConfigurationError(f"scenario must be a Scenario or a registered name, got {scenario!r}")
        if isinstance(contexts, bool):
            raise ConfigurationError("contexts must be a number of contexts K or a ContextLearning, not a bool")
        check_numbers(generations, popsize, sigma0, seed, optimizer, optimizer_options)
        if isinstance(controller, str):
            name, controller = controller, for_scenario(scenario, controller, controller_options)
        else:
            name = controller.name
        if isinstance(contexts, (int, np.integer)) and not isinstance(contexts, bool):
            contexts = ContextLearning(int(contexts))  # K: a robust profile, the mean over K contexts
        if isinstance(contexts, ContextLearning):
            space_of(scenario, contexts.space)  # the scenario must declare its contexts
        n_params = Problem.of(scenario, controller).n_params
        check_memory(popsize, n_params)
        if isinstance(init, str) and init == "auto":  # the manual profile when there is one
            init = "manual" if scenario.manual_for(controller.name, n_params) is not None else "random"
        return cls(
            scenario=scenario, controller=controller, controller_name=name, optimizer=optimizer,
            generations=int(generations), popsize=popsize, sigma0=float(sigma0), seed=int(seed), init=init,
            optimizer_options=dict(optimizer_options or {}), backend=backend,
            contexts=contexts if isinstance(contexts, ContextLearning) else None,
        )  # fmt: skip

    @property
    def problem(self) -> Problem:
        """The run's problem on its scenario (a run over plants builds its engines on the nominal
        plant's: :meth:`learning_problem`)."""
        return Problem.of(self.scenario, self.controller)

    def learning_problem(self, full_episodes: bool) -> Problem:
        """What the run's evaluators run: its problem on :func:`~softprio_qp.contexts.learning_base`
        of its scenario, to the horizon when ``full_episodes``."""
        scenario = self.scenario if self.contexts is None else learning_base(self.scenario, self.contexts.space)
        return Problem.of(scenario, self.controller, stop_on_violation=not full_episodes)

    @property
    def n_params(self) -> int:
        """Length of one priority parameter vector (one profile)."""
        return self.problem.n_params

    @property
    def policy(self) -> ContextPolicy | None:
        """The map from the optimiser's vector to a context's profile (``None`` without contexts)."""
        if self.contexts is None:
            return None
        return ContextPolicy(space_of(self.scenario, self.contexts.space), self.n_params, self.contexts.mode)

    def training_contexts(self) -> np.ndarray:
        """The run's training contexts (k, d), drawn with its seed."""
        if self.contexts is None:
            raise ConfigurationError("this run does not learn over contexts")
        return space_of(self.scenario, self.contexts.space).sample(self.contexts.k, self.seed)

    def start(self) -> np.ndarray:
        """The optimiser's starting point (:func:`initial_mean`; for a contextual run,
        ``[theta0, W = 0]``)."""
        policy = self.policy
        if policy is not None and not isinstance(self.init, str):
            x0 = np.asarray(self.init, dtype=float)
            if x0.shape == (policy.n_outer,):
                return cast("np.ndarray", x0.copy())
        theta0 = initial_mean(self.scenario, self.n_params, self.init, self.seed, self.controller.name)
        return theta0 if policy is None else policy.start(theta0)

    def build_optimizer(self) -> Method:
        """The optimiser, told at construction everything it may plan with: the budget
        (generations x population) and the scenario's enforced constraints."""
        x0 = self.start()
        pop = self.popsize if self.popsize is not None else default_popsize(x0.size)
        start = Start(
            x0, self.sigma0, self.seed, self.popsize, self.generations * pop, tuple(self.scenario.constraints)
        )
        return build_optimizer(self.optimizer, start, self.optimizer_options)


#: The most generations a run may ask for (a million generations of 10 candidates is already
#: ten million rollouts).
MAX_GENERATIONS = 1_000_000


def _whole(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def check_numbers(
    generations: Any, popsize: Any, sigma0: Any, seed: Any, optimizer: Any, optimizer_options: Any
) -> None:
    """The run's numbers and optimiser, checked alike wherever they come from (the command line,
    the API, a checkpoint): whole numbers where counts are, a finite positive ``sigma0``, a known
    optimiser, and optimiser options of typed values — never text, which pycma would evaluate.

    Raises:
        ConfigurationError: Naming the value and what is allowed.
    """
    if not _whole(generations) or not 0 <= generations <= MAX_GENERATIONS:
        raise ConfigurationError(f"generations must be a whole number from 0 to {MAX_GENERATIONS}, got {generations!r}")
    if not _whole(seed) or not 0 <= seed < 2**63:
        raise ConfigurationError(f"seed must be a non-negative integer below 2**63, got {seed!r}")
    if popsize is not None and (not _whole(popsize) or popsize < 1):
        raise ConfigurationError(f"popsize must be a positive integer, got {popsize!r}")
    if isinstance(sigma0, bool) or not isinstance(sigma0, (int, float, np.floating)) or not 0 < sigma0 < np.inf:
        raise ConfigurationError(f"sigma0 (the initial exploration) must be a positive finite number, got {sigma0!r}")
    if not isinstance(optimizer, str):
        raise ConfigurationError(f"optimizer must be a name such as 'cmaes', got {optimizer!r}")
    resolve_optimizer(optimizer)  # fail early, listing the valid names
    if optimizer_options is None:
        return
    if not isinstance(optimizer_options, dict):
        raise ConfigurationError(f"optimizer options must be a mapping of names to values, got {optimizer_options!r}")
    for key, value in optimizer_options.items():
        if not isinstance(key, str) or not _typed_option(value):
            raise ConfigurationError(
                f"optimizer option {key!r} = {value!r}: options are numbers, booleans, null or lists of "
                "numbers (text is never evaluated)"
            )


def _typed_option(value: Any) -> bool:
    if value is None or isinstance(value, bool):
        return True
    if isinstance(value, (int, float, np.integer, np.floating)):
        return bool(np.isfinite(value)) and abs(float(value)) < 1e300
    if isinstance(value, (list, tuple)):
        return len(value) <= 10_000 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    return False


#: Bytes one candidate of a generation holds while it is evaluated (its vector, its evaluation,
#: the optimiser's bookkeeping): a generous upper bound.
BYTES_PER_CANDIDATE = 4096


def check_memory(popsize: int | None, n_params: int) -> None:
    """Refuse a population whose generation would not fit in a quarter of the machine's memory.

    Raises:
        ConfigurationError: Naming the population and the memory.
    """
    if popsize is None:
        return
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not a POSIX system: no check
        return
    needed = popsize * (8 * n_params + BYTES_PER_CANDIDATE)
    if needed > memory / 4:
        raise ConfigurationError(
            f"popsize {popsize} needs about {needed / 2**30:.1f} GiB per generation, more than a quarter "
            f"of this machine's {memory / 2**30:.0f} GiB"
        )


#: Spread of the random initial logits (the paper does not say how it drew its random start).
#: ``N(0, 1)`` leaves every task half on at first (priorities 0.12-0.88 within 2 sigma), a
#: neutral start: measured by ``benchmarks/random_init.py`` (10 seeds), it ended feasible in 9 of
#: 10 kuka-table-paper runs against 5 of 10 for ``N(0, 2^2)`` (the previous choice) and for
#: uniform priorities, and in 1 of 10 jaco-wall runs against 2 of 10 and 1 of 10.
RANDOM_INIT_STD = 1.0


def initial_mean(
    scenario: Scenario, n_params: int, init: str | np.ndarray, seed: int, controller: str = "uf"
) -> np.ndarray:
    """The optimiser's starting point: the manual profile, a seeded random vector, or given.

    ``"random"`` draws each parameter from ``N(0, RANDOM_INIT_STD^2)`` with
    ``numpy.random.default_rng(seed)``.
    """
    if isinstance(init, str):
        if init == "manual":
            manual = scenario.manual_for(controller, n_params)
            if manual is None:
                raise ConfigurationError(
                    f"scenario {scenario.name!r} has no manual profile for controller {controller!r}; use init='random'"
                )
            return cast("np.ndarray", manual.copy())
        if init == "random":
            return np.random.default_rng(seed).normal(0.0, RANDOM_INIT_STD, n_params)
        check_choice("init", init, ("manual", "random"))  # or a vector
    x0 = np.asarray(init, dtype=float)
    if x0.shape != (n_params,):
        raise ConfigurationError(f"init vector must have {n_params} entries, got shape {x0.shape}")
    return x0
