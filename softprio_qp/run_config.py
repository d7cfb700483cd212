"""The typed configuration of a learning run, and what it builds: the optimiser and the start.

What :func:`~softprio_qp.learn.learn` is told comes in records by concern: how to search
(:class:`Search`), where to run (:class:`Execution`), what to keep (:class:`Keep`); what to
generalise over is a :class:`~softprio_qp.contexts.ContextLearning`. A run's :class:`RunConfig`
holds its :class:`~softprio_qp.problem.Problem` and its search, checked.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypedDict, cast

import numpy as np

from .contexts import ContextLearning, ContextPolicy, learning_base, space_of
from .controllers import Controller
from .errors import ConfigurationError, check_choice, check_number, float_array
from .optimizers import Method, Start, default_popsize
from .optimizers import build as build_optimizer
from .optimizers import resolve as resolve_optimizer
from .problem import Problem, require_problem
from .scenarios import Scenario


class SearchFields(TypedDict, total=False):
    """The fields of :class:`Search`, as keywords of :func:`~softprio_qp.learn.learn` (the short call)."""

    optimizer: str
    generations: int
    popsize: int | None
    sigma0: float
    seed: int
    init: str | np.ndarray
    optimizer_options: dict[str, Any] | None


@dataclass(frozen=True, kw_only=True)
class Search:
    """How a run searches: the optimiser, its budget, its seed and its start.

    Attributes:
        optimizer: ``cmaes``, ``cmaes-constrained``, ``casadi-gradient``, ``nevergrad:<Name>``, ...
        generations: Generations to run (iterations for a gradient optimiser).
        popsize: Candidates per generation (the optimiser's default when ``None``).
        sigma0: Initial exploration (CMA-ES step size).
        seed: Fixes the run: the random initial mean and the optimiser's sampling.
        init: ``"manual"`` (the scenario's hand-tuned profile), ``"random"``, a vector, or
            ``"auto"``: the manual profile when the scenario has one for the controller, else random.
        optimizer_options: Extra options of the optimiser (numbers, booleans, lists of numbers).
    """

    optimizer: str = "cmaes"
    generations: int = 40
    popsize: int | None = None
    sigma0: float = 0.5
    seed: int = 0
    init: str | np.ndarray = "auto"
    optimizer_options: dict[str, Any] | None = None

    def but(self, **fields: Any) -> Search:
        """This search with some fields replaced (an unknown field is refused, naming the fields).

        Raises:
            ConfigurationError: On a name that is not a field of Search.
        """
        known = [f.name for f in dataclasses.fields(self)]
        for name in fields:
            if name not in known:
                raise ConfigurationError(
                    f"learn() got an unexpected option {name!r}; the search's are {', '.join(known)}"
                )
        return dataclasses.replace(self, **fields)


@dataclass(frozen=True, kw_only=True)
class Execution:
    """Where a run's candidates are evaluated.

    Attributes:
        workers: Processes (numpy backend) or threads (casadi backend) evaluating candidates.
        executor: ``None``/``"serial"``/``"process"`` (by ``workers``), ``"dask"`` (at the
            ``scheduler`` address, else a local cluster), or any ``concurrent.futures.Executor``.
        scheduler: A Dask scheduler's address, with ``executor="dask"``.
        backend: ``"auto"`` (compiled casadi rollouts when possible), ``"casadi"`` or ``"numpy"``.
    """

    workers: int = 1
    executor: Any = None
    scheduler: str | None = None
    backend: str = "auto"


@dataclass(frozen=True, kw_only=True)
class Keep:
    """What a run keeps on disk.

    Attributes:
        out: Folder to write ``result.json`` and ``rollout.npz`` into.
        checkpoint: Folder to save the run's state to after every generation.
        resume: A checkpoint's folder to continue (its configuration, backend and ``out``).
    """

    out: str | Path | None = None
    checkpoint: str | Path | None = None
    resume: str | Path | None = None


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything that fixes a learning run (a checkpoint stores it; a resumed run reuses it).

    Attributes:
        problem: The mission and the controller (an instance: its options fixed).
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

    problem: Problem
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
        cls, problem: Problem, search: Search, *, backend: str = "auto", contexts: ContextLearning | int | None = None
    ) -> RunConfig:
        """A checked configuration of ``problem`` searched by ``search``.

        Raises:
            ConfigurationError: On a negative number of generations, an unknown optimiser
                (listing the valid names), or contexts the scenario does not declare.
        """
        problem = require_problem(problem, "RunConfig.create")
        scenario = problem.scenario
        if isinstance(contexts, bool):
            raise ConfigurationError("contexts must be a number of contexts K or a ContextLearning, not a bool")
        s = search
        check_numbers(s.generations, s.popsize, s.sigma0, s.seed, s.optimizer, s.optimizer_options)
        if isinstance(contexts, (int, np.integer)) and not isinstance(contexts, bool):
            contexts = ContextLearning(int(contexts))  # K: a robust profile, the mean over K contexts
        if isinstance(contexts, ContextLearning):
            space_of(scenario, contexts.space)  # the scenario must declare its contexts
        check_memory(s.popsize, problem.n_params)
        init = s.init
        if isinstance(init, str) and init == "auto":  # the manual profile when there is one
            init = "manual" if problem.manual() is not None else "random"
        return cls(
            problem=problem, optimizer=s.optimizer, generations=int(s.generations), popsize=s.popsize,
            sigma0=float(s.sigma0), seed=int(s.seed), init=init, optimizer_options=dict(s.optimizer_options or {}),
            backend=backend, contexts=contexts if isinstance(contexts, ContextLearning) else None,
        )  # fmt: skip

    @property
    def scenario(self) -> Scenario:
        """The mission."""
        return self.problem.scenario

    @property
    def controller(self) -> Controller:
        """The controller instance."""
        return self.problem.controller

    @property
    def controller_name(self) -> str:
        """Its registered name (for the manual profile and the result files)."""
        return self.problem.controller.name

    def learning_problem(self, full_episodes: bool) -> Problem:
        """What the run's evaluators run: its problem on :func:`~softprio_qp.contexts.learning_base`
        of its scenario, to the horizon when ``full_episodes``."""
        problem = (
            self.problem
            if self.contexts is None
            else self.problem.on(learning_base(self.scenario, self.contexts.space))
        )
        return problem.with_stop(not full_episodes)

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
        theta0 = self._initial_candidate()
        return theta0 if policy is None else policy.start(theta0)

    def _initial_candidate(self) -> np.ndarray:
        """:func:`initial_mean` of the priority part; a learned gain starts at its
        ``observer_gain`` (:meth:`~softprio_qp.problem.Problem.extend`) unless ``init`` is a
        whole candidate."""
        problem = self.problem
        if not isinstance(self.init, str):
            return initial_mean(self.scenario, self.n_params, self.init, self.seed, self.controller.name)
        theta0 = initial_mean(self.scenario, problem.n_profile_params, self.init, self.seed, self.controller.name)
        return problem.extend(theta0)

    def build_optimizer(self) -> Method:
        """The optimiser, told at construction everything it may plan with: the budget
        (generations x population) and the scenario's enforced constraints."""
        x0 = self.start()
        pop = self.popsize if self.popsize is not None else default_popsize(x0.size)
        start = Start(
            x0, self.sigma0, self.seed, self.popsize, self.generations * pop, tuple(self.scenario.constraints)
        )
        return build_optimizer(self.optimizer, start, self.optimizer_options)


#: The largest initial exploration: the priority parameters are logits, a step of 1e3 already
#: saturates every profile (a larger one overflows the optimiser's arithmetic mid-run).
MAX_SIGMA0 = 1e3
#: The smallest: a step of 1e-12 on logits of order one moves no profile past rounding, and a
#: subnormal one (2.2e-311) overflows the optimiser's ``1 / sigma`` into NaN mid-run.
MIN_SIGMA0 = 1e-12

#: The most generations a run may ask for (a million generations of 10 candidates is already
#: ten million rollouts).
MAX_GENERATIONS = 1_000_000


def _whole(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def check_numbers(
    generations: Any, popsize: Any, sigma0: Any, seed: Any, optimizer: Any, optimizer_options: Any
) -> None:
    """The run's numbers and optimiser, checked alike wherever they come from (the command line,
    the API, a checkpoint): whole numbers where counts are, a ``sigma0`` in ``[MIN_SIGMA0, MAX_SIGMA0]``, a known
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
    check_number("sigma0 (the initial exploration)", sigma0, MIN_SIGMA0, MAX_SIGMA0)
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
        if key in ROUTED_OPTIONS:
            raise ConfigurationError(
                f"optimizer option {key!r} is the run's own: give it as {ROUTED_OPTIONS[key]} "
                "(one check, whatever the route)"
            )


#: The optimiser options that are the run's own settings, and how to give them: one route, one check.
ROUTED_OPTIONS = {
    "popsize": "--popsize / Search(popsize=...)",
    "seed": "--seed / Search(seed=...)",
    "sigma0": "--sigma0 / Search(sigma0=...)",
    "maxiter": "--generations / Search(generations=...)",
}


def _typed_option(value: Any) -> bool:
    if value is None or isinstance(value, bool):
        return True
    if isinstance(value, (int, np.integer)):
        return abs(int(value)) < 2**63
    if isinstance(value, (float, np.floating)):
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
        # a whole number of any size (a hand-edited checkpoint's): no float division, which overflows
        size = f"{needed // 2**30} GiB" if needed >= 2**40 else f"{needed / 2**30:.1f} GiB"
        shown = str(popsize) if len(str(popsize)) <= 20 else f"{str(popsize)[:12]}... ({len(str(popsize))} digits)"
        raise ConfigurationError(
            f"popsize {shown} needs about {size} per generation, more than a quarter "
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
    x0 = float_array(init, "init vector")
    if x0.shape != (n_params,):
        raise ConfigurationError(f"init vector must have {n_params} entries, got shape {x0.shape}")
    return x0
