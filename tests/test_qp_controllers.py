"""uf-qp and ghc: the QP controllers against closed forms, limits and each other."""

import numpy as np
import pytest

from softprio_qp import ConfigurationError, FramePositionTask, Kinematics, PostureTask, RolloutEngine, controllers
from softprio_qp.controllers.qp_solvers import WarmQP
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
    unconstrained = RolloutEngine(stiff, "uf", stop_on_violation=False).run(np.full(15, 4.0))
    assert np.abs(unconstrained.u).max(axis=0).max() > 80.0  # uf alone breaks the limits
    for name, n in (("uf-qp", 15), ("ghc", 15)):
        result = RolloutEngine(stiff, name, stop_on_violation=False).run(np.full(n, 4.0))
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
    wild = RolloutEngine(stiff, "uf", stop_on_violation=False).run(np.full(10, 4.0))
    assert np.any(np.abs(wild.u) > effort)  # the closed form asks for more than the arm has
    for name, n in (("uf-qp", 10), ("ghc", 5)):
        result = RolloutEngine(stiff, name, stop_on_violation=False).run(np.full(n, -4.0))
        assert result.steps > 0
        assert np.all(np.abs(result.u) <= effort + 1e-9), name


def test_ghc_needs_pairs_and_valid_options():
    assert controllers.make("ghc").profiles(3) == 3
    assert controllers.make("ghc", activations=True).profiles(3) == 6
    assert controllers.make("ghc").profiles(2) == 1
    with pytest.raises(ConfigurationError, match="identity"):
        controllers.make("ghc", metric="kinetic")


def test_qp_failure_gives_a_reason_and_a_defined_fallback(jaco_wall):
    short = jaco_wall.with_horizon(0.5)
    # one iteration at an unreachable accuracy: ProxSuite cannot converge (and is called every
    # step, not only when the previous active set fails)
    starved = controllers.make(
        "uf-qp", metric="resolved-acceleration", max_iter=1, eps_abs=1e-14, reuse_active_set=False
    )
    result = RolloutEngine(short, starved).run(np.zeros(15))
    assert result.reason == "qp-failed" and result.fitness == -1.0
    assert "ProxSuite" in result.message


@pytest.mark.parametrize("name", ["uf-qp", "ghc"])
def test_proxsuite_and_daqp_agree_and_repeat(jaco_wall, name):
    short = jaco_wall.with_horizon(2.0)
    short.obstacles = []
    results = {}
    for solver in ("proxsuite", "daqp"):
        engine = RolloutEngine(short, controllers.for_scenario(short, name, {"qp_solver": solver}))
        theta = np.zeros(engine.n_params)
        results[solver] = engine.run(theta)
        again = RolloutEngine(short, controllers.for_scenario(short, name, {"qp_solver": solver})).run(theta)
        np.testing.assert_array_equal(results[solver].u, again.u)  # bit for bit
    np.testing.assert_allclose(results["proxsuite"].u, results["daqp"].u, atol=1e-6)
    with pytest.raises(ConfigurationError, match="daqp"):
        controllers.make(name, qp_solver="osqp")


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
        runs[reuse] = (RolloutEngine(stiff, controller, stop_on_violation=False).run(theta), controller)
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
    RolloutEngine(stiff, controller, stop_on_violation=False).run(np.full(5, -4.0))
    (qp,) = made
    assert qp.shortcuts > 0
    assert len(qp.records) >= 0.95 * stiff.n_steps  # a cold ProxSuite may miss a few degenerate ones
    for mine, reference, violation, scale in qp.records:
        assert violation <= 1e-8 * scale
        assert mine <= reference + 1e-7 * (1.0 + abs(reference))
