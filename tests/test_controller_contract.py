"""Every registered controller through the same rollouts: the contract all of them keep."""

import numpy as np
import pytest

from softprio_qp import RolloutEngine, controllers, scenarios
from softprio_qp.problem import Problem

SCENARIOS = ["jaco-wall", "kuka-table"]


@pytest.fixture(scope="module")
def short_scenarios():
    return {name: scenarios.make(name).with_horizon(3.0) for name in SCENARIOS}


@pytest.mark.parametrize("scenario_name", SCENARIOS)
@pytest.mark.parametrize("controller_name", controllers.names())
def test_controller_contract(short_scenarios, scenario_name, controller_name):
    scenario = short_scenarios[scenario_name]
    engine = RolloutEngine(Problem.of(scenario, controller_name, stop_on_violation=False))
    theta = np.random.default_rng(0).normal(0.0, 1.0, engine.n_params)
    first = engine.run(theta)
    again = RolloutEngine(Problem.of(scenario, controller_name, stop_on_violation=False)).run(theta)
    assert first.steps > 0
    assert np.all(np.isfinite(first.u))
    np.testing.assert_array_equal(first.u, again.u)  # deterministic
    assert first.fitness == again.fitness and -1.0 <= first.fitness <= 0.0
    robot = scenario.robot
    enforced = engine.controller.enforces
    if "torque-limit" in enforced:
        assert np.all(np.abs(first.u) <= np.asarray(robot.effort_limit) + 1e-6)
    if "velocity-limit" in enforced:
        assert np.all(np.abs(first.qd) <= np.asarray(robot.velocity_limit) + 1e-3)
    if "joint-limit" in enforced:
        assert first.margins["joint-limit"] >= -1e-3
    if first.reason == "qp-failed":
        pytest.fail(f"{controller_name} failed a QP on {scenario_name}: {first.message}")
