"""CMA-ES (Hansen & Ostermeier 2001) through pycma, as the paper used."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import cma
import numpy as np

from ..errors import ConfigurationError
from .base import BestTracker, Optimizer, Start, losses, register, seed_for

if TYPE_CHECKING:
    from ..records import Evaluation


def cma_options(seed: int, popsize: int | None, options: dict[str, Any]) -> dict[str, Any]:
    """pycma options with a private, picklable random stream derived from ``seed``.

    pycma draws from ``numpy.random`` unless given ``randn``; a ``RandomState`` of its own keeps
    the run independent of any other user of the global stream and travels with the pickled
    strategy, so a checkpointed run resumes exactly. (pycma treats seed 0 as "from the clock":
    every integer is mapped to a fixed positive seed first.)
    """
    cma_seed = seed_for(seed)
    opts: dict[str, Any] = {
        "seed": cma_seed,
        "randn": np.random.RandomState(cma_seed).randn,
        "verbose": -9,
        "verb_log": 0,
        "verb_disp": 0,
    }
    if popsize is not None:
        opts["popsize"] = int(popsize)
    opts.update(options)
    return opts


def check_start(x0: np.ndarray, sigma0: float, what: str) -> np.ndarray:
    x0 = np.asarray(x0, dtype=float)
    if x0.ndim != 1 or x0.size < 2:
        raise ConfigurationError(f"{what} needs a parameter vector of at least 2 entries")
    if not sigma0 > 0.0:
        raise ConfigurationError(f"sigma0 must be positive, got {sigma0}")
    return x0


class PycmaStrategy(Optimizer):
    """What the pycma optimisers share: the strategy, its population, ``ask``, ``stop``, the best."""

    def _start(self, start: Start, options: dict[str, Any]) -> None:
        x0 = check_start(start.x0, start.sigma0, self.name)
        if start.popsize is not None and start.popsize < 2:
            raise ConfigurationError(f"{self.name} needs a population of at least 2, got {start.popsize}")
        unknown = sorted(set(options) - set(cma.CMAOptions()))
        if unknown:
            raise ConfigurationError(
                f"{self.name} has no option {', '.join(map(repr, unknown))}: its options are pycma's "
                "(cma.CMAOptions(), e.g. 'tolfun', 'CMA_active') and those of its constructor"
            )
        self._es = cma.CMAEvolutionStrategy(x0, float(start.sigma0), cma_options(start.seed, start.popsize, options))
        self._best = BestTracker(x0)

    @property
    def popsize(self) -> int:
        return int(self._es.popsize)

    def ask(self) -> list[np.ndarray]:
        return [np.asarray(x, dtype=float) for x in self._es.ask()]

    def stop(self) -> dict[str, Any]:
        return dict(self._es.stop())

    @property
    def mean(self) -> np.ndarray:
        """The search distribution's mean."""
        return np.asarray(self._es.mean, dtype=float)

    @property
    def best(self) -> tuple[np.ndarray, float]:
        return self._best.value


@register("cmaes")
class CMAES(PycmaStrategy):
    """pycma's ``CMAEvolutionStrategy`` behind the ask/tell interface.

    Args:
        start: Initial mean, step size (the paper's "exploration rate"), seed and population
            (pycma's default ``4 + 3 ln(n)`` when ``None``); the budget and the constraints are
            not used (infeasible candidates have fitness -1).
        options: Further pycma options.
    """

    def __init__(self, start: Start, **options: Any) -> None:
        self._start(start, options)

    def tell(self, candidates: Sequence[np.ndarray], evaluations: Sequence[Evaluation]) -> None:
        values = losses(evaluations)
        self._es.tell([np.asarray(c) for c in candidates], values)
        self._best.update(candidates, values)
