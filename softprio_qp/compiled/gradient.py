"""The exact gradient of a smooth loss of a compiled episode (reverse mode through the horizon).

The loss is the fitness without its -1 cliff plus weighted squared constraint violations (in
units of :data:`~softprio_qp.constraints.SCALES`); its gradient with respect to the priority
parameters is CasADi's reverse-mode derivative of the folded step, compiled once per engine.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..constraints import CONSTRAINTS, SCALES
from ..errors import ConfigurationError
from ..records import Evaluation
from .build import build_library

if TYPE_CHECKING:
    from .rollout import CasadiRollout


def smooth_loss(engine: CasadiRollout, final: ca.MX, weights: ca.MX) -> ca.MX:
    """A differentiable loss of the accumulators: ``-phi`` without its -1 cliff, plus
    ``weights[c] / T`` times the summed squared violations of each enforced constraint (in units
    of :data:`~softprio_qp.constraints.SCALES`)."""
    index, base = engine.layout.index, 2 * engine.nv
    fitness = engine.scenario.fitness
    loss = -fitness.from_accumulators([final[base + i] for i in range(engine.layout.n_fitness)])
    for i, name in enumerate(CONSTRAINTS):
        if name in engine.scenario.constraints:
            loss += weights[i] / engine.n_steps * final[index[f"penalty-{name}"]] / SCALES[name] ** 2
    return loss


def value_and_gradient(
    engine: CasadiRollout, params: np.ndarray, weights: Sequence[float]
) -> tuple[float, np.ndarray, Evaluation]:
    """The smooth loss of ``params``, its exact gradient (reverse mode through the whole
    episode) and the real evaluation of the same forward pass. Compiles the gradient on first
    use.

    Raises:
        ConfigurationError: For a controller with a QP (DAQP's solution is not differentiated).
    """
    if engine.with_qp:
        raise ConfigurationError(
            f"the gradient goes through closed forms only; {engine.controller.name!r} solves a QP per step"
        )
    theta = engine.priorities.check(params)
    if engine._gradient is None:
        engine._gradient = _compile(engine)
    loss, grad, final = engine._gradient(theta, engine.x0, engine.data, engine.param_values, np.asarray(weights, float))
    row = np.asarray(final, dtype=float).ravel()
    return float(loss), np.asarray(grad, dtype=float).ravel(), engine.summarise(row)


def _compile(engine: CasadiRollout) -> ca.Function:
    pi = ca.MX.sym("pi", engine.n_params)
    x0 = ca.MX.sym("x0", engine.layout.n_x)
    data = ca.MX.sym("data", engine.data.shape[0], engine.n_steps)
    p = ca.MX.sym("p", engine.n_p)
    weights = ca.MX.sym("w", len(CONSTRAINTS))
    x_last = engine._lean.fold(engine.n_steps)(x0, data, pi, p)
    final = engine._terminal_sx(x_last, p)[0]
    loss = smooth_loss(engine, final, weights)
    fn = ca.Function("softprio_gradient", [pi, x0, data, p, weights], [loss, ca.gradient(loss, pi), final])
    # -O1: the adjoint code is 4x the forward one; -O3 took 2.3x longer to compile here for no
    # faster code (6.7 vs 7.6 ms per 300-step gradient, jaco-wall)
    library, _, seconds = build_library([fn], "softprio_gradient", engine.cache, optimise="-O1")
    engine.compile_seconds += seconds
    return ca.external("softprio_gradient", str(library))
