"""``uf`` on contacts: the closed form on the contact-consistent dynamics, against derivations
that do not use it.

* the affine maps ``qdd = B tau + c``, ``f = F tau + f0`` against the KKT system of the
  constrained dynamics, solved directly at random states;
* each task's closed form ``u_i`` against the equality-constrained QP it solves (over torques,
  accelerations and wrenches, by its own KKT system), for the three metrics, and eq. 8's sum;
* ``bias="once"``: the holding torque is the least-norm torque of least ``|qdd|`` (a
  pseudo-inverse of the KKT-derived map), and the robot at rest under it does not move;
* no torque on the base, and the episode on the Talos: the wrenches close the equation of motion.
"""

from __future__ import annotations

import numpy as np
import pytest

from softprio_qp import scenarios
from softprio_qp.controllers.contact_dynamics import contact_dynamics
from softprio_qp.controllers.contact_qp import ContactQP
from softprio_qp.controllers.uf import UFController
from softprio_qp.kinematics import Kinematics
from softprio_qp.stack import TaskStack

METRICS = ["minimum-torque", "operational-space", "resolved-acceleration"]


@pytest.fixture(scope="module")
def mission():
    return scenarios.make("talos-table")


def _random_step(mission, seed):
    """The mission's kinematics and task rows at a random state near its start (both soles in
    some placement: the contacts hold wherever the soles are), at a random step."""
    import pinocchio as pin

    robot, rng = mission.robot, np.random.default_rng(seed)
    q = pin.integrate(robot.model, mission.q0, 0.2 * rng.standard_normal(robot.nv))
    qd = 0.5 * rng.standard_normal(robot.nv)
    kin = Kinematics(robot)
    kin.update(mission.q0, np.zeros(robot.nv))
    tasks = list(mission.tasks)
    for task in tasks:
        task.reset(kin, mission.times)
    kin.update(q, qd)
    stack = TaskStack(tasks, robot.nv)
    stack.update(kin, int(rng.integers(mission.n_steps)))
    return kin, stack


def _kkt_dynamics(kin, jacobian, drift, tau):
    """``qdd, f`` of ``[M -J^T; J 0] [qdd; f] = [S^T tau - h; -Jdot qd]``, solved directly."""
    nv, n_f = kin.robot.nv, len(drift)
    select = np.eye(nv)[:, kin.robot.actuated]
    system = np.block([[kin.inertia, -jacobian.T], [jacobian, np.zeros((n_f, n_f))]])
    x = np.linalg.solve(system, np.r_[select @ tau - kin.bias, -drift])
    return x[:nv], x[nv:]


def _task_qp(kin, jacobian, drift, a, b, lam, metric, bias=True):
    """The torque of ``min |tau|_N^2 + lam |a qdd - b|^2`` over ``(tau, qdd, f)`` under the
    dynamics and the contacts (without the bias forces and drift when ``bias`` is False), by
    the KKT system of that equality-constrained QP."""
    robot = kin.robot
    nv, n_f = robot.nv, len(drift)
    select = np.eye(nv)[:, robot.actuated]
    n_a = select.shape[1]
    minv = np.linalg.inv(kin.inertia)
    weight = {"minimum-torque": np.eye(nv), "operational-space": minv, "resolved-acceleration": minv @ minv}[metric]
    n = n_a + nv + n_f
    H = np.zeros((n, n))
    H[:n_a, :n_a] = 2.0 * select.T @ weight @ select
    H[n_a : n_a + nv, n_a : n_a + nv] = 2.0 * lam * a.T @ a
    g = np.zeros(n)
    g[n_a : n_a + nv] = -2.0 * lam * a.T @ b
    E = np.block([
        [-select, kin.inertia, -jacobian.T],
        [np.zeros((n_f, n_a)), jacobian, np.zeros((n_f, n_f))],
    ])  # fmt: skip
    e = np.r_[-kin.bias, -drift] if bias else np.zeros(nv + n_f)
    kkt = np.block([[H, E.T], [E, np.zeros((len(e), len(e)))]])
    return np.linalg.solve(kkt, np.r_[-g, e])[:n_a]


@pytest.mark.parametrize("seed", range(4))
def test_the_contact_dynamics_are_the_kkt_solution(mission, seed):
    kin, _ = _random_step(mission, seed)
    contact = ContactQP(mission.robot, mission.contacts)
    jacobian, drift = contact.jacobian_and_drift(kin)
    dyn = contact_dynamics(kin, jacobian, drift)
    tau = np.random.default_rng(seed).normal(0.0, 20.0, dyn.B.shape[1])
    qdd, f = _kkt_dynamics(kin, jacobian, drift, tau)
    assert np.allclose(dyn.B @ tau + dyn.c, qdd, rtol=0, atol=1e-9 * (1 + np.abs(qdd).max()))
    assert np.allclose(dyn.F @ tau + dyn.f0, f, rtol=0, atol=1e-9 * (1 + np.abs(f).max()))
    assert np.allclose(jacobian @ dyn.B, 0.0, atol=1e-9)  # the contacts do not move under any torque


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("seed", range(3))
def test_each_tasks_closed_form_is_the_equality_constrained_qp_it_solves(mission, metric, seed):
    kin, stack = _random_step(mission, 10 + seed)
    lam = [1e2, 1e3, 1e4, 3e2]
    controller = UFController(metric=metric, lam=lam)
    controller.hold_contacts(mission.contacts)
    controller.reset(mission.robot, mission.tasks, mission.dt)
    jacobian, drift = controller._contact.jacobian_and_drift(kin)
    rows = np.cumsum([0] + [t.dim for t in mission.tasks])
    act = mission.robot.actuated
    expected_sum = np.zeros(int(act.sum()))
    alpha = np.array([0.7, 0.4, 0.2, 0.9])
    for i in range(len(mission.tasks)):
        one = np.zeros(len(mission.tasks))
        one[i] = 1.0
        u = controller.torques(kin, stack, one)
        a, b = stack.A[rows[i] : rows[i + 1]], stack.b[rows[i] : rows[i + 1]]
        expected = _task_qp(kin, jacobian, drift, a, b, lam[i], metric)
        assert not u[~act].any()  # nothing on the base
        # 1e-9 of the torques' size, times lambda / 1e3 past 1e3: the QP's condition number grows
        # as lambda, and both solutions are stationary to the same residual (measured: 2.3e-8 N.m
        # of 21.5 on the angular-momentum task at lambda = 1e4, 4e-12 at 1e2)
        tol = 1e-9 * max(1.0, lam[i] / 1e3) * (1 + np.abs(expected).max())
        assert np.allclose(u[act], expected, rtol=0, atol=tol)
        expected_sum += alpha[i] * expected
    u = controller.torques(kin, stack, alpha)  # eq. 8: the weighted sum of the minimisers
    assert np.allclose(u[act], expected_sum, rtol=0, atol=1e-8 * (1 + np.abs(expected_sum).max()))


