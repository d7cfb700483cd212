"""The ask/tell optimiser interface and the optimiser registry.

Optimisers *minimise* a loss. The learning loop tells every optimiser the candidates'
:class:`~softprio_qp.records.Evaluation` records; an optimiser reads what it needs — the loss
``-fitness`` (:func:`losses`), or the raw fitness and the per-constraint margins. Everything
it needs to know about the run comes at construction: the start, the step size, the seed,
the population, the budget (evaluations planned) and the scenario's enforced constraints. A
new optimiser registers by decorator (or by an entry point in the group
``softprio_qp.optimizers``)::

    from softprio_qp.optimizers import Optimizer, losses, register

    @register("my-opt")
    class MyOptimizer(Optimizer):
        def __init__(self, start, **options): ...  # start: Start (x0, sigma0, seed, popsize, ...)
        def ask(self): ...
        def tell(self, candidates, evaluations): ...  # losses(evaluations) = -fitness

A method that is not a population method (``casadi-gradient``) implements the explicit second
interface, :class:`GradientOptimizer`.

Besides the registered names, ``nevergrad:<Name>`` builds any optimiser of nevergrad's
registry (:class:`~softprio_qp.optimizers.nevergrad.Nevergrad`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..registry import Registry

if TYPE_CHECKING:
    from ..records import Evaluation


@dataclass(frozen=True)
class Start:
    """What every optimiser is built from.

    Attributes:
        x0: Initial mean (or starting point).
        sigma0: Initial step size, the paper's "exploration rate".
        seed: Seed of the optimiser's sampling (any integer).
        popsize: Candidates per generation, or ``None`` for the optimiser's default.
        budget: Evaluations the run will make (some optimisers plan with it), or ``None``.
        constraints: The scenario's enforced constraints (for optimisers that handle them).
    """

    x0: np.ndarray
    sigma0: float
    seed: int
    popsize: int | None = None
    budget: int | None = None
    constraints: tuple[str, ...] = ()


class Searcher(ABC):
    """What every optimiser is, whichever way it is driven: a minimiser of a loss over
    parameter vectors with a best point so far. Implementations take ``(start: Start,
    **options)`` in their constructor; what a :class:`Start` holds beyond the start itself (the
    budget, the constraints) may be ignored. The learning loop dispatches on the two ways:
    :class:`Optimizer` (ask/tell: the loop asks for populations) and :class:`GradientOptimizer`
    (self-driven: the loop hands it a differentiable problem).

    Attributes:
        uses_constraints: Whether it reads the margins and the raw fitness; the learning loop
            then runs every episode to the horizon.
    """

    name: str = "optimizer"
    uses_constraints: bool = False

    def stop(self) -> dict[str, Any]:
        """Why the optimiser would stop (empty while it would go on)."""
        return {}

    @property
    @abstractmethod
    def best(self) -> tuple[np.ndarray, float]:
        """The best candidate told so far and its loss."""

    @property
    @abstractmethod
    def popsize(self) -> int:
        """Candidates per generation."""


class Optimizer(Searcher):
    """Ask/tell minimiser: the learning loop asks for a population, evaluates it and tells.

    An optimiser must be deterministic given its ``Start`` and what it was told: a resumed run
    rebuilds it and tells it the recorded generations again, then continues exactly where it
    stopped (keep the random state inside the object, seeded from ``start.seed``). With
    :attr:`uses_constraints`, :meth:`tell` reads the margins and the raw fitness.
    """

    @abstractmethod
    def ask(self) -> list[np.ndarray]:
        """Candidates of the next generation."""

    @abstractmethod
    def tell(self, candidates: Sequence[np.ndarray], evaluations: Sequence[Evaluation]) -> None:
        """Report the evaluations of the candidates of the last :meth:`ask`."""


#: ``(params) -> (smooth loss, gradient, real evaluation)``
GradientProblem = Callable[[np.ndarray], "tuple[float, np.ndarray, Evaluation]"]
#: ``(points, evaluations[, passes]) -> False to stop``, called after every iteration; ``passes``
#: is the rollouts each point cost (2, the default, for a gradient: a forward and a backward pass)
OnIteration = Callable[..., "bool | None"]
#: ``(candidates) -> their evaluations``: the learning loop's population evaluator
Population = Callable[[list[np.ndarray]], "list[Evaluation]"]


class GradientOptimizer(Searcher):
    """The second interface: a method that drives its own iterations on a differentiable
    problem instead of asking for populations (it has no ask/tell). The learning loop builds the
    problem from :attr:`weights` and :attr:`smooth_effort` and calls :meth:`run`."""

    #: The temperature of the smooth effort in the gradient's loss, a fraction of ``u_max``
    #: (0: the fitness's own effort term).
    smooth_effort: float = 0.0

    @property
    @abstractmethod
    def weights(self) -> list[float]:
        """Penalty weight of each constraint's violations in the gradient's loss (collision,
        joint, torque, velocity)."""

    @abstractmethod
    def run(
        self, problem: GradientProblem, iterations: int, on_iteration: OnIteration, evaluate: Population | None = None
    ) -> None:
        """Minimise; after each iteration call ``on_iteration(points, evaluations)`` with the
        points evaluated since the last call (and the rollouts per point, when not 2), which may
        return ``False`` to stop. ``evaluate`` runs a population of candidates without their
        gradients (for a method that also samples)."""

    @property
    def popsize(self) -> int:
        return 1


#: An optimiser of either kind (what a run's configuration builds).
Method = Optimizer | GradientOptimizer


def losses(evaluations: Sequence[Evaluation]) -> list[float]:
    """The loss of each evaluation: ``-fitness`` (optimisers minimise)."""
    return [-float(e.fitness) for e in evaluations]


def default_popsize(dimension: int) -> int:
    """CMA-ES's default population ``4 + floor(3 ln n)``."""
    return 4 + int(3 * math.log(max(dimension, 1)))


def seed_for(seed: int, modulus: int = 2**31 - 2) -> int:
    """A positive integer seed derived from any integer (0 included) by ``SeedSequence``."""
    return int(np.random.SeedSequence(int(seed)).generate_state(1)[0] % modulus) + 1


class BestTracker:
    """Keeps the best ``(candidate, loss)`` told so far."""

    def __init__(self, x0: np.ndarray) -> None:
        self.value: tuple[np.ndarray, float] = (np.array(x0, dtype=float), math.inf)

    def update(self, candidates: Sequence[np.ndarray], losses: Sequence[float]) -> None:
        if len(losses) == 0:
            return
        i = int(np.argmin(losses))
        if losses[i] < self.value[1]:
            self.value = (np.array(candidates[i], dtype=float), float(losses[i]))


REGISTRY: Registry[Method] = Registry("optimizer", "softprio_qp.optimizers")
register = REGISTRY.register
