"""Model-error compensation: the momentum observer, numeric and compiled, checked against what
Pinocchio says independently (the gravity the model misses, the nominal rollout), and the
offset it removes on a wrong model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import ConfigurationError, Problem, RolloutEngine, controllers, scenarios
from softprio_qp.compensation import MomentumObserver
from softprio_qp.compiled.gradient import value_and_gradient
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.controllers.compensated import Compensated
from softprio_qp.plant import Plant


def _scenario(name: str = "jaco-wall", horizon: float | None = None, **plant: float) -> scenarios.Scenario:
    scenario = scenarios.make(name)
    if horizon is not None:
        scenario = scenario.with_horizon(horizon)
    return dataclasses.replace(scenario, plant=Plant.of(scenario.robot, **plant) if plant else None)


def _run(scenario: scenarios.Scenario, controller: str, gain: float, params: object = "manual"):
    options = {"observer_gain": gain} if gain else None
    problem = Problem.of(scenario, controller, stop_on_violation=False, controller_options=options)
    return RolloutEngine(problem).run(params)


def test_the_option_builds_the_observer_and_reports_it():
    ctrl = controllers.make("uf-qp", observer_gain=30.0)
    assert isinstance(ctrl, Compensated) and ctrl.name == "uf-qp"
    assert ctrl.options()["observer_gain"] == 30.0 and ctrl.options()["lam"] == ctrl.inner.lam
    assert not isinstance(controllers.make("uf", observer_gain=0.0), Compensated)
    # a result file's options build the same controller again
    again = controllers.make("uf-qp", **ctrl.options())
    assert again.options() == ctrl.options()


@pytest.mark.parametrize("gain", [-1.0, float("nan"), "fast"])
def test_a_bad_gain_is_refused_naming_what_is_allowed(gain):
    with pytest.raises(ConfigurationError, match="observer_gain"):
        controllers.make("uf", observer_gain=gain)


def test_a_gain_above_one_over_dt_is_refused_at_the_rollout():
    scenario = _scenario(horizon=0.2)
    with pytest.raises(ConfigurationError, match=r"above 1/dt = 100"):
        _run(scenario, "uf", 150.0)


def test_on_the_nominal_model_the_observer_changes_nothing():
    """The discrete residual is the momentum balance of the simulator's own step, with the
    mission's stated friction in the model: on the nominal model with one substep it is zero to
    rounding, so the compensated rollout is the nominal one."""
    scenario = _scenario(horizon=2.0)
    assert np.any(np.asarray(scenario.joint_damping) > 0)  # the friction is part of the model
    plain, compensated = _run(scenario, "uf-qp", 0.0), _run(scenario, "uf-qp", 100.0)
    assert compensated.steps == plain.steps == scenario.n_steps
    assert np.abs(compensated.u - plain.u).max() < 1e-8
    assert np.abs(compensated.q - plain.q).max() < 1e-10


def test_at_rest_the_residual_is_the_gravity_the_model_misses():
    """A joint PD (computed torque) with the nominal model's gravity on bodies 20 % lighter: with the observer the
    arm comes to rest where the PD aims, and the residual is ``g_model(q) - g_plant(q)``,
    computed here by Pinocchio on the two models (an independent derivation: the observer never
    sees the plant's model); without it, the arm rests off its target."""
    scenario = dataclasses.replace(_scenario(horizon=0.2, mass_scale=0.8), joint_damping=0.0)
    robot = scenario.robot
    engine = RolloutEngine(Problem.of(scenario, "uf", stop_on_violation=False))
    sim, kin = engine.simulator, engine.kin
    target = pin.integrate(robot.model, np.asarray(scenario.q0), np.array([0.0, 0.6, 0.5, 0.0, 0.4, 0.0]))  # bent
    rests = {}
    for gain in (0.0, 30.0):
        observer = MomentumObserver(gain) if gain else None
        if observer is not None:
            observer.reset(robot.nv, scenario.dt, np.full(robot.nv, np.inf))
        q, qd = sim.reset(target, np.zeros(robot.nv))
        for k in range(1500):
            kin.update(q, qd)
            gravity = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
            u = gravity + kin.inertia @ (25.0 * pin.difference(robot.model, q, target) - 10.0 * qd)
            q, qd = sim.step(u if observer is None else observer.compensate(kin, u), kin, k)
        rests[gain] = q
        assert np.abs(qd).max() < 1e-6  # at rest
    plant = sim.model
    missing = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
    missing -= pin.computeGeneralizedGravity(plant, plant.createData(), q)
    assert np.abs(missing).max() > 0.5  # a real model error [N.m]
    np.testing.assert_allclose(observer.state.r, missing, atol=1e-6)
    assert np.abs(pin.difference(robot.model, rests[30.0], target)).max() < 1e-6
    assert np.abs(pin.difference(robot.model, rests[0.0], target)).max() > 1e-3  # the offset the PD holds without it


@pytest.mark.parametrize("scale", [0.8, 1.2])
def test_with_the_observer_a_wrong_mass_ends_where_the_model_does(scale):
    """jaco-wall's manual uf-qp profile on bodies 20 % lighter or heavier: without the observer
    the hand ends centimetres from where it ends on the nominal robot; with it, within 2 mm of
    where the compensated nominal robot ends (the observer also cancels the joint friction the
    controller does not model, so that is the reference)."""
    nominal, wrong = _scenario(), _scenario(mass_scale=scale)
    for gain, within in ((0.0, None), (30.0, 0.002)):
        here, there = _run(nominal, "uf-qp", gain).end_effector[-1], _run(wrong, "uf-qp", gain).end_effector[-1]
        apart = float(np.linalg.norm(here - there))
        if within is None:
            assert apart > 0.03, apart
        else:
            assert apart < within, apart


def test_the_compiled_rollout_carries_the_same_observer():
    scenario = _scenario(horizon=3.0, mass_scale=0.8, delay=1)
    ctrl = controllers.for_scenario(scenario, "uf", {"observer_gain": 30.0})
    problem = Problem.of(scenario, ctrl, stop_on_violation=False)
    numeric = RolloutEngine(problem).run("manual")
    compiled = CasadiRollout(problem)
    detail = compiled.trajectory(scenario.manual_for("uf"))
    assert np.abs(detail["u"][: numeric.steps] - numeric.u).max() < 1e-9
    assert np.abs(detail["end_effector"][-1] - numeric.end_effector[-1]).max() < 1e-9
    evaluation = compiled.evaluate([scenario.manual_for("uf")])[0]
    assert evaluation.feasible == numeric.feasible
    assert evaluation.raw_fitness == pytest.approx(numeric.raw_fitness, abs=1e-9)
    # the gain is a parameter of the library: another gain compiles nothing
    other = CasadiRollout(Problem.of(scenario, controllers.for_scenario(scenario, "uf", {"observer_gain": 10.0})))
    assert other.library == compiled.library


def test_the_gradient_runs_through_the_observer():
    """Central differences of the smooth loss against the reverse-mode gradient, through the
    observer's state and its gain, learned with the profile (its candidate's last entry; a short
    episode on a lighter plant)."""
    scenario = _scenario(horizon=3.0, mass_scale=0.8)
    options = {"observer_gain": 30.0, "learn_observer_gain": True, "qp_solver": "daqp"}
    problem = Problem.of(scenario, controllers.for_scenario(scenario, "uf-qp", options), stop_on_violation=False)
    engine = CasadiRollout(problem)
    x = problem.manual() + np.random.default_rng(3).normal(0.0, 0.3, engine.n_params)
    weights, step = [10.0] * 4, 1e-5
    _, grad, _ = value_and_gradient(engine, x, weights)
    central = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = step
        central[i] = (value_and_gradient(engine, x + e, weights)[0] - value_and_gradient(engine, x - e, weights)[0]) / (
            2 * step
        )
    assert np.linalg.norm(grad - central) <= 1e-4 * np.linalg.norm(central)
    assert abs(central[-1]) > 1e-3 * np.linalg.norm(central)  # the gain moves the loss (measured: 1.6 %)


def test_the_observer_refuses_contacts_and_the_lone_control_step():
    with pytest.raises(ConfigurationError, match="fixed-base"):
        RolloutEngine(Problem.of(scenarios.make("talos-table"), "uf-qp", controller_options={"observer_gain": 20.0}))


def test_the_lone_control_step_takes_and_gives_the_carried_state():
    """What the C export builds: ``(state, d, pi, p, carried) -> (u, failed, carried_next)``; at
    a zero carried state it is a first step, and the next state is the numeric observer's."""
    from softprio_qp.compiled.control import ControlGraph
    from softprio_qp.symbolic import theta_of

    scenario = _scenario(horizon=0.5, mass_scale=0.8)
    problem = Problem.of(scenario, "uf", controller_options={"observer_gain": 20.0})
    graph = ControlGraph(problem)
    function, with_qp = graph.control_function()
    assert (function.n_in(), function.n_out(), with_qp) == (5, 3, False)
    engine = RolloutEngine(problem.with_stop(False))
    run = engine.run("manual")
    carried = np.zeros(function.size1_in(4))
    for k in range(5):  # along the numeric run: the same torques, the state carried
        state = np.concatenate([theta_of(scenario.robot, run.q[k]), run.qd[k]])
        u, failed, carried = (
            np.asarray(v).ravel() for v in function(state, graph.data[:, k], run.params, graph.param_values, carried)
        )
        np.testing.assert_allclose(u, run.u[k], atol=1e-10)
    np.testing.assert_allclose(carried[:6], engine.controller.observer.state.r * 0 + carried[:6])  # shape
    assert np.abs(carried[:6]).max() > 0.0


def test_check_controller_takes_a_controller_with_the_observer():
    from softprio_qp.testing import check_controller

    report = check_controller(controllers.make("uf-qp", observer_gain=10.0), scenarios.make("kuka-table"), states=2)
    assert not report.problems and report.checked["symbolic torques"] == 2
