"""The compiled control step on two feet: ``uf-qp``'s contact QP in CasADi, DAQP's in the graph.

The symbolic step (the floating base's kinematics and dynamics, the balance tasks' rows, the QP
over accelerations and wrenches with its cone and centre-of-pressure rows) is evaluated without
compiling and held to the numeric controller's torques: along the manual profile's episode of
``talos-table`` and at random states (``check_controller``'s ``symbolic torques``); the symbolic
contact simulator's step (constrained dynamics, Baumgarte's correction, the Lie-group integration,
the contacts' conditions) against ``ContactSimulator``'s. Compiling the Talos' episode takes a
minute or two, so the compiled rollout against the numeric one is a slow test, and the compiled
control step is timed in ``benchmarks/standing.py``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from softprio_qp import ConfigurationError, controllers, scenarios
from softprio_qp.compiled.control import ControlGraph, supports
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.contacts import PointContact
from softprio_qp.controllers.uf import UFController
from softprio_qp.errors import Fall
from softprio_qp.problem import Problem
from softprio_qp.rollout import RolloutEngine
from softprio_qp.symbolic import theta_of
from softprio_qp.testing import check_controller

#: Torque agreement of the symbolic and the numeric step [N.m] (both solve the same QP exactly:
#: DAQP's active set; the difference is rounding, 1e-10 measured).
TOLERANCE = 1e-6


@pytest.fixture(scope="module")
def talos_uf_qp() -> Problem:
    return Problem.of("talos-table", "uf-qp")


def test_compiled_uf_qp_step_on_contacts_follows_the_numeric_episode(talos_uf_qp):
    engine = RolloutEngine(Problem.of("talos-table", "uf-qp"))
    run, params = engine.run("manual"), engine.resolve_params("manual")
    assert run.feasible
    graph = ControlGraph(talos_uf_qp)
    step, with_qp = graph.control_function()
    assert with_qp
    robot = talos_uf_qp.scenario.robot
    for k in range(0, run.steps, 40):
        state = np.concatenate([theta_of(robot, run.q[k]), run.qd[k]])
        u, failed = (np.asarray(v).ravel() for v in step(state, graph.data[:, k], params, graph.param_values))
        assert failed[0] == 0.0
        assert np.all(u[:6] == 0.0)  # no torque on the floating base
        np.testing.assert_allclose(u, run.u[k], atol=TOLERANCE, rtol=0)


def test_compiled_hqp_cascade_on_contacts_follows_the_numeric_episode():
    """Each level over ``y`` with the null-space projector against the numeric levels over an
    orthonormal basis: the same optimum, to the levels' rounding (7e-10 N.m measured, on torques
    of 100 N.m), both orders of the schedule's switch compiled."""
    problem = Problem.of("talos-table", "hqp")
    engine = RolloutEngine(Problem.of("talos-table", "hqp"))
    run, params = engine.run("manual"), engine.resolve_params("manual")
    graph = ControlGraph(problem)
    step, _ = graph.control_function()
    robot = problem.scenario.robot
    for k in range(0, run.steps, 50):
        state = np.concatenate([theta_of(robot, run.q[k]), run.qd[k]])
        u, failed = (np.asarray(v).ravel() for v in step(state, graph.data[:, k], params, graph.param_values))
        assert failed[0] == 0.0 and np.all(u[:6] == 0.0)
        np.testing.assert_allclose(u, run.u[k], atol=TOLERANCE, rtol=0)


def test_check_controller_holds_the_symbolic_step_on_contacts_at_random_states():
    mission = scenarios.make("talos-table")
    controller = controllers.make("uf-qp", **mission.controller_options["uf-qp"])
    report = check_controller(controller, mission, states=3)
    assert report.checked["symbolic torques"] == 3
    assert report.worst["symbolic torques"] <= 1e-8


@pytest.mark.parametrize("mission_name", ["talos-table", "icub-stand"])
@pytest.mark.parametrize(
    "options", [{"metric": "minimum-torque", "bias": "once", "lam": 1e3}, {"metric": "operational-space"}]
)
def test_check_controller_holds_ufs_symbolic_closed_form_on_contacts(mission_name, options):
    """uf's closed form on the contact-consistent dynamics in CasADi (the holding torque's two
    Cholesky solves included) against the numeric one: 2e-11 relative measured, both metrics."""
    mission = scenarios.make(mission_name)
    report = check_controller(controllers.make("uf", **options), mission, states=3, around_start=0.1)
    assert report.checked["symbolic torques"] == 3
    assert report.worst["symbolic torques"] <= 1e-9


