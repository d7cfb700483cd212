"""uf-qp and ghc: the QP controllers against closed forms, limits and each other."""

import pickle

import numpy as np
import pytest

from softprio_qp import ConfigurationError, FramePositionTask, Kinematics, PostureTask, RolloutEngine, controllers
from softprio_qp.controllers.qp_solvers import WarmQP, qp_solver_names
from softprio_qp.problem import Problem
from softprio_qp.stack import TaskStack

from .test_uf import _argmin_eq5, _metric_matrix

METRICS = ["minimum-torque", "operational-space", "resolved-acceleration"]


def _calm_setup(robot, seed):
    """A state at rest, mid-range, with gentle tasks: no torque or joint bound is active."""
    rng = np.random.default_rng(seed)
    angles = np.array([0.3, 2.9, 1.3, -2.07, 1.4, 0.2]) + rng.uniform(-0.2, 0.2, 6)
    kin = Kinematics(robot)
    kin.update(robot.configuration(angles), np.zeros(6))
    tasks = [
        FramePositionTask(
            "j2s6s200_end_effector",
            kin.frame_position(robot.frame_id("j2s6s200_end_effector")) + rng.uniform(-0.02, 0.02, 3),
            kp=5.0,
        ),
        FramePositionTask(
            "j2s6s200_link_4",
            kin.frame_position(robot.frame_id("j2s6s200_link_4")) + rng.uniform(-0.02, 0.02, 3),
            kp=5.0,
        ),
        PostureTask(angles + rng.uniform(-0.05, 0.05, 6), kp=5.0),
    ]
    for task in tasks:
        task.bind(robot)
        task.reset(kin, np.array([0.0]))
    stack = TaskStack(tasks, robot.nv)
    stack.update(kin, 0)
    return kin, tasks, stack


@pytest.mark.parametrize("metric", METRICS)
def test_uf_qp_with_one_task_and_no_active_bound_is_eq6(jaco, metric):
    for seed in (0, 1):
        kin, tasks, stack = _calm_setup(jaco, seed)
        lam = 50.0
        ctrl = controllers.make(
            "uf-qp", metric=metric, lam=lam, joint_limits=False, velocity_limits=False, eps_abs=1e-10
        )
        ctrl.reset(jaco, tasks, 0.01)
        for i in range(3):
            u, failure = controllers.as_torques(ctrl.torques(kin, stack, np.eye(3)[i]))
            assert failure is None
            A, b = stack[i]
            expected = _argmin_eq5(A, b, kin.inertia, kin.bias, _metric_matrix(metric, kin.inertia), lam)
            assert np.all(np.abs(expected) < jaco.effort_limit)  # the torque bound is not active
            np.testing.assert_allclose(u, expected, rtol=1e-5, atol=1e-5)  # [N.m], solver accuracy


@pytest.mark.parametrize("metric", METRICS)
def test_uf_qp_with_several_tasks_minimises_the_weighted_sum(jaco, metric):
    kin, tasks, stack = _calm_setup(jaco, 4)
    lam = np.array([30.0, 60.0, 100.0])
    alpha = np.array([0.7, 0.2, 0.9])
    ctrl = controllers.make("uf-qp", metric=metric, lam=lam, joint_limits=False, velocity_limits=False, eps_abs=1e-10)
    ctrl.reset(jaco, tasks, 0.01)
    u = ctrl.torques(kin, stack, alpha)
    # normal equations of sum_i alpha_i (|A_i M^-1 (u - f) - b_i|^2 + u^T N u / lambda_i)
    minv = np.linalg.inv(kin.inertia)
    weight = _metric_matrix(metric, kin.inertia)
    lhs = sum(a / lam_i for a, lam_i in zip(alpha, lam)) * weight
    rhs = np.zeros(6)
    for i in range(3):
        A, b = stack[i]
        Mi = A @ minv
        lhs = lhs + alpha[i] * Mi.T @ Mi
        rhs = rhs + alpha[i] * Mi.T @ (b + Mi @ kin.bias)
    np.testing.assert_allclose(u, np.linalg.solve(lhs, rhs), rtol=1e-5, atol=1e-5)


