"""Floating-base robots and rigid contacts: the Talos on its feet.

The references are independent of the code under test: the contact wrench cone's closed form
against a linear program over the sole corners' forces (its definition), the contact wrenches
against the equation of motion rebuilt from Pinocchio's CRBA, RNEA and frame Jacobians, and a
free fall against ``g t^2 / 2``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import linprog

from softprio_qp import robots
from softprio_qp.contacts import CONDITIONS, PointContact, SoleContact, yaw_torque_margin
from softprio_qp.errors import ConfigurationError, Fall, UnknownNameError
from softprio_qp.simulators import ContactSimulator, PinocchioSimulator

G = 9.81
FEET = ("left_sole_link", "right_sole_link")


@pytest.fixture(scope="module")
def talos():
    robot = robots.load("talos")
    return robot, robots.talos_half_sitting(robot)


def _jacobians(robot, data, q, frames):
    pin.computeJointJacobians(robot.model, data, q)
    pin.framesForwardKinematics(robot.model, data, q)
    return np.vstack(
        [pin.getFrameJacobian(robot.model, data, robot.frame_id(f), pin.ReferenceFrame.LOCAL) for f in frames]
    )


def _standing_torque(robot, data, q, qd):
    """Torques that hold ``q`` on both soles at rest: the base rows of ``h = J^T f`` solved for the
    least-norm ``f``, the joints' rows giving ``tau`` (an independent inverse dynamics)."""
    h = pin.nonLinearEffects(robot.model, data, q, qd)
    jac = _jacobians(robot, data, q, FEET)
    wrench = np.linalg.lstsq(jac[:, :6].T, h[:6], rcond=None)[0]
    return h - jac.T @ wrench


def test_the_talos_loads_on_a_free_flyer(talos):
    robot, q0 = talos
    assert robot.floating and (robot.nq, robot.nv, robot.n_actuated) == (37, 36, 30)
    assert not robot.actuated[:6].any() and robot.actuated[6:].all()
    assert np.all(np.isinf(robot.lower[:6])) and np.all(np.isinf(robot.effort_limit[:6]))
    assert np.isclose(pin.computeTotalMass(robot.model), 90.27, atol=0.01)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    for foot in FEET:
        assert abs(data.oMf[robot.frame_id(foot)].translation[2]) < 1e-5  # half-sitting: soles on z = 0
    jaco = robots.load("jaco")
    assert not jaco.floating and jaco.actuated.all() and jaco.n_actuated == jaco.nv


def test_the_sole_size_is_read_from_the_collision_box(talos):
    robot, _ = talos
    sole = SoleContact("left_sole_link").resolved(robot)
    # talos_reduced_box.urdf: the foot's collision box is 0.21 x 0.13 m, centred under the sole frame
    assert (sole.half_length, sole.half_width) == pytest.approx((0.105, 0.065))
    assert sole.centre == pytest.approx((0.0, 0.0), abs=1e-9)


def _corner_forces_exist(wrench, half_length, half_width, centre, mu):
    """Whether forces at the sole's four corners, each in its friction pyramid (|f_x|, |f_y| <= mu f_z),
    add up to ``wrench`` about the frame's origin: the contact wrench cone's definition, as an LP."""
    corners = [(centre[0] + sx * half_length, centre[1] + sy * half_width) for sx in (-1, 1) for sy in (-1, 1)]
    equality = np.zeros((6, 12))
    for i, (px, py) in enumerate(corners):
        equality[:3, 3 * i : 3 * i + 3] = np.eye(3)
        equality[3:, 3 * i : 3 * i + 3] = [[0.0, 0.0, py], [0.0, 0.0, -px], [-py, px, 0.0]]  # p x f, p_z = 0
    rows = []
    for i in range(4):
        for k in (0, 1):
            for sign in (1.0, -1.0):
                row = np.zeros(12)
                row[3 * i + k], row[3 * i + 2] = sign, -mu
                rows.append(row)
        row = np.zeros(12)
        row[3 * i + 2] = -1.0
        rows.append(row)
    result = linprog(np.zeros(12), A_ub=np.array(rows), b_ub=np.zeros(len(rows)), A_eq=equality, b_eq=wrench,
                     bounds=[(None, None)] * 12, method="highs")  # fmt: skip
    return result.status == 0