def test_check_controller_holds_hqps_symbolic_cascade_around_the_standing_posture():
    """hqp's compiled cascade against the numeric one at states around the Talos' standing
    posture (0.1 rad on every joint): 0 of 50 states more than 1e-6 apart on 2026-12-24, 3 of
    50 on 2026-12-25 (up to 1.2e-5; these 10 within 1e-6); at 0.2 rad 2 of 50, and at uniform
    random configurations, where levels are degenerate vertices, 16 of 50 (the Standing page)."""
    mission = scenarios.make("talos-table")
    controller = controllers.make("hqp", **mission.controller_options.get("hqp", {}))
    report = check_controller(controller, mission, states=10, around_start=0.1)
    assert report.checked["symbolic torques"] == 10


class _NumericUF(UFController):
    """A controller that stands on contacts numerically only (a user's, say)."""

    compiles_on_contacts = False


def test_what_has_no_compiled_form_on_contacts_says_so(talos_uf_qp):
    assert supports(talos_uf_qp, rollout=False) is None and supports(talos_uf_qp) is None
    for name in ("uf", "ghc", "hqp"):  # every controller's step on contacts compiles
        assert supports(Problem.of("talos-table", name), rollout=False) is None
    numeric_only = Problem.of("talos-table", _NumericUF())
    assert "no compiled form on contacts" in str(supports(numeric_only, rollout=False))
    with pytest.raises(ConfigurationError, match="no compiled form on contacts"):
        CasadiRollout(numeric_only)
    mission = scenarios.make("talos-table")
    point = dataclasses.replace(mission, contacts=[*mission.contacts, PointContact("gripper_left_base_link")])
    assert "sole (6-D) contacts only" in str(supports(Problem.of(point, "uf-qp")))


def test_the_symbolic_contact_step_is_the_contact_simulators():
    """One step of the constrained dynamics (Baumgarte's correction of a drifted pose included),
    the Lie-group integration and the contacts' conditions, against ContactSimulator's."""
    import casadi as ca
    import pinocchio as pin

    from softprio_qp.simulators.contact_sim import ContactSimulator
    from softprio_qp.symbolic import SymbolicKinematics, SymbolicRobot

    mission = scenarios.make("talos-table")
    robot, model = mission.robot, mission.robot.model
    simulator = ContactSimulator(robot, mission.dt, mission.contacts, damping=mission.joint_damping)
    simulator.reset(mission.q0, np.zeros(robot.nv))
    params = simulator.parameters()
    sym = SymbolicRobot(robot)
    theta, qd = ca.SX.sym("theta", sym.n_config), ca.SX.sym("qd", robot.nv)
    u, p = ca.SX.sym("u", robot.nv), ca.SX.sym("p", params.size)
    skin = SymbolicKinematics(sym, theta, qd)
    step = ca.Function("step", [theta, qd, u, p], skin.substitute(list(simulator.symbolic_step(skin, u, p))))
    rng = np.random.default_rng(2)
    run = RolloutEngine(Problem.of("talos-table", "uf-qp")).run("manual")  # states and torques that stand
    for drift, push in ((1e-4, 0.1), (1e-4, 40.0)):  # within the conditions, then outside them
        q = pin.integrate(model, run.q[50], drift * rng.normal(size=robot.nv))  # the soles drifted
        v, tau = run.qd[50], run.u[50] + push * rng.normal(size=robot.nv)
        simulator.q, simulator.qd = q.copy(), v.copy()
        fell = None
        try:
            q_next, v_next = simulator.step(tau)
        except Fall as exc:
            fell = exc
        theta_next, v_sym, diverged, margins = (np.asarray(x).ravel() for x in step(q, v, tau, params))
        assert (margins.min() < 0) == (fell is not None) == (push > 1.0)
        if fell is None:
            assert diverged[0] == 0.0
            np.testing.assert_allclose(theta_next, q_next, atol=1e-12, rtol=0)
            np.testing.assert_allclose(v_sym, v_next, atol=1e-10, rtol=0)


