"""The exact gradient of a smooth loss of a compiled episode (reverse mode through the horizon).

The loss is the fitness without its -1 cliff plus weighted squared constraint violations (in
units of :data:`~softprio_qp.constraints.SCALES`); its gradient with respect to the priority
parameters is CasADi's reverse-mode derivative of the folded step, compiled once per engine.
Through a controller's QPs the derivative is the implicit one at the active set DAQP found
(:func:`~softprio_qp.symbolic_qp.differentiable_solution`).

A max-norm effort (``max_t |u_t|_inf``, the KUKA's) is a kink: its gradient moves one torque of
one step at a time. With ``smooth_effort = s > 0`` the loss reads a log-sum-exp of every
``|u_tj|`` instead, ``m + log(sum_tj exp((|u_tj| - m) / (s u_max))) s u_max`` (``m`` the running
maximum, carried beside the state in the gradient's own step), which exceeds the maximum by at
most ``s u_max log(T nv)`` and is smooth; the real fitness is still the one reported.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, cast

import casadi as ca
import numpy as np

from ..constraints import CONSTRAINTS, SCALES
from ..errors import ConfigurationError
from ..records import Evaluation
from .build import build_library
from .qp import split_step

if TYPE_CHECKING:
    from .rollout import CasadiRollout


def smooth_loss(engine: CasadiRollout, final: ca.MX, weights: ca.MX, soft_effort: ca.MX | None = None) -> ca.MX:
    """A differentiable loss of the accumulators: ``-phi`` without its -1 cliff (with the effort
    ``soft_effort`` in place of a max-norm one, when given), plus ``weights[c] / T`` times the
    summed squared violations of each enforced constraint (in units of
    :data:`~softprio_qp.constraints.SCALES`)."""
    index, base = engine.layout.index, engine.layout.n_state
    fitness = engine.scenario.fitness
    acc = [final[base + i] for i in range(engine.layout.n_fitness)]
    loss = -(fitness.from_accumulators(acc) if soft_effort is None else fitness.smoothed(acc, soft_effort))
    for i, name in enumerate(CONSTRAINTS):
        if name in engine.scenario.constraints:
            loss += weights[i] / engine.n_steps * final[index[f"penalty-{name}"]] / SCALES[name] ** 2
    return cast("ca.MX", loss)


def value_and_gradient(
    engine: CasadiRollout, params: np.ndarray, weights: Sequence[float], smooth_effort: float = 0.0
) -> tuple[float, np.ndarray, Evaluation]:
    """The smooth loss of ``params``, its exact gradient (reverse mode through the whole
    episode) and the real evaluation of the same forward pass. Compiles the gradient on first
    use (one library with and one without ``smooth_effort``; its value is an input).

    Args:
        engine: The compiled rollout.
        params: Priority parameters.
        weights: Penalty weight per constraint of :data:`~softprio_qp.constraints.CONSTRAINTS`.
        smooth_effort: Temperature ``s`` of the log-sum-exp effort, a fraction of ``u_max``
            (0: the fitness's own effort).

    Raises:
        ConfigurationError: For a negative ``smooth_effort``, or a positive one when the
            scenario's fitness has no max-norm effort; for a controller whose torques are not
            smooth in the priorities (``hqp``).
    """
    if not engine.controller.smooth_in_priorities:
        raise ConfigurationError(
            f"{engine.controller.name!r} reads its priority profile through a step function (a choice "
            "among orders): its fitness is piecewise constant in the parameters and the gradient is zero; "
            "learn it with a sampling optimiser (cmaes, cmaes-1p1-constrained)"
        )
    theta = engine.priorities.check(params)
    smooth = _check_smoothing(engine, smooth_effort)
    function = engine._gradients.get(smooth)
    if function is None:
        function = engine._gradients[smooth] = _compile(engine, smooth)
    args: list[np.ndarray | float] = [theta, engine.x0, engine.data, engine.param_values, np.asarray(weights, float)]
    if smooth:
        args.append(float(smooth_effort) * float(engine.scenario.fitness.u_max))  # type: ignore[attr-defined]
    loss, grad, final = function(*args)
    row = np.asarray(final, dtype=float).ravel()
    return float(loss), np.asarray(grad, dtype=float).ravel(), engine.summarise(row)


def _check_smoothing(engine: CasadiRollout, smooth_effort: float) -> bool:
    if not smooth_effort >= 0.0:
        raise ConfigurationError(f"smooth_effort must be non-negative (a fraction of u_max), got {smooth_effort}")
    if smooth_effort > 0.0 and not engine.scenario.fitness.max_norm_effort:
        raise ConfigurationError(
            f"smooth_effort smooths a max-norm effort; the fitness of {engine.scenario.name!r} has none "
            f"({type(engine.scenario.fitness).__name__}: its effort is already smooth)"
        )
    return smooth_effort > 0.0


def _compile(engine: CasadiRollout, smooth: bool) -> ca.Function:
    pi = ca.MX.sym("pi", engine.n_params)
    x0 = ca.MX.sym("x0", engine.layout.n_x)
    data = ca.MX.sym("data", engine.data.shape[0], engine.n_steps)
    p = ca.MX.sym("p", engine.n_p)
    weights = ca.MX.sym("w", len(CONSTRAINTS))
    inputs = [pi, x0, data, p, weights]
    step = _differentiable_step(engine)
    if smooth:
        temperature = ca.MX.sym("temperature")
        inputs.append(temperature)
        both = _soft_max_step(engine, step).fold(engine.n_steps)(ca.vertcat(x0, 0, 0), data, pi, p, temperature)
        x_last, peak, total = both[: engine.layout.n_x], both[-2], both[-1]
        soft = peak + temperature * ca.log(total)
    else:
        x_last, soft = _lean_step(step).fold(engine.n_steps)(x0, data, pi, p), None
    final = engine._terminal_sx(x_last, p)[0]
    loss = smooth_loss(engine, final, weights, soft)
    fn = ca.Function("softprio_gradient", inputs, [loss, ca.gradient(loss, pi), final])
    # -O1: the adjoint code is 4x the forward one; -O3 took 2.3x longer to compile here for no
    # faster code (6.7 vs 7.6 ms per 300-step gradient, jaco-wall)
    stem = "softprio_gradient_smooth" if smooth else "softprio_gradient"
    library, _, seconds = build_library([fn], stem, engine.cache, optimise="-O1", with_qp=engine.with_qp)
    engine.compile_seconds += seconds
    return ca.external("softprio_gradient", str(library))


def _differentiable_step(engine: CasadiRollout) -> ca.Function:
    """The whole step (next state, torques, end effector); with QPs, one whose QP solutions
    carry their derivatives (the plain step's DAQP calls have none)."""
    if not engine.with_qp:
        return engine.step
    qp, skin, head, outputs = engine._step_parts
    return split_step(qp, skin, head, outputs, "softprio_step_d", differentiable=True)


def _lean_step(step: ca.Function) -> ca.Function:
    """The step that keeps only the state."""
    step_in = step.mx_in()
    return ca.Function("softprio_lean_d", step_in, [step(*step_in)[0]])


def _soft_max_step(engine: CasadiRollout, step: ca.Function) -> ca.Function:
    """The step with a running log-sum-exp of the torques' magnitudes beside the state:
    ``(x, m, S) -> (x', m', S')`` with ``m`` the largest ``|u|`` so far and
    ``S = sum exp((|u| - m) / temperature)``, rescaled when ``m`` grows (no overflow)."""
    n_x = engine.layout.n_x
    _, d, pi, p = step.mx_in()
    both = ca.MX.sym("xs", n_x + 2)
    temperature = ca.MX.sym("temperature")
    x_next, u = step(both[:n_x], d, pi, p)[:2]
    magnitude = ca.fabs(u)
    peak = ca.fmax(both[n_x], ca.mmax(magnitude))
    total = both[n_x + 1] * ca.exp((both[n_x] - peak) / temperature)
    total += ca.sum1(ca.exp((magnitude - peak) / temperature))
    return ca.Function("softprio_soft_max_step", [both, d, pi, p, temperature], [ca.vertcat(x_next, peak, total)])
