"""Exact gradients of the compiled episode through the QP controllers, and the smooth effort.

The reference is independent of the derivative code: central finite differences of the same
smooth loss, every coordinate, at random profiles (the issue's check). Steps of 1e-5:
the GHC's loss has small jumps where its projector's ordering or rank selection switches, and a
step of 1e-3 crossed one at one profile in five on jaco-wall. Where a profile makes a link cut
deep into an obstacle, the penalty's closest features switch from step to step: a kink at every
scale, where the central difference converges to the gradient only as the step shrinks.
"""

from __future__ import annotations

import numpy as np
import pytest

from softprio_qp import ConfigurationError, controllers, scenarios
from softprio_qp.compiled.gradient import value_and_gradient
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.problem import Problem

WEIGHTS = [10.0] * 4
STEP = 1e-5


def _relative_errors(
    engine: CasadiRollout, manual: np.ndarray, seed: int, smooth: float = 0.0, spread: float = 0.5, profiles: int = 5
) -> list[float]:
    """``|g - g_fd| / |g_fd|`` with ``g_fd`` the central-difference gradient (every coordinate),
    at ``profiles`` profiles drawn around the manual one (``N(0, spread^2)`` per parameter). (A single
    random direction is not enough: where it is nearly orthogonal to the gradient, the
    difference's rounding, about 1e-13 of the loss over the step, is all there is to compare.)"""
    rng = np.random.default_rng(seed)
    errors = []
    for _ in range(profiles):
        x = manual + rng.normal(0.0, spread, manual.size)
        _, grad, _ = value_and_gradient(engine, x, WEIGHTS, smooth)
        central = np.zeros_like(x)
        for i in range(x.size):
            step = np.zeros_like(x)
            step[i] = STEP
            plus = value_and_gradient(engine, x + step, WEIGHTS, smooth)[0]
            minus = value_and_gradient(engine, x - step, WEIGHTS, smooth)[0]
            central[i] = (plus - minus) / (2 * STEP)
        errors.append(float(np.linalg.norm(grad - central) / np.linalg.norm(central)))
    return errors


def _engine(name: str, controller: str, horizon: float | None = None) -> tuple[CasadiRollout, np.ndarray]:
    scenario = scenarios.make(name)
    if horizon is not None:
        scenario = scenario.with_horizon(horizon)
    return CasadiRollout(
        Problem.of(scenario, controllers.for_scenario(scenario, controller), stop_on_violation=False)
    ), scenario.manual_for(controller)


def test_gradient_through_the_qp_matches_finite_differences():
    """The quick form of the check (two profiles of a 3 s episode); every QP controller on both
    arms, 5 profiles of whole episodes, is the slow test below."""
    engine, manual = _engine("jaco-wall", "uf-qp", horizon=3.0)
    assert engine.with_qp
    assert max(_relative_errors(engine, manual, seed=0, profiles=2)) <= 1e-4


def test_the_differentiable_step_computes_what_the_plain_one_does():
    """The gradient's forward pass reads DAQP's point itself: its real evaluation is the rollout's
    to the last bit."""
    engine, manual = _engine("jaco-wall", "uf-qp", horizon=6.0)
    x = manual + 0.3
    _, grad, evaluation = value_and_gradient(engine, x, WEIGHTS)
    assert evaluation == engine.evaluate([x])[0]
    assert np.all(np.isfinite(grad)) and np.linalg.norm(grad) > 0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "controller"),
    [("jaco-wall", "uf-qp"), ("kuka-table", "uf-qp"), ("jaco-wall", "ghc"), ("kuka-table", "ghc")],
)
def test_gradient_through_every_qp_controller_matches_finite_differences(name, controller):
    engine, manual = _engine(name, controller)
    assert max(_relative_errors(engine, manual, seed=1)) <= 1e-4


def test_smooth_effort_bounds_the_maximum_and_is_differentiated_exactly():
    """The log-sum-exp stands above the max-norm effort by at most ``s u_max log(T nv)``: the
    smooth loss exceeds the plain one by at most half that, in units of ``u_max``."""
    engine, manual = _engine("kuka-table", "uf", horizon=4.0)
    smooth = 0.01
    x = manual + 0.2
    plain = value_and_gradient(engine, x, WEIGHTS)[0]
    soft, _, evaluation = value_and_gradient(engine, x, WEIGHTS, smooth)
    assert evaluation == engine.evaluate([x])[0]  # the real fitness is unchanged
    count = engine.n_steps * engine.nv
    assert 0.0 <= soft - plain <= 0.5 * smooth * np.log(count) + 1e-12
    # closer to the manual profile: one profile of N(0, 0.5^2) cuts deep into the table, where
    # the collision penalty's closest features switch at every step, and a central
    # difference along one direction was 4e-3 off at a step of 1e-5 and 4e-4 at 1e-6 (the
    # gradient is the limit)
    assert max(_relative_errors(engine, manual, seed=2, smooth=smooth, spread=0.3)) <= 1e-4


def test_smooth_effort_needs_a_max_norm_effort():
    engine, manual = _engine("jaco-wall", "uf", horizon=0.5)
    with pytest.raises(ConfigurationError, match="already smooth"):
        value_and_gradient(engine, manual, WEIGHTS, 0.01)
    with pytest.raises(ConfigurationError, match="non-negative"):
        value_and_gradient(engine, manual, WEIGHTS, -1.0)


def test_a_strict_hierarchy_has_no_gradient_to_follow():
    """hqp picks an order per step through floor(s n_orders): piecewise constant in the
    parameters, so the gradient would be zero; it is refused with what to use instead."""
    engine, manual = _engine("jaco-wall", "hqp", horizon=0.5)
    with pytest.raises(ConfigurationError, match="sampling optimiser"):
        value_and_gradient(engine, manual, WEIGHTS)
