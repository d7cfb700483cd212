"""``cmaes-1p1-constrained``: the (1+1)-CMA-ES with constrained covariance adaptation.

After Arnold & Hansen, "A (1+1)-CMA-ES for constrained optimisation" (GECCO 2012), the method
the authors of the paper's follow-up work learned task priorities with (Humanoids 2017, 2018;
Charbonneau et al., Humanoids 2018). One offspring per iteration, ``y = x + sigma A z`` with
``C = A A'`` held as its Cholesky factor ``A``:

* **infeasible** offspring are rejected without a look at the objective; each violated
  constraint ``j`` keeps a fading record of the directions that violated it,
  ``v_j <- (1 - c_c) v_j + c_c A z``, and the factor shrinks along them,
  ``A <- A - beta / #violated * sum_j v_j w_j' / (w_j' w_j)`` with ``w_j = A^-1 v_j``: the
  search stops stepping into the constraint instead of only being told it did;
* a **successful** feasible offspring (no worse than the parent) replaces it, extends the
  evolution path ``s <- (1 - c) s + sqrt(c (2 - c)) A z`` and updates the factor along it
  (the rank-one update of the (1+1)-CMA-ES in Cholesky form, Igel, Suttorp & Hansen 2006);
* an offspring worse than its fifth-order ancestor (the parent four replacements before the
  current one) shrinks the factor along ``A z`` (the active update of Arnold & Hansen 2010);
* the step size follows the smoothed success rule of the (1+1)-CMA-ES: every feasible offspring
  updates the success rate ``P_succ <- (1 - c_P) P_succ + c_P 1[success]`` (``c_P = 1/12``,
  starting at the target) and then ``sigma <- sigma exp((P_succ - P) / (d (1 - P)))``, with
  target success rate ``P = 2/11`` and damping ``d = 1 + n/2``. (An earlier version adapted
  ``sigma`` on the raw indicator ``1[success]``: a noisier rule than the published one.)

Constants (``n`` parameters): ``c = 2 / (n + 2)``, ``c_cov+ = 2 / (n^2 + 6)``,
``c_cov- = 0.4 / (n^1.6 + 1)``, ``c_c = 1 / (n + 2)``, ``beta = 0.1 / (n + 2)``, ``c_P = 1/12``.

This module was written from the published algorithm, not from anyone's code; each constant is
an attribute of the optimiser (``damping``, ``c_path``, ``c_plus``, ``c_minus``,
``c_constraint``, ``beta``, ``target_success``, ``c_success``).

The method assumes a feasible start, which a random profile seldom is (none of jaco-wall's).
Until a first feasible offspring is seen, the same (1+1)-CMA-ES minimises the summed violation
``sum_j max(g_j, 0)`` (unconstrained); the first feasible point becomes the parent, with the
step size and the factor it has learnt. Constraint values come from the rollout's margins as for
``cmaes-constrained`` (:func:`~softprio_qp.optimizers.constrained.constraint_values`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigurationError
from .base import BestTracker, Optimizer, Start, losses, register, seed_for
from .cmaes import check_start
from .constrained import constraint_values

if TYPE_CHECKING:
    from ..records import Evaluation

#: Parent fitnesses kept for the active update (the offspring is compared with the oldest).
ANCESTORS = 5


@register("cmaes-1p1-constrained")
class OnePlusOneConstrained(Optimizer):
    """The (1+1)-CMA-ES with constrained covariance adaptation (one candidate per generation).

    Args:
        start: Initial point, step size, seed and the constraint names whose margins are
            handled (collision, joint and torque limits when empty); the population (always 1)
            and the budget are not used.
        min_sigma: Stop when the step size falls below this.

    The first generation evaluates the start itself.
    """

    name = "cmaes-1p1-constrained"
    uses_constraints = True
    target_success = 2.0 / 11.0
    #: the smoothing of the success rate (Arnold & Hansen 2012's ``c_P``)
    c_success = 1.0 / 12.0

    def __init__(self, start: Start, min_sigma: float = 1e-10) -> None:
        self.x = check_start(start.x0, start.sigma0, self.name).copy()
        n = self.x.size
        self.constraints = start.constraints or ("collision", "joint-limit", "torque-limit")
        self.damping = 1.0 + n / 2.0
        self.c_path = 2.0 / (n + 2.0)
        self.c_plus = 2.0 / (n**2 + 6.0)
        self.c_minus = 0.4 / (n**1.6 + 1.0)
        self.c_constraint = 1.0 / (n + 2.0)
        self.beta = 0.1 / (n + 2.0)
        self.sigma = float(start.sigma0)
        self.success_rate = self.target_success
        self.min_sigma = float(min_sigma)
        self.factor = np.eye(n)
        self.path = np.zeros(n)
        self.records = np.zeros((len(self.constraints) + 1, n))  # v_j, and one for a failed loop
        self.loss = np.inf  # the parent's objective (its violation until it is feasible)
        self.feasible = False
        self.ancestors: list[float] = []
        self.iterations = 0
        self._rng = np.random.default_rng(seed_for(start.seed))
        self._pending: np.ndarray | None = None
        self._best = BestTracker(self.x)

    @property
    def popsize(self) -> int:
        return 1

    @property
    def best(self) -> tuple[np.ndarray, float]:
        return self._best.value

    def stop(self) -> dict[str, Any]:
        return {"tolsigma": self.sigma} if self.sigma < self.min_sigma else {}

    def ask(self) -> list[np.ndarray]:
        if self.iterations == 0:
            self._pending = np.zeros_like(self.x)
            return [self.x.copy()]
        self._pending = self._rng.standard_normal(self.x.size)
        return [self.x + self.sigma * self.factor @ self._pending]

    def tell(self, candidates: Sequence[np.ndarray], evaluations: Sequence[Evaluation]) -> None:
        if self._pending is None or len(candidates) != 1 or len(evaluations) != 1:
            raise ConfigurationError(f"{self.name} is told one evaluation for the one candidate it asked for")
        z, self._pending = self._pending, None
        y, evaluation = np.asarray(candidates[0], dtype=float), evaluations[0]
        self._best.update([y], losses([evaluation]))
        values = np.asarray(constraint_values(evaluation, self.constraints))
        violated = values > 0.0
        first = self.iterations == 0
        self.iterations += 1
        if first:
            self._accept_start(y, evaluation, values)
        elif self.feasible and violated.any():
            self._shrink_along_constraints(z, violated)
        elif self.feasible or evaluation.feasible:
            objective = -float(evaluation.fitness) if evaluation.feasible else np.inf
            if not self.feasible:  # the first feasible point: the constrained search begins
                self.feasible, self.ancestors = True, []
                self._success(y, z, objective)
            else:
                self._compare(y, z, objective)
        else:  # still searching for feasibility: minimise the summed violation
            self._compare(y, z, float(np.sum(np.maximum(values, 0.0))))

    # -- the updates ----------------------------------------------------------------------------
    def _accept_start(self, y: np.ndarray, evaluation: Evaluation, values: np.ndarray) -> None:
        self.feasible = bool(evaluation.feasible)
        self.loss = -float(evaluation.fitness) if self.feasible else float(np.sum(np.maximum(values, 0.0)))
        self.ancestors = [self.loss]
        self.x = y

    def _compare(self, y: np.ndarray, z: np.ndarray, objective: float) -> None:
        if objective <= self.loss:
            self._success(y, z, objective)
            return
        if len(self.ancestors) >= ANCESTORS and objective > self.ancestors[0]:
            self._active_update(z)
        self._adapt_sigma(False)

    def _success(self, y: np.ndarray, z: np.ndarray, objective: float) -> None:
        self.x, self.loss = y, objective
        self.ancestors = [*self.ancestors, objective][-ANCESTORS:]
        c, c_plus = self.c_path, self.c_plus
        self.path = (1.0 - c) * self.path + np.sqrt(c * (2.0 - c)) * (self.factor @ z)
        w = np.linalg.solve(self.factor, self.path)
        ww = float(w @ w)
        if ww > 0.0:
            a = np.sqrt(1.0 - c_plus)
            b = a / ww * (np.sqrt(1.0 + c_plus * ww / (1.0 - c_plus)) - 1.0)
            self.factor = a * self.factor + b * np.outer(self.path, w)
        self._adapt_sigma(True)

    def _active_update(self, z: np.ndarray) -> None:
        zz = float(z @ z)
        c_minus = self.c_minus
        if 1.0 < c_minus * (2.0 * zz - 1.0):
            c_minus = 1.0 / (2.0 * zz - 1.0)
        a = np.sqrt(1.0 + c_minus)
        b = a / zz * (np.sqrt(1.0 - c_minus * zz / (1.0 + c_minus)) - 1.0)
        self.factor = a * self.factor + b * np.outer(self.factor @ z, z)

    def _shrink_along_constraints(self, z: np.ndarray, violated: np.ndarray) -> None:
        step = self.factor @ z
        change = np.zeros_like(self.factor)
        for j in np.flatnonzero(violated):
            self.records[j] = (1.0 - self.c_constraint) * self.records[j] + self.c_constraint * step
            w = np.linalg.solve(self.factor, self.records[j])
            change += np.outer(self.records[j], w) / float(w @ w)
        self.factor = self.factor - self.beta / int(violated.sum()) * change

    def _adapt_sigma(self, success: bool) -> None:
        """The smoothed success rule: the success rate fades towards this offspring's outcome,
        and the step size grows when it is above the target, shrinks when below."""
        p, c = self.target_success, self.c_success
        self.success_rate = (1.0 - c) * self.success_rate + c * float(success)
        self.sigma *= float(np.exp((self.success_rate - p) / (self.damping * (1.0 - p))))
