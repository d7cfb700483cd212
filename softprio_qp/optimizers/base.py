"""The ask/tell optimiser interface and the optimiser registry.

Optimisers *minimise* a loss; the learning loop passes ``loss = -fitness``, and, to those that
ask for it (``uses_constraints``), every candidate's :class:`~softprio_qp.evaluation.Evaluation`
with its per-constraint margins. A new optimiser registers by decorator (or by an entry point
in the group ``softprio_qp.optimizers``)::

    from softprio_qp.optimizers import Optimizer, register

    @register("my-opt")
    class MyOptimizer(Optimizer):
        def __init__(self, x0, sigma0, seed, popsize=None, budget=None): ...
        def ask(self): ...
        def tell(self, candidates, losses, evaluations=None): ...

Besides the registered names, ``nevergrad:<Name>`` builds any optimiser of nevergrad's
registry (:class:`~softprio_qp.optimizers.nevergrad.Nevergrad`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..registry import Registry

if TYPE_CHECKING:
    from ..evaluation import Evaluation


class Optimizer(ABC):
    """Ask/tell minimiser of a loss over parameter vectors.

    Implementations take ``(x0, sigma0, seed, popsize=None, budget=None, **options)`` in their
    constructor; ``budget`` is the number of evaluations the run will make (some optimisers
    plan with it) and may be ignored. An optimiser must be picklable: checkpoints pickle it,
    and a resumed run must continue exactly where it stopped (keep random state inside it).

    Attributes:
        uses_constraints: Whether :meth:`tell` needs the evaluations (margins, raw fitness);
            the learning loop then runs every episode to the horizon.
    """

    name: str = "optimizer"
    uses_constraints: bool = False

    @abstractmethod
    def ask(self) -> list[np.ndarray]:
        """Candidates of the next generation."""

    @abstractmethod
    def tell(
        self,
        candidates: Sequence[np.ndarray],
        losses: Sequence[float],
        evaluations: Sequence[Evaluation] | None = None,
    ) -> None:
        """Report the losses (and evaluations) of the candidates of the last :meth:`ask`."""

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


REGISTRY: Registry[Optimizer] = Registry("optimizer", "softprio_qp.optimizers")
register = REGISTRY.register
NEVERGRAD_PREFIX = "nevergrad:"


def resolve(name: str) -> Callable[..., Optimizer]:
    """The factory of optimiser ``name`` (a registered name or ``nevergrad:<Name>``).

    Raises:
        UnknownNameError: Listing the registered optimisers, or close nevergrad names.
    """
    if name.startswith(NEVERGRAD_PREFIX):
        from .nevergrad import Nevergrad, check_name

        ng_name = name[len(NEVERGRAD_PREFIX) :]
        check_name(ng_name)

        def factory(**options: Any) -> Optimizer:
            return Nevergrad(ng_name, **options)

        return factory
    return REGISTRY.get(name)


def make(name: str, **options: Any) -> Optimizer:
    """Build the optimiser ``name`` (a registered name or ``nevergrad:<Name>``).

    Raises:
        UnknownNameError: Listing the valid names.
    """
    return resolve(name)(**options)


def names() -> list[str]:
    """Names of the registered optimisers, and the ``nevergrad:<Name>`` family."""
    return [*REGISTRY.names(), f"{NEVERGRAD_PREFIX}<Name>"]
