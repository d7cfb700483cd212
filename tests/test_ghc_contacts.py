"""``ghc`` on contacts: the reduced QP over ``(z, f)`` against the QP over every task's
acceleration and the wrenches, and ``check_controller``'s optimality check on the Talos."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import controllers, scenarios
from softprio_qp.controllers.contact_qp import ContactQP, tightened
from softprio_qp.controllers.projectors import generalized_projectors
from softprio_qp.kinematics import Kinematics
from softprio_qp.stack import TaskStack
from softprio_qp.testing import check_controller


@pytest.fixture(scope="module")
def mission():
    return scenarios.make("talos-table")


def _full_space_torques(controller, kin, stack, alpha, contacts):
    """GHC over ``chi = (qdd_1 .. qdd_nt)`` and the wrenches ``f``, as Liu et al. pose the task
    part, with the contacts' rows written here from their definitions (no torque on the base,
    the soles do not accelerate, the torque limits, the joint bounds on ``z = sum_i P_i qdd_i``
    and each sole's conditions), solved by DAQP directly."""
    import daqp

    robot = kin.robot
    nv, w = robot.nv, controller.regularization
    contact = ContactQP(robot, contacts)
    jacobian, drift = contact.jacobian_and_drift(kin)
    n_f = len(drift)
    jacobians = [stack.A[s] for s in stack.slices]
    projectors = generalized_projectors(jacobians, controller.priority_matrix(alpha), None, controller.rank_tol)
    stacked = np.hstack(projectors)  # z = stacked @ chi
    n_chi = stacked.shape[1]
    torque = np.hstack([kin.inertia @ stacked, -jacobian.T])  # u - h over (chi, f)
    H = 2.0 * w * torque.T @ torque
    H[:n_chi, :n_chi] += 2.0 * w * np.eye(n_chi)
    H[n_chi:, n_chi:] += 2e-9 * np.eye(n_f)  # the wrenches' regularisation (WRENCH_REGULARIZATION)
    g = 2.0 * w * torque.T @ kin.bias
    for i, s in enumerate(stack.slices):
        A, b = stack.A[s], stack.b[s]
        block = slice(i * nv, (i + 1) * nv)
        H[block, block] += 2.0 * A.T @ A
        g[block] -= 2.0 * A.T @ b
    base, act = ~robot.actuated, robot.actuated
    cones = [tightened(c.resolved(robot)).rows() for c in contacts]
    cone = np.zeros((sum(len(d) for _, d in cones), n_chi + n_f))
    at, start = n_chi, 0
    for C, d in cones:
        cone[start : start + len(d), at : at + C.shape[1]] = C
        start, at = start + len(d), at + C.shape[1]
    lo, hi = controller._bounds(kin)
    effort = np.asarray(robot.effort_limit)[act]
    rows = np.vstack([
        torque[base], np.hstack([jacobian @ stacked, np.zeros((n_f, n_f))]), torque[act],
        np.hstack([stacked, np.zeros((nv, n_f))]), cone,
    ])  # fmt: skip
    bias = kin.bias
    upper = np.concatenate([-bias[base], -drift, effort - bias[act], hi, np.concatenate([d for _, d in cones])])
    lower = np.concatenate([-bias[base], -drift, -effort - bias[act], lo, np.full(len(cone), -1e30)])
    upper, lower = np.minimum(upper, 1e30), np.maximum(lower, -1e30)
    sense = np.where(upper == lower, 5, 0).astype(np.int32)  # DAQP: 5 marks an equality row
    box = np.full(n_chi + n_f, 1e30)
    senses = np.r_[np.zeros(len(box), np.int32), sense]
    x, _, flag, _ = daqp.solve(H, g, rows, np.r_[box, upper], np.r_[-box, lower], senses)
    assert flag >= 1
    return torque @ x + bias


@pytest.mark.parametrize("seed", range(3))
def test_ghc_over_z_and_the_wrenches_is_the_qp_over_every_tasks_acceleration(mission, seed):
    robot, rng = mission.robot, np.random.default_rng(seed)
    controller = controllers.make("ghc", qp_solver="daqp")
    controller.hold_contacts(mission.contacts)
    controller.reset(robot, mission.tasks, mission.dt)
    kin = Kinematics(robot)
    kin.update(mission.q0, np.zeros(robot.nv))
    tasks = list(mission.tasks)
    for task in tasks:
        task.reset(kin, mission.times)
    q = pin.integrate(robot.model, mission.q0, 0.05 * rng.standard_normal(robot.nv))
    kin.update(q, 0.1 * rng.standard_normal(robot.nv))
    stack = TaskStack(tasks, robot.nv)
    stack.update(kin, int(rng.integers(mission.n_steps)))
    alpha = rng.uniform(0.0, 1.0, controller.profiles(len(tasks)))
    u = np.asarray(controller.torques(kin, stack, alpha))
    expected = _full_space_torques(controller, kin, stack, alpha, mission.contacts)
    assert not u[~robot.actuated].any()
    assert np.allclose(u, expected, rtol=0, atol=1e-6 * (1 + np.abs(expected).max()))


@pytest.mark.parametrize("pairs", ["all", "ranking"])
def test_ghc_on_contacts_passes_check_controllers_optimality(mission, pairs):
    report = check_controller(controllers.make("ghc", pairs=pairs, qp_solver="daqp"), mission, states=4)
    assert report.checked["optimality"] == 4 and report.checked["no base torque"] == 4
    # its symbolic form on contacts (the same QP over accelerations and wrenches, DAQP's in the
    # generated code) gives the numeric torques (1e-11 relative measured)
    assert report.checked["symbolic torques"] == 4 and report.worst["symbolic torques"] <= 1e-8
