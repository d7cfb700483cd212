"""``cmaes+gradient``: population search for the basin, exact gradients to finish, in one run.

CMA-ES (:class:`~softprio_qp.optimizers.cmaes.CMAES`; in ``cmaes-1p1-constrained+gradient`` the
(1+1)-CMA-ES with constrained covariance adaptation, for random starts, whose basin must first
be feasible) runs ``population`` generations from the start; then ``casadi-gradient``
(:class:`~softprio_qp.optimizers.gradient.CasadiGradient`) starts from the best feasible
candidate the search found (CMA-ES's mean when none was feasible) and runs the rest of the
iterations. The first phase is what a bad start needs — a basin the smooth loss's gradient
would not reach on its own (kuka-table's ``ghc``: from the manual profile the gradient stops in
a local optimum CMA-ES's 40 generations beat); the second is what a population method does
slowly: the last digits of a smooth optimum. Both phases' rollouts are counted (a gradient
evaluation is two). Like ``casadi-gradient`` it needs the compiled backend and cannot be resumed.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigurationError
from .base import (
    BestTracker,
    GradientOptimizer,
    GradientProblem,
    OnIteration,
    Optimizer,
    Population,
    Start,
    losses,
    register,
)
from .cmaes import CMAES
from .gradient import CasadiGradient


@register("cmaes+gradient")
class CMAESThenGradient(GradientOptimizer):
    """Search generations (CMA-ES), then L-BFGS on the compiled gradient from the best of them.

    Args:
        start: Start, step size, seed and population of the CMA-ES phase; the gradient phase's
            box is ``span`` times the same ``sigma0`` around its own start.
        population: Generations of the search phase.
        penalty, smooth_effort, span: The gradient phase's options
            (:class:`~softprio_qp.optimizers.gradient.CasadiGradient`).
    """

    #: The search phase's optimiser (a registered ask/tell name).
    search = "cmaes"

    def __init__(
        self,
        start: Start,
        population: int = 10,
        penalty: float = 10.0,
        smooth_effort: float = 0.0,
        span: float = 60.0,
    ) -> None:
        if int(population) < 1:
            raise ConfigurationError(f"population must be at least 1 generation, got {population}")
        self.start = start
        self.population = int(population)
        from .lookup import make  # the registry's names (lookup imports this module's siblings)

        search = make(self.search, start.x0, start.sigma0, start.seed, start.popsize, None, start.constraints)
        if isinstance(search, GradientOptimizer):
            raise ConfigurationError(f"{self.name} searches with an ask/tell optimiser, not {self.search!r}")
        self._search: Optimizer = search
        self.uses_constraints = self._search.uses_constraints
        self.gradient_options = {"penalty": penalty, "smooth_effort": smooth_effort, "span": span}
        self._gradient = CasadiGradient(start, **self.gradient_options)  # its options checked before any rollout
        self.smooth_effort = self._gradient.smooth_effort  # the gradient phase's, for its loss
        self._best = BestTracker(np.asarray(start.x0, dtype=float))
        self.forward_passes = 0
        self.backward_passes = 0

    @property
    def weights(self) -> list[float]:
        """Penalty weight per constraint of the gradient phase."""
        return self._gradient.weights

    def run(
        self, problem: GradientProblem, iterations: int, on_iteration: OnIteration, evaluate: Population | None = None
    ) -> None:
        if evaluate is None:
            raise ConfigurationError(f"{self.name} evaluates populations: learn() passes it the evaluator")
        search = self._search
        for _ in range(min(self.population, int(iterations))):
            candidates = search.ask()
            evaluations = evaluate(candidates)
            search.tell(candidates, evaluations)
            self._best.update(candidates, losses(evaluations))
            self.forward_passes += len(candidates)
            if on_iteration(candidates, evaluations, 1) is False:
                return
        rest = int(iterations) - self.population
        if rest <= 0:
            return
        x, loss = self._best.value
        origin = x if loss < 1.0 or not isinstance(search, CMAES) else search.mean  # loss 1: none feasible
        finish = CasadiGradient(
            Start(origin, self.start.sigma0, self.start.seed),
            **self.gradient_options,
        )
        finish.run(problem, rest, on_iteration)
        self.forward_passes += finish.forward_passes
        self.backward_passes += finish.backward_passes
        self._best.update([finish.best[0]], [finish.best[1]])

    @property
    def best(self) -> tuple[np.ndarray, float]:
        return self._best.value


@register("cmaes-1p1-constrained+gradient")
class OnePlusOneThenGradient(CMAESThenGradient):
    """``population`` iterations (rollouts) of ``cmaes-1p1-constrained``, then L-BFGS on the
    compiled gradient from the best feasible point they found."""

    search = "cmaes-1p1-constrained"