@pytest.mark.parametrize("centre", [(0.0, 0.0), (0.02, -0.01)])
def test_the_closed_form_wrench_cone_is_the_corner_forces_lp(centre):
    sole = SoleContact(
        "sole", friction=0.7, min_normal=0.0, cop_margin=0.0, half_length=0.1, half_width=0.06, centre=centre
    )
    mu = 0.7 / np.sqrt(2.0)
    rng = np.random.default_rng(3)
    verdicts = []
    for _ in range(600):
        fz = rng.uniform(10.0, 500.0)
        force = np.array([rng.uniform(-0.5, 0.5) * fz, rng.uniform(-0.5, 0.5) * fz, fz])
        cop = np.array(centre) + rng.uniform(-1.2, 1.2, 2) * (0.1, 0.06)
        torque = np.array([cop[1] * fz, -cop[0] * fz, rng.uniform(-0.1, 0.1) * fz])
        wrench = np.concatenate([force, torque])
        margins = sole.margins(wrench)
        worst = min(margins["friction"], margins["centre of pressure"] * fz, margins["yaw torque"])
        if abs(worst) < 1e-6 * fz:
            continue  # on the boundary: either answer is right to rounding
        holds = worst > 0.0
        assert holds == _corner_forces_exist(wrench, 0.1, 0.06, centre, mu), wrench
        verdicts.append(holds)
    assert 100 < sum(verdicts) < len(verdicts) - 100  # both kinds, many of each


def test_the_yaw_bounds_are_symmetric_and_grow_with_the_normal_force():
    # no tangential force nor tilting torque: |tau_z| <= mu (X + Y) f_z
    assert yaw_torque_margin(0, 0, 100.0, 0, 0, 0.0, 0.1, 0.05, 0.5) == pytest.approx(0.5 * 0.15 * 100.0)
    assert yaw_torque_margin(0, 0, 100.0, 0, 0, 7.5, 0.1, 0.05, 0.5) == pytest.approx(0.0)
    assert yaw_torque_margin(0, 0, 100.0, 0, 0, -8.0, 0.1, 0.05, 0.5) < 0.0


def test_contacts_refuse_what_cannot_be(talos):
    robot, _ = talos
    with pytest.raises(UnknownNameError, match="left_sole_link"):
        SoleContact("left_foot").resolved(robot)  # the message lists the model's frames
    with pytest.raises(ConfigurationError, match="friction"):
        SoleContact("left_sole_link", friction=-0.1)
    with pytest.raises(ConfigurationError, match="no room"):
        SoleContact("s", cop_margin=0.07, half_length=0.1, half_width=0.06)
    with pytest.raises(ConfigurationError, match="collision shape"):
        SoleContact("universe").resolved(robot)  # the world frame carries no shape of the robot
    with pytest.raises(ConfigurationError, match="at least one contact"):
        ContactSimulator(robot, 0.01, [])


def test_the_talos_stands_still_on_its_soles_and_the_wrenches_close_the_equation_of_motion(talos):
    robot, q0 = talos
    sim = ContactSimulator(robot, 0.01, [SoleContact(f) for f in FEET])
    data = robot.model.createData()
    q, qd = sim.reset(q0, np.zeros(robot.nv))
    worst = 0.0
    for k in range(100):
        before_q, before_qd = q.copy(), qd.copy()
        q, qd = sim.step(_standing_torque(robot, data, q, qd), step=k)
        inertia = pin.crba(robot.model, data, before_q)
        inertia = np.triu(inertia) + np.triu(inertia, 1).T
        bias = pin.nonLinearEffects(robot.model, data, before_q, before_qd)
        jac = _jacobians(robot, data, before_q, FEET)
        residual = inertia @ sim.last_acceleration + bias - sim.last_torque - jac.T @ sim.wrench
        worst = max(worst, float(np.abs(residual).max()))
    assert worst < 1e-9  # M qdd + h = S^T tau + J_c^T f at every step
    assert not sim.last_torque[:6].any()  # no torque on the base
    assert np.linalg.norm(q[3:7]) == pytest.approx(1.0, abs=1e-12)
    pin.framesForwardKinematics(robot.model, data, q)
    for foot in FEET:
        assert abs(data.oMf[robot.frame_id(foot)].translation[2]) < 1e-5
    wrenches = np.array(sim.wrenches)
    assert wrenches.shape == (100, 12)
    weight = pin.computeTotalMass(robot.model) * G
    assert wrenches[-1, 2] + wrenches[-1, 8] == pytest.approx(weight, rel=1e-3)
    assert abs(q[2] - q0[2]) < 1e-5


def test_an_ankle_torque_that_tips_the_robot_is_a_fall_naming_the_contact(talos):
    robot, q0 = talos
    data = robot.model.createData()
    ankles = [robot.model.joints[robot.model.getJointId(f"leg_{s}_5_joint")].idx_v for s in ("left", "right")]
    for extra in (10.0, 40.0):  # pitching both ankles: the body pivots about them and the soles let go
        sim = ContactSimulator(robot, 0.01, [SoleContact(f) for f in FEET])
        q, qd = sim.reset(q0, np.zeros(robot.nv))
        with pytest.raises(Fall) as fall:
            for k in range(100):
                tau = _standing_torque(robot, data, q, qd)
                tau[ankles] += extra
                q, qd = sim.step(tau, step=k)
        assert fall.value.contact in FEET and fall.value.condition in CONDITIONS
        assert 0 < fall.value.step < 100 and fall.value.condition in str(fall.value)
        margins = sim.contacts[FEET.index(fall.value.contact)].margins(
            sim.wrench[6 * FEET.index(fall.value.contact) :][:6]
        )
        assert margins[fall.value.condition] < 0.0  # the wrench of the step it fell at breaks it