def test_qp_controllers_respect_torque_limits_under_an_aggressive_profile(jaco_wall):
    stiff = jaco_wall.with_horizon(2.0)
    for task in stiff.tasks:
        task.kp = task.kp * 40.0  # far too stiff: the closed form would ask for too much torque
        task.duration = None
        task.kd = 2.0 * np.sqrt(task.kp)
    unconstrained = RolloutEngine(Problem.of(stiff, "uf", stop_on_violation=False)).run(np.full(15, 4.0))
    assert np.abs(unconstrained.u).max(axis=0).max() > 80.0  # uf alone breaks the limits
    for name, n in (("uf-qp", 15), ("ghc", 15)):
        result = RolloutEngine(Problem.of(stiff, name, stop_on_violation=False)).run(np.full(n, 4.0))
        assert result.steps > 0
        assert np.all(np.abs(result.u) <= np.asarray(jaco_wall.robot.effort_limit) + 1e-6), name


def test_qp_controllers_respect_torque_limits_on_kuka_table():
    from softprio_qp import scenarios

    stiff = scenarios.make("kuka-table").with_horizon(2.0)
    for task in stiff.tasks:
        task.kp = task.kp * 50.0  # a deliberately aggressive profile: stiff step targets
        task.duration = None
        task.kd = 2.0 * np.sqrt(task.kp)
    effort = np.asarray(stiff.robot.effort_limit)
    wild = RolloutEngine(Problem.of(stiff, "uf", stop_on_violation=False)).run(np.full(10, 4.0))
    assert np.any(np.abs(wild.u) > effort)  # the closed form asks for more than the arm has
    for name, n in (("uf-qp", 10), ("ghc", 5)):
        result = RolloutEngine(Problem.of(stiff, name, stop_on_violation=False)).run(np.full(n, -4.0))
        assert result.steps > 0
        assert np.all(np.abs(result.u) <= effort + 1e-9), name


def test_ghc_needs_pairs_and_valid_options():
    assert controllers.make("ghc").profiles(3) == 3
    assert controllers.make("ghc", activations=True).profiles(3) == 6
    assert controllers.make("ghc").profiles(2) == 1
    with pytest.raises(ConfigurationError, match="identity"):
        controllers.make("ghc", metric="kinetic")


@pytest.mark.parametrize("solver", ["proxsuite", "daqp"])
def test_qp_failure_gives_a_reason_and_a_defined_fallback(solver):
    """An infeasible QP: joint 2 inside its range's margin, so its bound asks for an acceleration
    away from the limit, and drives of 1 N.m that cannot hold the arm against gravity."""
    import dataclasses

    from softprio_qp import scenarios
    from softprio_qp.scenarios.base import Scenario

    base = scenarios.make("kuka-table")
    robot = dataclasses.replace(base.robot, effort_limit=np.full(7, 1.0))
    q0 = np.zeros(7)
    q0[1] = robot.lower[1] + 0.005
    weak = Scenario("weak", robot, base.tasks, q0, base.fitness, "lwr_flange", horizon=0.5, constraints=("collision",))
    controller = controllers.make("uf-qp", qp_solver=solver)
    result = RolloutEngine(Problem.of(weak, controller)).run(np.zeros(10))
    assert result.reason == "qp-failed" and result.fitness == -1.0
    assert ("ProxSuite" in result.message and "DAQP did not solve it either" in result.message) or solver == "daqp"
    assert "DAQP" in result.message
    # the fallback: gravity compensation clipped to the limits
    kin = Kinematics(robot)
    kin.update(weak.q0, np.zeros(7))
    for task in weak.tasks:
        task.reset(kin, weak.times)
    stack = TaskStack(weak.tasks, 7)
    stack.update(kin, 0)
    controller.reset(robot, weak.tasks, weak.dt)
    u, why = controller.torques(kin, stack, np.full(2, 0.5))
    assert why and np.array_equal(u, np.clip(kin.bias, -1.0, 1.0))


@pytest.mark.parametrize("name", ["uf-qp", "ghc"])
def test_proxsuite_and_daqp_agree_and_repeat(jaco_wall, name):
    short = jaco_wall.with_horizon(2.0)
    short.obstacles = []
    results = {}
    for solver in ("proxsuite", "daqp"):
        engine = RolloutEngine(Problem.of(short, controllers.for_scenario(short, name, {"qp_solver": solver})))
        theta = np.zeros(engine.n_params)
        results[solver] = engine.run(theta)
        again = RolloutEngine(Problem.of(short, controllers.for_scenario(short, name, {"qp_solver": solver}))).run(
            theta
        )
        np.testing.assert_array_equal(results[solver].u, again.u)  # bit for bit
        # a problem whose controller has run still pickles (the process executor ships it to
        # its workers between restarts) and its copy repeats the run
        shipped = pickle.loads(pickle.dumps(engine.problem))
        np.testing.assert_array_equal(RolloutEngine(shipped).run(theta).u, again.u)
    np.testing.assert_allclose(results["proxsuite"].u, results["daqp"].u, atol=1e-6)
    with pytest.raises(ConfigurationError, match="daqp"):
        controllers.make(name, qp_solver="no-such-solver")


