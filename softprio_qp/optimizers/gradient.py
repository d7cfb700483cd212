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
from .base import BestTracker, GradientOptimizer, GradientProblem, OnIteration, Population, Start, register
from .cmaes import check_start

if TYPE_CHECKING:
    from ..records import Evaluation


#: The options of ``scipy.optimize.minimize(method="L-BFGS-B")`` passed through.
LBFGSB_OPTIONS = ("maxcor", "ftol", "gtol", "eps", "maxfun", "maxiter", "maxls", "finite_diff_rel_step")


class _Stop(Exception):
    pass


@register("casadi-gradient")
class CasadiGradient(GradientOptimizer):
    """L-BFGS-B on the smooth fitness, with CasADi's exact gradients.

    Args:
        start: Starting point and ``sigma0``, the unit of ``span``; the seed, the population,
            the budget and the constraints are not used (the search is deterministic and the
            penalties cover every enforced constraint of the compiled loss).
        penalty: Weight ``mu`` of the squared constraint violations.
        smooth_effort: Temperature of the log-sum-exp that stands for a max-norm effort in the
            smooth loss, a fraction of ``u_max`` (0: the maximum itself, a kink; see
            :mod:`softprio_qp.compiled.gradient`). The real fitness is still the one reported.
        span: Box bounds ``x0 +- span sigma0`` on the parameters (logits): a wall for the line
            search. At the earlier 20 the kuka-table optimum was cut off: its best profile
            saturates several logits beyond ``x0 +- 10`` (``sigma0 = 0.5``).
        options: Further options of ``scipy.optimize.minimize(method="L-BFGS-B")``.
    """

    def __init__(
        self, start: Start, penalty: float = 10.0, smooth_effort: float = 0.0, span: float = 60.0, **options: Any
    ) -> None:
        self.x0 = check_start(start.x0, start.sigma0, "casadi-gradient")
        if not penalty >= 0.0:
            raise ConfigurationError(f"penalty must be non-negative, got {penalty}")
        if not smooth_effort >= 0.0:
            raise ConfigurationError(f"smooth_effort must be non-negative (a fraction of u_max), got {smooth_effort}")
        self.sigma0 = float(start.sigma0)
        self.penalty = float(penalty)
        self.smooth_effort = float(smooth_effort)
        if not span > 0.0:
            raise ConfigurationError(f"span must be positive (in units of sigma0), got {span}")
        self.span = float(span)
        unknown = sorted(set(options) - set(LBFGSB_OPTIONS))
        if unknown:
            raise ConfigurationError(
                f"casadi-gradient has no option {', '.join(map(repr, unknown))}; its options: penalty, "
                f"smooth_effort, span and SciPy's L-BFGS-B options {', '.join(LBFGSB_OPTIONS)}"
            )
        self.options = options
        self._best = BestTracker(self.x0)
        self.forward_passes = 0
        self.backward_passes = 0

    @property
    def weights(self) -> list[float]:
        """Penalty weight per constraint (collision, joint, torque, velocity)."""
        return [self.penalty] * 4

    def run(
        self, problem: GradientProblem, iterations: int, on_iteration: OnIteration, evaluate: Population | None = None
    ) -> None:
        """Minimise; after each iteration call ``on_iteration(points, evaluations)`` with the
        points evaluated since the last call, which may return ``False`` to stop (``evaluate``
        is not used)."""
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

        span = self.span * self.sigma0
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
