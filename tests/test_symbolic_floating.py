"""The symbolic kinematics and dynamics of robots on a floating base, against Pinocchio's.

Every quantity a control step on two feet reads (``M``, ``f``, a frame's pose, Jacobian and
classical acceleration, a sole's local Jacobian and spatial acceleration, the centre of mass with
its Jacobian and drift, the centroidal momentum matrix and its rate) is evaluated at random
configurations (random base pose and unit quaternion, joints in their ranges) and velocities,
and held to Pinocchio's own algorithms to 1e-10 (relative to the quantity's size).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import robots
from softprio_qp.symbolic import SymbolicKinematics, SymbolicRobot

FRAMES = {"talos": ("gripper_right_base_link", "left_sole_link"), "icub-standing": ("r_hand", "l_sole")}


def _symbolic(robot: robots.Robot, hand: int, sole: int) -> tuple[ca.Function, list[str]]:
    sym = SymbolicRobot(robot)
    theta, qd = ca.SX.sym("theta", sym.n_config), ca.SX.sym("qd", robot.nv)
    skin = SymbolicKinematics(sym, theta, qd)
    outputs = {
        "M": skin.inertia, "f": skin.bias, "p": skin.frame_position(hand), "R": skin.frame_rotation(hand),
        "J": skin.frame_jacobian(hand), "a": skin.frame_bias_acceleration(hand),
        "J local": skin.frame_local_jacobian(sole), "a local": skin.frame_local_drift(sole, False),
        "a classical": skin.frame_local_drift(sole, True), "com": skin.com_position(),
        "Jcom": skin.com_jacobian(), "acom": skin.com_bias_acceleration(), "Ag": skin.centroidal_map(),
        "dhg": skin.centroidal_bias(), "rate": skin.rate,
    }  # fmt: skip
    names = list(outputs)
    return ca.Function("f", [theta, qd], skin.substitute([outputs[k] for k in names])), names


def _pinocchio(robot: robots.Robot, q: np.ndarray, v: np.ndarray, hand: int, sole: int) -> dict[str, np.ndarray]:
    model, data = robot.model, robot.model.createData()
    lwa, local = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, pin.ReferenceFrame.LOCAL
    pin.computeAllTerms(model, data, q, v)
    pin.updateFramePlacements(model, data)
    out = {
        "M": np.triu(data.M) + np.triu(data.M, 1).T, "f": data.nle.copy(),
        "p": data.oMf[hand].translation.copy(), "R": data.oMf[hand].rotation.copy(),
        "J": pin.getFrameJacobian(model, data, hand, lwa),
        "a": pin.getFrameClassicalAcceleration(model, data, hand, lwa).vector,
        "J local": pin.getFrameJacobian(model, data, sole, local),
        "a local": pin.getFrameAcceleration(model, data, sole, local).vector,
        "a classical": np.r_[
            pin.getFrameClassicalAcceleration(model, data, sole, local).linear,
            pin.getFrameAcceleration(model, data, sole, local).angular,
        ],
    }  # fmt: skip
    zero = np.zeros(model.nv)
    out["com"] = pin.centerOfMass(model, data, q, v, zero).copy()
    out["acom"] = data.acom[0].copy()
    out["Jcom"] = pin.jacobianCenterOfMass(model, data, q).copy()
    out["Ag"] = pin.computeCentroidalMap(model, data, q).copy()
    rates = model.createData()
    pin.computeCentroidalMomentumTimeVariation(model, rates, q, v, zero)
    out["dhg"] = rates.dhg.vector.copy()
    # the configuration's rate, by Pinocchio's integration over a small step (central difference)
    step = 1e-6
    out["rate"] = (pin.integrate(model, q, step * v) - pin.integrate(model, q, -step * v)) / (2 * step)
    return out


@pytest.mark.parametrize("name", sorted(FRAMES))
def test_floating_base_terms_match_pinocchio(name):
    robot = robots.load(name)
    hand, sole = (robot.frame_id(f) for f in FRAMES[name])
    fn, names = _symbolic(robot, hand, sole)
    model = robot.model
    rng = np.random.default_rng(3)
    lower, upper = np.maximum(model.lowerPositionLimit, -2.0), np.minimum(model.upperPositionLimit, 2.0)
    for _ in range(3):
        q = pin.randomConfiguration(model, lower, upper)
        q[:3] = rng.normal(size=3)
        v = rng.normal(size=model.nv)
        values = dict(zip(names, (np.asarray(x) for x in fn(q, v))))
        reference = _pinocchio(robot, q, v, hand, sole)
        for key in names:
            want = reference[key]
            tol = 1e-10 * (1.0 + np.max(np.abs(want))) if key != "rate" else 1e-8
            np.testing.assert_allclose(values[key].reshape(want.shape), want, atol=tol, rtol=0, err_msg=key)


def test_a_fixed_base_keeps_its_angles_and_rates():
    robot = robots.load("jaco")
    sym = SymbolicRobot(robot)
    theta, qd = ca.SX.sym("theta", robot.nv), ca.SX.sym("qd", robot.nv)
    assert sym.n_config == robot.nv
    assert ca.is_equal(sym.configuration_rate(theta, qd), qd)


def test_the_balance_and_hand_tasks_pass_check_task_on_a_floating_base():
    """The tasks' symbolic rows equal their numeric ones on the free-flying Talos, and their rows
    are the rates of their values along paths (the momentum is a rate task: only its symbolic
    rows are checked here; tests/test_contacts.py holds its rows to the momentum's rate)."""
    from softprio_qp.tasks import AngularMomentumTask, CentreOfMassTask, FramePositionTask
    from softprio_qp.testing import check_task

    robot = robots.load("talos")
    for task in (CentreOfMassTask(np.array([0.0, 0.0, 0.8])), FramePositionTask(FRAMES["talos"][0], [0.4, -0.3, 0.8])):
        report = check_task(task, robot, states=3)
        assert report.checked["symbolic rows"] == 3 and report.checked["rows"] > 0
    report = check_task(AngularMomentumTask(), robot, states=3, raise_on_failure=False)
    assert report.checked["symbolic rows"] == 3 and report.worst["symbolic rows"] <= 1e-9


def test_the_symbolic_log6_is_pinocchios():
    from softprio_qp.simulators.contact_sim import log6

    rotation, translation = ca.SX.sym("R", 3, 3), ca.SX.sym("p", 3)
    function = ca.Function("log6", [rotation, translation], [log6(rotation, translation)])
    rng = np.random.default_rng(0)
    for scale in (1e-7, 1e-4, 1e-2, 0.5, 2.0):  # both branches of its coefficient
        placement = pin.exp6(pin.Motion(scale * rng.normal(size=6)))
        got = np.asarray(function(placement.rotation, placement.translation)).ravel()
        np.testing.assert_allclose(got, pin.log6(placement).vector, atol=1e-12, rtol=0)
