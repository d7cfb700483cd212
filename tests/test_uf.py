"""The UF controller against independent derivations of eq. 4, 5 and 6."""

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from softprio_qp import ConfigurationError, FramePositionTask, Kinematics, PostureTask, controllers
from softprio_qp.stack import TaskStack

from .conftest import random_state

METRICS = ["minimum-torque", "operational-space", "resolved-acceleration"]


def _setup(robot, seed):
    rng = np.random.default_rng(seed)
    tasks = [
        FramePositionTask("j2s6s200_end_effector", rng.uniform(-0.5, 0.5, 3) + [0, 0, 0.6], kp=20.0),
        FramePositionTask("j2s6s200_link_4", rng.uniform(-0.4, 0.4, 3) + [0, 0, 0.5], kp=10.0),
        PostureTask(rng.uniform(1.0, 3.0, 6), kp=30.0),
    ]
    for task in tasks:
        task.bind(robot)
    kin = Kinematics(robot)
    q, qd = random_state(robot, rng)
    kin.update(q, qd)
    for task in tasks:
        task.reset(kin, np.array([0.0]))
    stack = TaskStack(tasks, robot.nv)
    stack.update(kin, 0)
    return kin, tasks, stack


def _metric_matrix(metric, mass):
    return {
        "minimum-torque": np.eye(len(mass)),
        "operational-space": np.linalg.inv(mass),
        "resolved-acceleration": np.linalg.matrix_power(np.linalg.inv(mass), 2),
    }[metric]


def _argmin_eq5(A, b, mass, f, weight, lam):
    """argmin_u |A M^-1 (u - f) - b|^2 + u^T (N / lam) u, by its normal equations."""
    Mi = A @ np.linalg.inv(mass)
    return np.linalg.solve(Mi.T @ Mi + weight / lam, Mi.T @ (b + Mi @ f))


def _eq4(A, b, mass, f, weight):
    """u = N^-1/2 (A M^-1 N^-1/2)^# (b + A M^-1 f) with a matrix square root and pinv."""
    root_inv = np.linalg.inv(np.real(scipy.linalg.sqrtm(weight)))
    Minv = np.linalg.inv(mass)
    return root_inv @ np.linalg.pinv(A @ Minv @ root_inv) @ (b + A @ Minv @ f)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), metric=st.sampled_from(METRICS), lam=st.sampled_from([1.0, 30.0, 1e4]))
def test_closed_form_is_the_argmin_of_eq5_and_sums_with_the_weights(jaco, seed, metric, lam):
    kin, tasks, stack = _setup(jaco, seed)
    ctrl = controllers.make("uf", metric=metric, lam=lam)
    ctrl.reset(jaco, tasks, 0.01)
    mass, f = kin.inertia, kin.bias
    weight = _metric_matrix(metric, mass)
    per_task = []
    for i in range(3):
        one_hot = np.eye(3)[i]
        u_i = ctrl.torques(kin, stack, one_hot)
        A, b = stack[i]
        expected = _argmin_eq5(A, b, mass, f, weight, lam)
        np.testing.assert_allclose(u_i, expected, rtol=1e-6, atol=1e-8 * (1 + np.abs(expected).max()))
        per_task.append(u_i)
    alpha = np.random.default_rng(seed).uniform(0, 1, 3)
    np.testing.assert_allclose(ctrl.torques(kin, stack, alpha), sum(a * u for a, u in zip(alpha, per_task)), atol=1e-9)


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("task_index", [0, 2])
def test_eq6_tends_to_eq4_as_lambda_grows(jaco, metric, task_index):
    kin, tasks, stack = _setup(jaco, 7)
    A, b = stack[task_index]
    exact = _eq4(A, b, kin.inertia, kin.bias, _metric_matrix(metric, kin.inertia))
    gaps = []
    for lam in [1e1, 1e3, 1e5, 1e7, 1e9]:
        ctrl = controllers.make("uf", metric=metric, lam=lam)
        ctrl.reset(jaco, tasks, 0.01)
        gaps.append(np.linalg.norm(ctrl.torques(kin, stack, np.eye(3)[task_index]) - exact))
    assert all(later < earlier for earlier, later in zip(gaps, gaps[1:]))
    assert gaps[-1] <= 1e-6 * max(1.0, np.linalg.norm(exact))


