import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import (
    ConfigurationError,
    FrameOrientationTask,
    FramePoseTask,
    FramePositionTask,
    Kinematics,
    PostureTask,
    ShapeError,
    UnknownNameError,
)

from .conftest import random_state

EE = "j2s6s200_end_effector"


def _tasks(robot):
    rotation = pin.utils.rpyToMatrix(0.3, -0.2, 0.5)
    tasks = [
        FramePositionTask(EE, [0.0, -0.63, 0.7], kp=20.0, duration=2.0),
        FramePositionTask("j2s6s200_link_4", [-0.31, -0.47, 0.58], kp=15.0),
        FramePoseTask(EE, [0.1, -0.5, 0.6], rotation, kp=[20, 20, 20, 10, 10, 10], duration=3.0),
        PostureTask(robot.configuration([1.0, 2.9, 1.3, -2.0, 1.4, 0.5]), kp=30.0, duration=1.5),
        FrameOrientationTask(EE, rotation, kp=10.0, duration=2.0),
    ]
    for task in tasks:
        task.bind(robot)
    return tasks


def _task_value(task, kin):
    """The task's output whose second derivative the rows constrain."""
    if isinstance(task, PostureTask):
        return pin.difference(kin.model, kin.robot.configuration(task.reference.final), kin.q)
    return kin.frame_position(task.frame_id).copy()


@pytest.mark.parametrize("index", range(5))
def test_task_jacobian_against_finite_differences(jaco, rng, index):
    task = _tasks(jaco)[index]
    kin = Kinematics(jaco)
    q, qd = random_state(jaco, rng)
    kin.update(q, qd)
    task.reset(kin, np.array([0.0, 0.01]))
    A = task.terms(kin, 0).A.copy()
    h = 1e-6
    for _ in range(3):
        v = rng.normal(size=6)
        kin.update(pin.integrate(jaco.model, q, h * v), qd)
        plus = _task_value(task, kin)
        rotates = isinstance(task, (FramePoseTask, FrameOrientationTask))
        rot_plus = kin.frame_rotation(task.frame_id).copy() if rotates else None
        kin.update(pin.integrate(jaco.model, q, -h * v), qd)
        minus = _task_value(task, kin)
        rot_minus = kin.frame_rotation(task.frame_id).copy() if rotates else None
        if not isinstance(task, FrameOrientationTask):
            linear = A[:3] @ v if isinstance(task, FramePoseTask) else A @ v
            np.testing.assert_allclose((plus - minus) / (2 * h), linear, atol=1e-6)
        if rot_plus is not None:
            omega = pin.log3(rot_plus @ rot_minus.T) / (2 * h)  # world-frame angular velocity
            np.testing.assert_allclose(omega, A[-3:] @ v, atol=1e-6)


@pytest.mark.parametrize("index", [0, 1, 3])
def test_rows_impose_the_error_dynamics(jaco, rng, index):
    """If A qdd = b then e'' + Kd e' + Kp e = 0 for e = reference - value (finite differences)."""
    task = _tasks(jaco)[index]
    kin = Kinematics(jaco)
    q, qd = random_state(jaco, rng)
    dt = 1e-3
    times = np.arange(5) * dt
    kin.update(q, qd)
    # a reference that starts elsewhere: reset from a different state, then evaluate at q
    q_ref0, _ = random_state(jaco, rng)
    kin.update(q_ref0, np.zeros(6))
    task.reset(kin, times)
    kin.update(q, qd)
    A, b = task.terms(kin, 1)
    qdd = np.linalg.lstsq(A, b, rcond=None)[0]  # realises A qdd = b exactly (A has full row rank)
    np.testing.assert_allclose(A @ qdd, b, atol=1e-8)
    # integrate exactly along qdd with a tiny step, measure value derivatives numerically
    h = 1e-5

    def value_at(s):
        qs = pin.integrate(jaco.model, q, s * qd + 0.5 * s * s * qdd)
        kin.update(qs, qd + s * qdd)
        return _task_value(task, kin)

    v0, vp, vm = value_at(0.0), value_at(h), value_at(-h)
    velocity = (vp - vm) / (2 * h)
    acceleration = (vp - 2 * v0 + vm) / h**2
    x_ref, xd_ref, xdd_ref = task.split_reference(task.ref[1])
    if isinstance(task, PostureTask):
        # reference (-) value, wrapped
        error = pin.difference(jaco.model, q, jaco.configuration(x_ref))
        lhs = acceleration + task.kd * velocity - task.kp * error
    else:
        lhs = acceleration + task.kd * velocity + task.kp * (v0 - x_ref)
    np.testing.assert_allclose(lhs, xdd_ref + task.kd * xd_ref, atol=2e-3)  # xdd* + Kd xd*


def test_bad_targets_and_frames(jaco):
    with pytest.raises(ShapeError, match="3 entries"):
        FramePositionTask(EE, [0.0, 1.0])
    with pytest.raises(ShapeError, match="finite"):
        FramePositionTask(EE, [0.0, np.nan, 1.0])
    with pytest.raises(UnknownNameError, match="Valid frames"):
        FramePositionTask("hand", [0.0, 0.0, 1.0]).bind(jaco)
    with pytest.raises(ShapeError, match="nv = 6 joint angles or nq = 9"):
        PostureTask(np.zeros(5)).bind(jaco)
    with pytest.raises(ShapeError, match="rotation"):
        FramePoseTask(EE, [0, 0, 1], np.ones((3, 3)))
    with pytest.raises(ShapeError, match="scalar or have 6 entries"):
        PostureTask(np.zeros(6), kp=[1.0, 2.0]).bind(jaco)
    with pytest.raises(ConfigurationError, match="non-negative"):
        PostureTask(np.zeros(6), kp=-1.0).bind(jaco)
    with pytest.raises(ConfigurationError, match="non-negative"):
        FramePositionTask(EE, [0.0, 0.0, 1.0], kd=[1.0, -1.0, 1.0])


def test_minimum_jerk_reference_reaches_the_target(jaco):
    task = _tasks(jaco)[0]
    kin = Kinematics(jaco)
    kin.update(jaco.configuration([0.0, 2.9, 1.3, -2.07, 1.4, 0.0]), np.zeros(6))
    times = np.arange(0.0, 3.0, 0.01)
    task.reset(kin, times)
    path = task.ref[:, :3]
    np.testing.assert_allclose(path[0], kin.frame_position(task.frame_id))
    np.testing.assert_allclose(path[-1], task.target)
    speed = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.01
    distance = np.linalg.norm(task.target - path[0])
    assert speed.max() <= 1.875 * distance / 2.0 + 1e-6  # minimum-jerk peak speed