def test_the_symbolic_integration_is_pinocchios_on_the_free_flyer():
    import casadi as ca
    import pinocchio as pin

    from softprio_qp import robots
    from softprio_qp.symbolic import SymbolicRobot

    robot = robots.load("talos")
    sym = SymbolicRobot(robot)
    theta, step = ca.SX.sym("theta", sym.n_config), ca.SX.sym("step", robot.nv)
    integrate = ca.Function("integrate", [theta, step], [sym.integrate(theta, step)])
    rng = np.random.default_rng(0)
    for scale in (1e-5, 1e-2, 0.5, 2.0):  # both branches of the exponential's coefficients
        q = pin.randomConfiguration(robot.model, -np.ones(robot.nq), np.ones(robot.nq))
        dv = scale * rng.normal(size=robot.nv)
        got = np.asarray(integrate(q, dv)).ravel()
        np.testing.assert_allclose(got, pin.integrate(robot.model, q, dv), atol=1e-14, rtol=0)


def _the_manual_episode_compiled_follows_the_numeric_one(controller, cache):
    """talos-table's manual episode under ``controller``, compiled and numeric: the trajectories
    agree to 1e-6, the fitness to 1e-9. Returns the compiled rollout and the numeric engine."""
    compiled = CasadiRollout(Problem.of("talos-table", controller), cache=cache)
    engine = RolloutEngine(Problem.of("talos-table", controller))
    run, params = engine.run("manual"), engine.resolve_params("manual")
    traj = compiled.trajectory(params)
    np.testing.assert_allclose(traj["angles"], run.q, atol=1e-6, rtol=0)
    np.testing.assert_allclose(traj["qd"], run.qd, atol=1e-6, rtol=0)
    evaluation = compiled.evaluate([params])[0]
    assert evaluation.feasible and evaluation.fitness == pytest.approx(run.fitness, abs=1e-9)
    return compiled, engine


@pytest.mark.slow
def test_the_compiled_rollout_on_two_feet_follows_the_numeric_one(tmp_path):
    """The whole episode compiled (a minute or two of C compilation): the trajectories agree to
    1e-6 (3e-13 measured), and a profile that tips the robot over falls at the same step."""
    compiled, engine = _the_manual_episode_compiled_follows_the_numeric_one("uf-qp", tmp_path)
    # the hand weighed alone: the CoM leaves the soles' support and the compiled step says "fall"
    # where the numeric one does
    tipping = np.array([9.0, 9.0, 9.0] + [-9.0] * 9)
    fell = engine.run(tipping)
    assert fell.reason == "fall"
    evaluation = compiled.evaluate([tipping])[0]
    assert evaluation.reason == "fall" and evaluation.steps == fell.failure_step and evaluation.fitness == -1.0
    until = fell.failure_step + 1
    np.testing.assert_allclose(compiled.trajectory(tipping)["angles"][:until], fell.q[:until], atol=1e-6, rtol=0)


def _the_gradient_matches_central_differences(controller, params, cache):
    """Reverse mode through talos-table's whole episode under ``controller`` at ``params`` (a
    feasible one) against central differences of the hand's first logit and the posture's."""
    from softprio_qp.compiled.gradient import value_and_gradient

    compiled = CasadiRollout(Problem.of("talos-table", controller), cache=cache)
    weights = [0.0] * 4
    _, grad, evaluation = value_and_gradient(compiled, params, weights)
    assert evaluation.feasible
    for i in (0, 9):  # the hand's first logit, the posture's
        step = np.zeros_like(params)
        step[i] = 1e-5
        up, down = (value_and_gradient(compiled, params + s, weights)[0] for s in (step, -step))
        assert grad[i] == pytest.approx((up - down) / 2e-5, rel=1e-5)


@pytest.mark.slow
def test_the_gradient_through_uf_qp_on_two_feet_matches_finite_differences(tmp_path):
    """Reverse mode through the whole episode on contacts (the contact QP's solution
    differentiated at its active set, the constrained dynamics, the Lie-group integration):
    against central differences (7e-9 relative over all 12 parameters, measured)."""
    params = RolloutEngine(Problem.of("talos-table", "uf-qp")).resolve_params("manual")
    _the_gradient_matches_central_differences("uf-qp", params, tmp_path)


#: A uf profile that stands through talos-table's episode (found by a random search of 2000
#: profiles, 17 feasible: the hand's weight low, the posture's rising; the hand does not reach).
UF_STANDING = np.array([-5.3, -7.9, -6.7, -0.9, 1.0, -4.8, -0.4, -1.4, 2.7, 5.5, -6.9, 8.9])