def _stiff_kuka(stiffness):
    """kuka-table under stiff step targets: torque and joint bounds come and go."""
    from softprio_qp import scenarios

    stiff = scenarios.make("kuka-table").with_horizon(3.0)
    for task in stiff.tasks:
        task.kp = task.kp * stiffness
        task.duration = None
        task.kd = 2.0 * np.sqrt(task.kp)
    return stiff


@pytest.mark.parametrize("stiffness", [50.0, 200.0])
def test_reusing_the_active_set_gives_proxsuites_polished_optimum(stiffness):
    stiff = _stiff_kuka(stiffness)
    theta = np.full(10, -4.0)
    runs = {}
    for reuse in (True, False):
        controller = controllers.for_scenario(stiff, "uf-qp", dict(reuse_active_set=reuse))
        runs[reuse] = (RolloutEngine(Problem.of(stiff, controller, stop_on_violation=False)).run(theta), controller)
    (fast, fast_ctrl), (slow, _) = runs[True], runs[False]
    assert fast.steps == slow.steps == stiff.n_steps
    np.testing.assert_allclose(fast.u, slow.u, atol=1e-6)
    np.testing.assert_allclose(fast.q, slow.q, atol=1e-6)
    qp = fast_ctrl._qp
    assert qp.shortcuts > 0  # steps solved from the previous active set, without ProxSuite
    assert qp.polished >= 2  # and steps where the active set changed and ProxSuite solved


class _CheckedQP(WarmQP):
    """Solves every QP twice: as configured, and afresh by ProxSuite (polished), and records
    both objective values and the feasibility of the first."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.records = []

    def solve(self, H, g, C, l, u, l_box, u_box):  # noqa: E741
        x, why = super().solve(H, g, C, l, u, l_box, u_box)
        reference, _ = WarmQP(len(g), C.shape[0], reuse_active_set=False).solve(H, g, C, l, u, l_box, u_box)
        if x is not None and reference is not None:

            def objective(z):
                return 0.5 * z @ H @ z + g @ z

            cx = C @ x
            violation = max(float((l - cx).max()), float((cx - u).max()), 0.0)
            self.records.append((objective(x), objective(reference), violation, 1.0 + float(np.abs(cx).max())))
        return x, why


@pytest.mark.parametrize("stiffness", [50.0, 200.0])
def test_ghc_reused_active_sets_are_as_optimal_as_proxsuite(stiffness, monkeypatch):
    # GHC's QPs are degenerate (the regularisation alone fixes the null-space part), so the
    # argmin is compared by objective value and feasibility, step by step, not by trajectory
    from softprio_qp.controllers import qp as qp_module

    stiff = _stiff_kuka(stiffness)
    made = []

    def checked(solver, n, n_in, eps_abs, max_iter, reuse_active_set=True):
        made.append(_CheckedQP(n, n_in, eps_abs=eps_abs, max_iter=max_iter, reuse_active_set=reuse_active_set))
        return made[-1]

    monkeypatch.setattr(qp_module, "make_qp", checked)
    controller = controllers.for_scenario(stiff, "ghc")
    RolloutEngine(Problem.of(stiff, controller, stop_on_violation=False)).run(np.full(5, -4.0))
    (qp,) = made
    assert qp.shortcuts > 0
    assert len(qp.records) >= 0.95 * stiff.n_steps  # a cold ProxSuite may miss a few degenerate ones
    for mine, reference, violation, scale in qp.records:
        assert violation <= 1e-8 * scale
        assert mine <= reference + 1e-7 * (1.0 + abs(reference))


def _full_ghc_torques(controller, kin, stack, alpha):
    """GHC as Liu et al. pose it: one QP over chi = (qdd_1..qdd_nt) with the torques and the
    joint bounds on z = sum_i P_i qdd_i as general rows, solved by DAQP directly (an independent
    derivation of what ghc computes over z alone)."""
    import daqp

    from softprio_qp.controllers.projectors import generalized_projectors

    nv, w = kin.robot.nv, controller.regularization
    jacobians = [stack.A[s] for s in stack.slices]
    chol = kin.cholesky if controller.metric == "inertia" else None
    projectors = generalized_projectors(jacobians, controller.priority_matrix(alpha), chol, controller.rank_tol)
    stacked = np.hstack(projectors)  # z = stacked @ chi
    torque_map = kin.inertia @ stacked  # u - f
    size = len(projectors) * nv
    H = 2.0 * w * np.eye(size) + 2.0 * w * torque_map.T @ torque_map
    g = 2.0 * w * torque_map.T @ kin.bias
    for i, s in enumerate(stack.slices):
        A, b = stack.A[s], stack.b[s]
        block = slice(i * nv, (i + 1) * nv)
        H[block, block] += 2.0 * A.T @ A
        g[block] -= 2.0 * A.T @ b
    lo, hi = controller._bounds(kin)
    effort = kin.robot.effort_limit
    C = np.vstack([stacked, torque_map])
    upper = np.concatenate([np.full(size, 1e30), hi, effort - kin.bias])
    lower = np.concatenate([np.full(size, -1e30), lo, -effort - kin.bias])
    chi, _, flag, _ = daqp.solve(H, g, C, upper, lower, np.zeros(len(upper), dtype=np.int32))
    assert flag >= 1
    return torque_map @ chi + kin.bias


@pytest.mark.parametrize("scenario_name", ["jaco-wall", "kuka-table"])
@pytest.mark.parametrize("metric", ["identity", "inertia"])
def test_ghc_over_z_alone_equals_the_qp_over_every_tasks_acceleration(scenario_name, metric, rng):
    from softprio_qp import scenarios

    from .conftest import random_state

    scenario = scenarios.make(scenario_name)
    robot = scenario.robot
    controller = controllers.for_scenario(scenario, "ghc", {"metric": metric})
    kin = Kinematics(robot)
    stack = TaskStack(scenario.tasks, robot.nv)
    controller.reset(robot, scenario.tasks, scenario.dt)
    bound_active = 0
    for trial in range(12):
        q, qd = random_state(robot, rng)
        kin.update(q, 0.3 * qd)
        for task in scenario.tasks:
            task.reset(kin, scenario.times)
        stack.update(kin, 0)
        if trial % 2:
            stack.b[:] *= 50.0  # stiff: the torque limits become active
        alpha = rng.uniform(0.0, 1.0, controller.profiles(len(scenario.tasks)))
        u = controller.torques(kin, stack, alpha)
        expected = _full_ghc_torques(controller, kin, stack, alpha)
        bound_active += int(np.any(np.isclose(np.abs(expected), robot.effort_limit, rtol=1e-9)))
        np.testing.assert_allclose(np.asarray(u), np.clip(expected, -robot.effort_limit, robot.effort_limit), atol=1e-6)
    assert bound_active >= 1  # some trials have a torque limit active


def _free_state(scenario):
    """A state at rest in the middle of the joint ranges, the scenario's rows at step 0."""
    robot = scenario.robot
    kin = Kinematics(robot)
    kin.update(scenario.q0, np.zeros(robot.nv))
    for task in scenario.tasks:
        task.reset(kin, scenario.times)
    stack = TaskStack(scenario.tasks, robot.nv)
    stack.update(kin, 0)
    return kin, stack


