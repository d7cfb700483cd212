"""softprio_qp.testing on every shipped task and controller, and on parts made wrong on purpose."""

import dataclasses

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import controllers, robots, scenarios
from softprio_qp.compiled.rollout import compiler
from softprio_qp.controllers.uf import UFController
from softprio_qp.controllers.uf_qp import UFQPController
from softprio_qp.obstacles import MovingSphere
from softprio_qp.tasks import (
    FrameOrientationTask,
    FramePoseTask,
    FramePositionTask,
    GazeTask,
    JointTask,
    PostureTask,
    RepellerTask,
)
from softprio_qp.testing import ContractError, check_controller, check_task

EE = "j2s6s200_end_effector"
ROTATION = pin.utils.rpyToMatrix(0.3, -0.2, 0.5)


def _shipped_tasks():
    """One of every task type the package ships, on the robots its missions use them on."""
    ball = MovingSphere([0.5, -0.5, 0.5], [0.5, 0.5, 0.5], 0.1, t_start=0.0, t_end=4.0)  # checked at 1 s: moving
    return [
        ("jaco", FramePositionTask(EE, [0.0, -0.63, 0.7], kp=20.0, duration=2.0)),
        ("jaco", FramePoseTask(EE, [0.1, -0.5, 0.6], ROTATION, kp=[20, 20, 20, 10, 10, 10], duration=3.0)),
        ("jaco", FrameOrientationTask(EE, ROTATION, kp=10.0)),
        ("jaco", PostureTask(np.zeros(6), kp=30.0, duration=1.5)),
        ("icub", JointTask(["torso_pitch", "torso_roll", "torso_yaw"], np.zeros(3), kp=20.0)),
        # a safety distance larger than the arm's reach: the repeller acts at every state
        ("iiwa", RepellerTask("lbr_iiwa_link_7", ball, safe_distance=5.0, kp=50.0)),
    ]


@pytest.mark.parametrize("robot, task", _shipped_tasks(), ids=lambda x: x if isinstance(x, str) else type(x).__name__)
def test_every_shipped_task_keeps_its_contract(robot, task):
    report = check_task(task, robots.load(robot), time=1.0)
    assert report.ok and report.checked["rows"] >= 6 and report.checked["symbolic rows"] == 6
    assert report.worst["rows"] < 1e-6 and report.worst["symbolic rows"] < 1e-12


def test_the_gaze_tasks_documented_approximation_is_what_the_check_finds():
    # GazeTask's rows leave out the change of the direction to the point with the head's motion
    # (its docstring says so): against the derivative of its own error they are off
    icub = robots.load("icub")
    gaze = GazeTask("head", np.array([-1.0, 0.0, 0.0]), np.array([-0.3, 0.1, 0.3]), kp=20.0)
    with pytest.raises(ContractError, match=r"task 'head gaze' \(GazeTask\): rows off by"):
        check_task(gaze, icub)
    report = check_task(gaze, icub, raise_on_failure=False)
    assert report.worst["symbolic rows"] < 1e-12  # its two forms agree all the same


class _SteepPosition(FramePositionTask):
    """A Jacobian 1 % too large in the numeric form."""

    def twin_jacobian(self, kin, x_ref):
        return 1.01 * super().twin_jacobian(kin, x_ref)


class _NoSymbolicDrift(FramePositionTask):
    """The symbolic form forgets the drift."""

    def twin_drift(self, kin, x_ref):
        closed = super().twin_drift(kin, x_ref)
        return 0.0 * closed if isinstance(closed, ca.SX) else closed


def test_a_wrong_jacobian_or_a_forgotten_symbolic_drift_is_caught(jaco):
    with pytest.raises(ContractError, match=r"rows off by 0\.0"):
        check_task(_SteepPosition(EE, [0.0, -0.63, 0.7]), jaco)
    report = check_task(_NoSymbolicDrift(EE, [0.0, -0.63, 0.7]), jaco, raise_on_failure=False)
    assert not report.ok and report.worst["rows"] < 1e-6
    assert all("symbolic rows off by" in line for line in report.problems)


def test_a_check_of_no_state_is_refused(jaco):
    from softprio_qp.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="states must be a whole number >= 1"):
        check_task(FramePositionTask(EE, [0.0, -0.63, 0.7]), jaco, states=0)
    with pytest.raises(ConfigurationError, match="seed must be a whole number"):
        check_task(FramePositionTask(EE, [0.0, -0.63, 0.7]), jaco, seed=-1)


def test_a_task_that_never_acts_is_not_passed_unchecked():
    ball = MovingSphere([5.0, 0.0, 0.5], [5.0, 0.0, 0.5], 0.1, t_start=0.0, t_end=1.0)  # far beyond reach
    with pytest.raises(ContractError, match="rows not checked: its error did not move"):
        check_task(RepellerTask("lbr_iiwa_link_7", ball, safe_distance=0.3), robots.load("iiwa"))


@pytest.fixture(scope="module")
def kuka_short():
    return scenarios.make("kuka-table").with_horizon(1.0)


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
@pytest.mark.parametrize("name", controllers.names())
def test_every_registered_controller_keeps_its_contract(kuka_short, name):
    report = check_controller(controllers.for_scenario(kuka_short, name), kuka_short)
    assert report.ok and report.checked["symbolic torques"] == 4 and report.worst["symbolic torques"] < 1e-9
    assert ("torque-limit" in report.checked) == ("torque-limit" in controllers.make(name).enforces)
    # the QP controllers that state one QP per step are checked against another solver's optimum
    assert ("optimality" in report.checked) == (name in ("uf-qp", "ghc"))


class _Nudged(UFController):
    """Numeric torques 1 mN.m off the symbolic ones."""

    name = "nudged"

    def torques(self, kin, terms, alpha):
        return super().torques(kin, terms, alpha) + 1e-3


class _Misstated(UFQPController):
    """Solves its QP, but states one whose objective pulls the other way."""

    name = "misstated"
    solving = False

    def torques(self, kin, terms, alpha):
        self.solving = True
        try:
            return super().torques(kin, terms, alpha)
        finally:
            self.solving = False

    def stated_qp(self, kin, terms, alpha):
        stated = super().stated_qp(kin, terms, alpha)
        return stated if self.solving else dataclasses.replace(stated, g=-stated.g)


class _Restless(UFController):
    """Torques that change from one call to the next."""

    name = "restless"
    calls = 0

    def torques(self, kin, terms, alpha):
        type(self).calls += 1
        return super().torques(kin, terms, alpha) * (1.0 + 1e-9 * type(self).calls)


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_a_controller_whose_forms_differ_or_that_is_not_deterministic_is_caught(kuka_short):
    options = kuka_short.controller_options.get("uf", {})
    with pytest.raises(ContractError, match="symbolic torques off by"):
        check_controller(_Nudged(**options), kuka_short, states=1)
    with pytest.raises(ContractError, match="optimality off by"):
        misstated = _Misstated.from_options(**kuka_short.controller_options.get("uf-qp", {}))
        check_controller(misstated, kuka_short, states=1)
    report = check_controller(_Restless(**options), kuka_short, states=2, raise_on_failure=False)
    assert [line.split(" off by")[0] for line in report.problems].count(
        "controller 'restless' on kuka-table: deterministic"
    ) == 2