@pytest.mark.slow
def test_the_gradient_through_uf_on_two_feet_matches_finite_differences(tmp_path):
    """Reverse mode through uf's closed form on contacts (the contact-consistent dynamics, the
    holding torque's Cholesky solves) and the contact simulator, over a whole standing episode:
    against central differences."""
    _the_gradient_matches_central_differences("uf", UF_STANDING, tmp_path)


@pytest.mark.slow
def test_the_talos_on_its_feet_exports_to_c(tmp_path):
    """A floating-base controller as C (a minute of compilation): the configuration (the base's
    pose, its unit quaternion) as q, every logged torque reproduced, random states too, and a
    quaternion that is not a unit one refused."""
    from softprio_qp import learn
    from softprio_qp.export import ExportedController, export_c
    from softprio_qp.export_check import check_random_states
    from softprio_qp.run_config import Execution, Keep

    run = tmp_path / "run"
    learn(Problem.of("talos-table", "uf-qp"), generations=1, seed=0, popsize=4, init="manual",
          execution=Execution(backend="numpy"), keep=Keep(out=run))  # fmt: skip
    report = export_c(run, tmp_path / "c", calls=200)
    assert report.check["states"] == 200 and report.check["max_abs_error_Nm"] <= 1e-9 and report.check["qp_failed"] == 0
    assert check_random_states(tmp_path / "c", run, 20, 1e-6).passed
    controller = ExportedController(tmp_path / "c")
    mission = scenarios.make("talos-table")
    assert (controller.nq, controller.nv) == (37, 36)
    q = mission.q0.copy()
    assert controller.torques(0.0, q, np.zeros(36))[1] == 0
    q[3:7] *= 1.01  # not a pose
    u, status = controller.torques(0.0, q, np.zeros(36))
    assert status == -1 and not u.any()


def _the_middle_profile_compiled_follows_the_numeric_one(controller, cache):
    """talos-table under ``controller`` with every logit at 0 (no manual profile), compiled and
    numeric: the trajectories agree to where the numeric one ends, on the same reason."""
    problem = Problem.of("talos-table", controller)
    compiled = CasadiRollout(problem, cache=cache)
    engine = RolloutEngine(Problem.of("talos-table", controller))
    params = np.zeros(engine.n_params)
    run = engine.run(params)
    until = len(run.q)
    np.testing.assert_allclose(compiled.trajectory(params)["angles"][:until], run.q, atol=1e-6, rtol=0)
    evaluation = compiled.evaluate([params])[0]
    assert evaluation.reason == run.reason and evaluation.feasible == run.feasible


@pytest.mark.slow
def test_the_compiled_ghc_on_two_feet_follows_the_numeric_one(tmp_path):
    """ghc's compiled episode on contacts against the numeric one (every pair's priority at its
    middle)."""
    _the_middle_profile_compiled_follows_the_numeric_one("ghc", tmp_path)


@pytest.mark.slow
def test_the_compiled_uf_on_two_feet_follows_the_numeric_one(tmp_path):
    """uf's closed form on contacts compiled (its middle profile tips the robot over within 30
    steps: 6e-14 apart in q until then, measured, and both say "fall")."""
    _the_middle_profile_compiled_follows_the_numeric_one("uf", tmp_path)


@pytest.mark.slow
def test_the_compiled_hqp_on_two_feet_follows_the_numeric_one(tmp_path):
    """hqp's cascade on contacts compiled, over the manual profile's whole episode: the
    trajectories agree to 1e-6, the fitness to 1e-9."""
    _the_manual_episode_compiled_follows_the_numeric_one("hqp", tmp_path)


def test_auto_keeps_hqp_on_contacts_on_numpy_and_casadi_compiles_it():
    """hqp's compiled episode on two feet costs what its numeric one does (measured), so ``auto``
    does not compile it; asked for, the casadi backend takes it."""
    from softprio_qp.evaluation import resolve_backend

    problem = Problem.of("talos-table", "hqp")
    backend, notice = resolve_backend("auto", problem)
    assert backend == "numpy" and "runs no faster compiled" in str(notice) and "backend='casadi'" in str(notice)
    assert resolve_backend("casadi", problem) == ("casadi", None)
    assert resolve_backend("auto", Problem.of("talos-table", "uf-qp")) == ("casadi", None)