def test_a_two_level_stack_is_the_null_space_projected_solution_when_no_bound_is_active(kuka_table):
    """qdd = A1^+ b1 + (A2 N1)^+ (b2 - A2 A1^+ b1), N1 = I - A1^+ A1 (Siciliano & Slotine): the
    classic strict hierarchy, derived independently of the QPs."""
    controller = controllers.make("hqp", orders=[["flange", "posture"]], regularization=1e-12)
    kin, stack = _free_state(kuka_table)
    stack.b[:] *= 0.01  # gentle: no torque or joint bound is active
    controller.reset(kuka_table.robot, kuka_table.tasks, kuka_table.dt)
    u = np.asarray(controller.torques(kin, stack, np.array([0.5])))
    A1, b1 = stack[0]
    A2, b2 = stack[1]
    pinv1 = np.linalg.pinv(A1)
    N1 = np.eye(7) - pinv1 @ A1
    qdd = pinv1 @ b1 + np.linalg.pinv(A2 @ N1) @ (b2 - A2 @ pinv1 @ b1)
    expected = kin.inertia @ qdd + kin.bias
    assert np.all(np.abs(expected) < kuka_table.robot.effort_limit)  # the bounds were not active
    np.testing.assert_allclose(u, expected, atol=1e-6)


@pytest.mark.parametrize("stiffness", [1.0, 50.0])
def test_a_higher_level_is_never_degraded_by_a_lower_one(jaco_wall, stiffness, rng):
    """Level 1's task acceleration is the same whether the stack ends there or goes on (with
    torque bounds active under stiff tasks); level 2 holds level 1's exactly."""
    from .conftest import random_state

    order = ["end-effector", "link 4", "posture"]
    full = controllers.make("hqp", orders=[order])
    robot = jaco_wall.robot
    kin = Kinematics(robot)
    stack = TaskStack(jaco_wall.tasks, robot.nv)
    full.reset(robot, jaco_wall.tasks, jaco_wall.dt)
    active = 0
    for _ in range(8):
        q, qd = random_state(robot, rng)
        kin.update(q, 0.2 * qd)
        for task in jaco_wall.tasks:
            task.reset(kin, jaco_wall.times)
        stack.update(kin, 0)
        stack.b[:] *= stiffness
        u = np.asarray(full.torques(kin, stack, np.array([0.5])))
        qdd = kin.solve_inertia(u - kin.bias)
        active += int(np.any(np.isclose(np.abs(u), robot.effort_limit)))
        # the top level alone: the same QP with nothing below it
        alone = controllers.make("hqp", orders=[order[:1]])
        alone.reset(robot, jaco_wall.tasks[:1], jaco_wall.dt)
        top = TaskStack(jaco_wall.tasks[:1], robot.nv)
        top.update(kin, 0)
        top.b[:] *= stiffness
        u_top = np.asarray(alone.torques(kin, top, np.array([0.5])))
        qdd_top = kin.solve_inertia(u_top - kin.bias)
        A1 = stack[0].A
        np.testing.assert_allclose(A1 @ qdd, A1 @ qdd_top, atol=1e-6 * (1 + np.abs(A1 @ qdd_top).max()))
    if stiffness > 1.0:
        assert active >= 1  # torque bounds were active


