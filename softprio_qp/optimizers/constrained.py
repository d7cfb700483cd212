"""``cmaes-constrained``: CMA-ES on an augmented Lagrangian of the rollout's constraint margins.

The paper's fitness is -1 for any violated constraint: a flat cliff that tells CMA-ES nothing
about how far a candidate is from feasibility, which is why most of its random restarts never
became feasible (11 of 100). Here every candidate is scored by pycma's
``ConstrainedFitnessAL`` (Hansen's augmented-Lagrangian constraint handling, after Atamna,
Auger & Hansen 2016): the objective is the fitness of the *whole* episode (``raw_fitness``,
run to the horizon whatever it violates) and the constraints are the worst margins
``g_c = -margin_c / scale_c <= 0`` of the enforced constraints, plus one for divergence or QP
failure. A violated constraint scores the RMS over the episode of its squared violations summed
over joints or cover spheres, so a shallower, shorter *or smaller* crossing scores better.
Until a first feasible candidate is seen, only the squared violations are minimised
(``find_feasible_first``). The learning loop still reports the paper's fitness.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import cma
import numpy as np

from ..constraints import SCALES
from ..errors import ConfigurationError
from .base import Start, losses, register
from .cmaes import PycmaStrategy

if TYPE_CHECKING:
    from ..records import Evaluation

_FAILED = ("diverged", "qp-failed")
_HUGE = 1e3


def constraint_values(evaluation: Evaluation, names: Sequence[str]) -> list[float]:
    """``g <= 0`` per constraint of ``names``, and one for failure of the loop.

    A satisfied constraint gives ``g = -margin / scale`` (its worst slack); a violated one the
    root mean square of its violation over the episode,
    ``sqrt(sum_t sum_i min(m_ti, 0)^2 / T) / scale`` (``i`` over joints or cover spheres), when the
    evaluation carries it: a shallower, shorter *or smaller* violation scores better, where the
    worst margin alone stays flat (a link that cuts the wall by 8 cm at its worst moment cuts
    it by 8 cm for most nearby profiles too).
    """
    values = []
    steps = max(int(evaluation.steps), 1)
    for name in names:
        margin = float(evaluation.margins.get(name, np.inf))
        scale = SCALES.get(name, 1.0)
        violation = evaluation.violations.get(name)
        if np.isnan(margin):
            value = _HUGE
        elif margin < 0.0 and violation is not None and violation > 0.0:
            value = float(np.sqrt(violation / steps)) / scale
        else:
            value = -margin / scale
        values.append(float(np.clip(value, -_HUGE, _HUGE)))
    values.append(1.0 if evaluation.reason in _FAILED else -1.0)
    return values


class _SilentAugmentedLagrangian(cma.constraints_handler.AugmentedLagrangian):  # type: ignore[misc]
    """pycma's augmented Lagrangian without its data loggers: pycma 4.x builds them in the
    constructor, before ``ConstrainedFitnessAL(logging=0)`` can switch them off, and they create
    an ``outcmaes/`` folder in the current directory."""

    def _init_(self) -> None:
        self.logging = 0
        super()._init_()


@register("cmaes-constrained")
class ConstrainedCMAES(PycmaStrategy):
    """CMA-ES with augmented-Lagrangian handling of the per-constraint margins.

    Args:
        start: Initial mean, step size, seed, population, and the constraint names whose
            margins are handled (the learning loop passes the scenario's enforced ones;
            collision, joint and torque limits when empty).
        find_feasible_first: Minimise only the violations until a feasible candidate is seen.
        options: Further pycma options.
    """

    uses_constraints = True

    def __init__(self, start: Start, find_feasible_first: bool = True, **options: Any) -> None:
        self._start(start, options)
        self.constraints = start.constraints or ("collision", "joint-limit", "torque-limit")
        self._values: dict[bytes, tuple[float, list[float]]] = {}
        self._al = cma.ConstrainedFitnessAL(
            self._objective,
            self._constraints,
            find_feasible_first=find_feasible_first,
            archives=False,
            logging=0,  # pycma would write outcmaes/ logs into the working directory
        )
        self._al._al = _SilentAugmentedLagrangian(self._es.N)  # ... and its own loggers too

    # ConstrainedFitnessAL evaluates f and g itself; here they are read from the rollouts.
    def _objective(self, x: np.ndarray) -> float:
        return self._values[np.asarray(x, dtype=float).tobytes()][0]

    def _constraints(self, x: np.ndarray) -> list[float]:
        return self._values[np.asarray(x, dtype=float).tobytes()][1]

    def tell(self, candidates: Sequence[np.ndarray], evaluations: Sequence[Evaluation]) -> None:
        if len(evaluations) != len(candidates):
            raise ConfigurationError("cmaes-constrained needs the evaluations (margins) of every candidate")
        self._values = {
            np.asarray(c, dtype=float).tobytes(): (-float(e.raw_fitness), constraint_values(e, self.constraints))
            for c, e in zip(candidates, evaluations)
        }
        with warnings.catch_warnings():  # pycma warns when a generation's f and g do not vary
            warnings.filterwarnings("ignore", message="iqr", category=UserWarning)
            penalised = [float(self._al(np.asarray(c, dtype=float))) for c in candidates]
            self._es.tell([np.asarray(c) for c in candidates], penalised)
            self._al.update(self._es)
        self._values = {}
        self._best.update(candidates, losses(evaluations))