def test_the_bias_once_holds_the_robot_still_and_adds_each_tasks_own_solution(mission):
    kin, stack = _random_step(mission, 20)
    controller = UFController(metric="minimum-torque", lam=1e3, bias="once")
    controller.hold_contacts(mission.contacts)
    controller.reset(mission.robot, mission.tasks, mission.dt)
    jacobian, drift = controller._contact.jacobian_and_drift(kin)
    act = mission.robot.actuated
    n_a = int(act.sum())
    # the KKT-derived map, column by column: qdd(tau) = B tau + c
    c = _kkt_dynamics(kin, jacobian, drift, np.zeros(n_a))[0]
    B = np.column_stack([_kkt_dynamics(kin, jacobian, drift, e)[0] - c for e in np.eye(n_a)])
    hold = np.linalg.pinv(B, rcond=1e-10) @ -c  # the least-norm torque of least |qdd|
    u0 = controller.torques(kin, stack, np.zeros(len(mission.tasks)))
    assert np.allclose(u0[act], hold, rtol=0, atol=1e-9 * (1 + np.abs(hold).max()))
    rows = np.cumsum([0] + [t.dim for t in mission.tasks])
    alpha = np.array([0.5, 1.0, 0.3, 0.8])
    expected = hold.copy()
    for i in range(len(mission.tasks)):
        a, b = stack.A[rows[i] : rows[i + 1]], stack.b[rows[i] : rows[i + 1]]
        expected += alpha[i] * _task_qp(kin, jacobian, drift, a, b, 1e3, "minimum-torque", bias=False)
    u = controller.torques(kin, stack, alpha)
    assert np.allclose(u[act], expected, rtol=0, atol=1e-7 * (1 + np.abs(expected).max()))


def test_at_rest_the_holding_torque_keeps_the_talos_still(mission):
    """At rest in half-sitting (no drift) the holding torque gives zero acceleration: gravity
    carried by the soles alone, through Pinocchio's own constrained dynamics."""
    from softprio_qp.simulators import ContactSimulator

    robot = mission.robot
    controller = UFController(metric="minimum-torque", lam=1e3, bias="once")
    controller.hold_contacts(mission.contacts)
    controller.reset(robot, mission.tasks, mission.dt)
    kin = Kinematics(robot)
    kin.update(mission.q0, np.zeros(robot.nv))
    stack = TaskStack(list(mission.tasks), robot.nv)
    for task in mission.tasks:
        task.reset(kin, mission.times)
    stack.update(kin, 0)
    u = controller.torques(kin, stack, np.zeros(len(mission.tasks)))
    sim = ContactSimulator(robot, mission.dt, mission.contacts)
    sim.reset(mission.q0, np.zeros(robot.nv))
    sim.step(u)
    assert np.abs(sim.last_acceleration).max() < 1e-8
    import pinocchio as pin

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, mission.q0)
    lifted = sum(  # each sole's force in the world frame, its vertical part
        (data.oMf[robot.frame_id(c.frame)].rotation @ sim.wrench[6 * k : 6 * k + 3])[2]
        for k, c in enumerate(mission.contacts)
    )
    weight = pin.computeTotalMass(robot.model) * np.linalg.norm(robot.model.gravity.linear)
    assert lifted == pytest.approx(weight, rel=1e-9)


@pytest.mark.parametrize("name", ["talos-table", "icub-stand"])
def test_the_holding_torque_is_the_pseudo_inverse_of_the_kkt_map_at_random_states(name):
    """``holding_torque``'s two small Cholesky solves against ``pinv(B) (-c)`` of the map the KKT
    system gives column by column (SVD: no use of the contacts' structure), 6.6e-13 / 3.2e-12
    relative measured over 30 states."""
    from softprio_qp.controllers.contact_dynamics import holding_torque

    mission = scenarios.make(name)
    contact = ContactQP(mission.robot, mission.contacts)
    n_a = int(mission.robot.actuated.sum())
    for seed in range(3):
        kin, _ = _random_step(mission, 30 + seed)
        jacobian, drift = contact.jacobian_and_drift(kin)
        c = _kkt_dynamics(kin, jacobian, drift, np.zeros(n_a))[0]
        B = np.column_stack([_kkt_dynamics(kin, jacobian, drift, e)[0] - c for e in np.eye(n_a)])
        expected = np.linalg.pinv(B, rcond=1e-10) @ -c
        hold = holding_torque(kin, jacobian, drift)
        assert np.allclose(hold, expected, rtol=0, atol=1e-9 * (1 + np.abs(expected).max()))