def test_hqp_orders_must_rank_every_task_once(jaco_wall):
    controller = controllers.make("hqp", orders="end-effector>posture")
    with pytest.raises(ConfigurationError, match="must rank every task once; the tasks are: end-effector, link 4"):
        controller.reset(jaco_wall.robot, jaco_wall.tasks, jaco_wall.dt)
    assert controllers.make("hqp", orders="a>b;b>a").orders == [[["a"], ["b"]], [["b"], ["a"]]]
    assert controllers.make("hqp", orders="a + b>c").orders == [[["a", "b"], ["c"]]]
    assert controllers.make("hqp", orders=[["a", ["b", "c"]]]).orders == [[["a"], ["b", "c"]]]
    with pytest.raises(ConfigurationError, match="end-effector \\+ link 4 > end-effector > posture"):
        controllers.make("hqp", orders="end-effector+link 4>end-effector>posture").reset(
            jaco_wall.robot, jaco_wall.tasks, jaco_wall.dt
        )


@pytest.mark.parametrize("solver", qp_solver_names())
def test_every_installed_qp_solver_gives_proxsuites_torques(kuka_table, solver):
    """`softprio evaluate kuka-table --controller uf-qp --option qp_solver=S`: every solver
    qpsolvers has installed (and the two driven directly) gives ProxSuite's torques."""
    short = kuka_table.with_horizon(1.5)

    def torques(name):
        built = controllers.for_scenario(short, "uf-qp", {"qp_solver": name})
        return RolloutEngine(Problem.of(short, built)).run("manual", detail=True).u

    np.testing.assert_allclose(torques(solver), torques("proxsuite"), atol=1e-6, rtol=0.0)


def test_an_unknown_qp_solver_names_the_installed_ones(kuka_table):
    with pytest.raises(ConfigurationError, match="proxsuite") as info:
        controllers.for_scenario(kuka_table, "uf-qp", {"qp_solver": "no-such-solver"})
    assert all(name in str(info.value) for name in qp_solver_names())


def test_the_qp_options_are_a_record_and_flat_where_a_user_types_them():
    from softprio_qp.controllers import make
    from softprio_qp.controllers.qp import QPOptions

    ghc = make("ghc", eps_abs=1e-8, metric="inertia")  # flat, as --option gives them
    assert ghc.qp == QPOptions(eps_abs=1e-8) and ghc.metric == "inertia"
    assert make("ghc").qp.eps_abs == 1e-6 and make("hqp").qp.qp_solver == "daqp"  # each one's default
    options = ghc.options()
    assert options["eps_abs"] == 1e-8 and options["metric"] == "inertia" and options["qp_solver"] == "proxsuite"
    assert make("ghc", **options).options() == options  # what result.json records builds it again
    with pytest.raises(ConfigurationError, match=r"horizon must be a whole number in \[1, 10000\]"):
        QPOptions(horizon=0)
    with pytest.raises(ConfigurationError, match="joint_limits"):
        make("uf-qp", joint_limits="maybe")
    with pytest.raises(ConfigurationError, match="eps_abs"):  # an unknown option lists the valid ones
        make("uf-qp", eps=1e-3)