def test_a_free_base_falls_under_gravity_on_the_lie_group(talos):
    robot, q0 = talos
    spin = np.r_[0.0, 0.0, 0.0, 0.3, -0.2, 0.5, np.zeros(robot.nv - 6)]  # the base turning
    torque = np.r_[np.full(6, 1e3), np.zeros(robot.nv - 6)]  # on the base: does not act
    data = robot.model.createData()
    errors = []
    for substeps in (1, 10):
        sim = PinocchioSimulator(robot, 0.01, substeps=substeps)
        q, qd = sim.reset(q0, spin)
        pin.centerOfMass(robot.model, data, q, qd)
        start = data.vcom[0].copy()
        for k in range(20):
            q, qd = sim.step(torque, step=k)
        assert np.linalg.norm(q[3:7]) == pytest.approx(1.0, abs=1e-12)  # integrated on the group
        pin.centerOfMass(robot.model, data, q, qd)
        # nothing but gravity acts on the whole body: its centre of mass falls freely
        errors.append(np.abs(data.vcom[0] - start - [0.0, 0.0, -G * 0.2]).max())
    assert errors[0] < 1e-2 and errors[1] < errors[0] / 5  # the integrator's first order in the step


def test_torque_on_a_floating_base_does_not_act(talos):
    robot, q0 = talos
    data = robot.model.createData()
    runs = []
    for base in (0.0, 50.0):
        sim = ContactSimulator(robot, 0.01, [SoleContact(f) for f in FEET])
        q, qd = sim.reset(q0, np.zeros(robot.nv))
        for k in range(5):
            tau = _standing_torque(robot, data, q, qd)
            tau[:6] = base
            q, qd = sim.step(tau, step=k)
        runs.append((q, np.array(sim.wrenches)))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_point_contacts_hold_a_force_only():
    contact = PointContact("p", friction=0.6, min_normal=1.0)
    assert contact.size == 3
    margins = contact.margins(np.array([0.0, 0.0, 50.0]))
    assert margins["normal force"] == pytest.approx(49.0) and margins["friction"] == pytest.approx(
        0.6 / np.sqrt(2) * 50
    )
    assert contact.margins(np.array([40.0, 0.0, 50.0]))["friction"] < 0.0


def _path_rate(robot, q0, qd0, qdd, value):
    """d/dt of ``value(q, qd)`` along ``q(t) = q0 (+) (t qd0 + t^2/2 qdd)``, ``qd(t) = qd0 + t qdd``,
    at ``t = 0`` by central differences."""
    h = 1e-6

    def at(t):
        q = pin.integrate(robot.model, q0, t * qd0 + 0.5 * t * t * qdd)
        return value(q, qd0 + t * qdd)

    return (at(h) - at(-h)) / (2.0 * h)


def test_the_balance_tasks_rows_are_the_rates_of_their_values(talos):
    """``A qdd + drift`` of the centre of mass and of the angular momentum tasks is the rate of
    the CoM velocity and of the momentum along a path with that acceleration."""
    from softprio_qp.kinematics import Kinematics
    from softprio_qp.tasks import AngularMomentumTask, CentreOfMassTask

    robot, q0 = talos
    rng = np.random.default_rng(5)
    qd, qdd = 0.3 * rng.standard_normal(robot.nv), rng.standard_normal(robot.nv)
    kin = Kinematics(robot)
    kin.update(q0, qd)
    com, momentum = CentreOfMassTask(np.zeros(3)), AngularMomentumTask()
    for task in (com, momentum):
        task.bind(robot)
    data = robot.model.createData()

    def com_velocity(q, v):
        pin.centerOfMass(robot.model, data, q, v)
        return data.vcom[0].copy()

    def angular_momentum(q, v):
        return pin.computeCentroidalMomentum(robot.model, data, q, v).angular.copy()

    for task, value in ((com, com_velocity), (momentum, angular_momentum)):
        predicted = task.jacobian(kin) @ qdd + task.drift(kin)
        assert predicted == pytest.approx(_path_rate(robot, q0, qd, qdd, value), abs=1e-5)
    assert momentum.error(kin) == pytest.approx(np.zeros(3))  # a rate task: no position error
    # both have a symbolic form (tests/test_symbolic_floating.py holds its terms to Pinocchio's)
    assert com.symbolic_form() is None and momentum.symbolic_form() is None