@pytest.mark.parametrize("metric", METRICS)
def test_single_feasible_task_is_realised(jaco, metric):
    for seed in (1, 2, 3):
        kin, tasks, stack = _setup(jaco, seed)
        ctrl = controllers.make("uf", metric=metric, lam=1e12)
        ctrl.reset(jaco, tasks, 0.01)
        for i in range(3):
            u = ctrl.torques(kin, stack, np.eye(3)[i])
            qdd = np.linalg.solve(kin.inertia, u - kin.bias)  # the dynamics, M qdd + f = u
            A, b = stack[i]
            np.testing.assert_allclose(A @ qdd, b, rtol=1e-5, atol=1e-5)


def test_adaptive_lambda_damps_near_a_singularity(jaco):
    # near the candle (arm straight up) the end-effector position Jacobian is almost rank 1
    task = FramePositionTask("j2s6s200_end_effector", [0.0, -0.63, 0.7], kp=20.0)
    task.bind(jaco)
    kin = Kinematics(jaco)
    kin.update(jaco.configuration([0, np.pi, np.pi - 0.02, 0, np.pi - 0.02, 0]), np.zeros(6))
    task.reset(kin, np.array([0.0]))
    stack = TaskStack([task], jaco.nv)
    stack.update(kin, 0)
    fixed = controllers.make("uf", metric="resolved-acceleration", lam=1e6)
    adaptive = controllers.make(
        "uf", metric="resolved-acceleration", lam=1e6, adaptive=True, epsilon=0.01, damping=0.05
    )
    for c in (fixed, adaptive):
        c.reset(jaco, [task], 0.01)
    damped = np.linalg.norm(adaptive.torques(kin, stack, np.ones(1)))
    assert damped < 0.5 * np.linalg.norm(fixed.torques(kin, stack, np.ones(1)))
    # away from singularities the adaptive rule leaves lambda as it is
    kin.update(jaco.configuration([0, 2.9, 1.3, -2.07, 1.4, 0]), np.zeros(6))
    stack.update(kin, 0)
    same = fixed.torques(kin, stack, np.ones(1))
    np.testing.assert_allclose(adaptive.torques(kin, stack, np.ones(1)), same)


def test_bad_options_are_refused():
    from softprio_qp import UnknownNameError

    with pytest.raises(ConfigurationError, match="resolved-acceleration"):
        controllers.make("uf", metric="kinetic")
    with pytest.raises(ConfigurationError, match=r"lam must be in \(0, 1e\+12\]"):
        controllers.make("uf", lam=-1.0)
    with pytest.raises(UnknownNameError, match="Valid controllers: .*uf"):
        controllers.make("fu")


@pytest.mark.parametrize("metric", METRICS)
def test_bias_once_cancels_the_bias_forces_exactly_once(jaco, metric):
    # independent derivation of the variant: u = f + sum_i alpha_i u_i(b_i alone), so
    # M^-1 (u - f) = sum_i alpha_i A_i^# b_i in the exact limit, whatever the weights sum to
    kin, tasks, stack = _setup(jaco, 5)
    once = controllers.make("uf", metric=metric, lam=1e12, bias="once")
    eq8 = controllers.make("uf", metric=metric, lam=1e12)
    for c in (once, eq8):
        c.reset(jaco, tasks, 0.01)
    mass, f = kin.inertia, kin.bias
    # all weights zero: the variant holds the arm against gravity, eq. 8 lets it fall
    np.testing.assert_allclose(once.torques(kin, stack, np.zeros(3)), f, atol=1e-12)
    np.testing.assert_allclose(eq8.torques(kin, stack, np.zeros(3)), 0.0, atol=1e-12)
    weight = _metric_matrix(metric, mass)
    alpha = np.array([0.7, 0.4, 0.05])
    expected = f + sum(a * _eq4(*stack[i], mass, np.zeros(jaco.nv), weight) for i, a in enumerate(alpha))
    got = once.torques(kin, stack, alpha)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6 * np.abs(expected).max())
    # one task at full weight: both realise it (the bias forces are cancelled once either way)
    for c in (once, eq8):
        qdd = np.linalg.solve(mass, c.torques(kin, stack, np.eye(3)[0]) - f)
        np.testing.assert_allclose(stack[0][0] @ qdd, stack[0][1], rtol=1e-5, atol=1e-5)
    with pytest.raises(ConfigurationError, match="bias rules: once, per-task"):
        controllers.make("uf", bias="twice")
