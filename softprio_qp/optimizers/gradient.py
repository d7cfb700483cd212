"""``casadi-gradient``: quasi-Newton search on exact gradients of a smooth fitness.

The compiled closed loop (:mod:`softprio_qp.compiled`) is differentiated by CasADi in reverse
mode through all the steps of the episode, giving the gradient of a *smooth* variant of the
fitness (:func:`~softprio_qp.compiled.gradient.smooth_loss`: the paper's cost
without its -1 cliff, plus penalties ``mu / T sum_t (violation / scale)^2`` of the enforced
constraints). SciPy's L-BFGS-B minimises it; every point it evaluates also gives the real,
non-smooth fitness from the same forward pass, and the best real fitness is the result.
A gradient evaluation counts as two rollouts (one forward, one backward pass).

It is not a population method: it implements
:class:`~softprio_qp.optimizers.base.GradientOptimizer`, and the learning loop calls
:meth:`CasadiGradient.run` instead of ``ask``/``tell``, one report per L-BFGS iteration.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import minimize

from ..errors import ConfigurationError
from .base import BestTracker, GradientOptimizer, GradientProblem, OnIteration, Start, register
from .cmaes import check_start

if TYPE_CHECKING:
    from ..records import Evaluation


class _Stop(Exception):
    pass


@register("casadi-gradient")
class CasadiGradient(GradientOptimizer):
    """L-BFGS-B on the smooth fitness, with CasADi's exact gradients.

    Args:
        start: Starting point and ``sigma0``, the largest change of any parameter from it (box
            bounds ``x0 +- 20 sigma0`` keep the logits in a sensible range); the seed, the
            population, the budget and the constraints are not used (the search is deterministic
            and the penalties cover every enforced constraint of the compiled loss).
        penalty: Weight ``mu`` of the squared constraint violations.
        options: Further options of ``scipy.optimize.minimize(method="L-BFGS-B")``.
    """

    def __init__(self, start: Start, penalty: float = 10.0, **options: Any) -> None:
        self.x0 = check_start(start.x0, start.sigma0, "casadi-gradient")
        if not penalty >= 0.0:
            raise ConfigurationError(f"penalty must be non-negative, got {penalty}")
        self.sigma0 = float(start.sigma0)
        self.penalty = float(penalty)
        self.options = options
        self._best = BestTracker(self.x0)
        self.forward_passes = 0
        self.backward_passes = 0

    @property
    def weights(self) -> list[float]:
        """Penalty weight per constraint (collision, joint, torque, velocity)."""
        return [self.penalty] * 4

    def run(self, problem: GradientProblem, iterations: int, on_iteration: OnIteration) -> None:
        """Minimise; after each iteration call ``on_iteration(points, evaluations)`` with the
        points evaluated since the last call, which may return ``False`` to stop."""
        pending: list[Evaluation] = []
        points: list[np.ndarray] = []

        def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
            loss, grad, evaluation = problem(x)
            self.forward_passes += 1
            self.backward_passes += 1
            pending.append(evaluation)
            points.append(np.array(x))
            self._best.update([x], [-evaluation.fitness])
            if not np.isfinite(loss) or not np.all(np.isfinite(grad)):
                return 1e3, np.zeros_like(x)  # a diverged episode: a wall for the line search
            return loss, grad

        def callback(x: np.ndarray) -> None:
            done = on_iteration(list(points), list(pending))
            pending.clear()
            points.clear()
            if done is False:
                raise _Stop

        span = 20.0 * self.sigma0
        bounds = [(v - span, v + span) for v in self.x0]
        options = {"maxiter": int(iterations), "maxfun": 4 * int(iterations) + 10}
        options.update(self.options)
        try:
            minimize(fun, self.x0, jac=True, method="L-BFGS-B", bounds=bounds, callback=callback, options=options)
        except _Stop:
            pass
        if pending:
            on_iteration(list(points), list(pending))

    @property
    def best(self) -> tuple[np.ndarray, float]:
        return self._best.value
