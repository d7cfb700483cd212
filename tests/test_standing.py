"""``uf-qp`` standing on contacts: the Talos balancing on both soles while a hand reaches.

The contact QP is checked against an independent derivation (the KKT system of its equality-
constrained form, where no inequality is active), its wrenches against the simulator's own
constrained dynamics, and a whole episode through the rollout engine.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import RolloutEngine, robots
from softprio_qp.contacts import SoleContact
from softprio_qp.controllers.uf import UFController
from softprio_qp.controllers.uf_qp import UFQPController
from softprio_qp.errors import ConfigurationError
from softprio_qp.fitness import ReachingFitness
from softprio_qp.kinematics import Kinematics
from softprio_qp.problem import Problem
from softprio_qp.scenarios import Scenario
from softprio_qp.stack import TaskStack
from softprio_qp.tasks import CentreOfMassTask, FramePositionTask, JointTask

HAND = "gripper_right_base_link"
FEET = ("left_sole_link", "right_sole_link")
REACH = np.array([0.15, 0.0, -0.15])  # [m] forward and down from the hand's start


@pytest.fixture(scope="module")
def talos():
    robot = robots.load("talos")
    return robot, robots.talos_half_sitting(robot)


def _standing(robot, q0, horizon=1.5, manual=(1.0, 2.0, -3.0)):
    """The Talos on both soles: the centre of mass held where it starts, the right hand 15 cm
    forward and 15 cm down, a weak posture; constant priorities ``manual`` (logits)."""
    kin = Kinematics(robot)
    kin.update(q0, np.zeros(robot.nv))
    hand = kin.frame_position(robot.frame_id(HAND)) + REACH
    joints = robot.joint_names[6:]  # the actuated joints
    tasks = [
        CentreOfMassTask(kin.com_position().copy(), kp=40.0),
        FramePositionTask(HAND, hand, kp=20.0, duration=1.0, name="right hand"),
        JointTask(joints, q0[7:], kp=10.0, name="posture"),
    ]
    steps = int(round(horizon / 0.01))
    return Scenario(
        name="talos-stand", robot=robot, tasks=tasks, q0=q0, fitness=ReachingFitness(hand, steps * 1.0, steps * 1e6),
        end_effector=HAND, horizon=horizon, dt=0.01, constraints=("joint-limit", "torque-limit"), n_basis=2,
        contacts=[SoleContact(f) for f in FEET], manual_params=np.repeat(manual, 2),
        controller_options={"uf-qp": {"metric": "minimum-torque", "lam": 1e4, "qp_solver": "daqp"}},
    )  # fmt: skip


def _standing_step(controller, scenario, q0):
    """``controller`` on ``scenario``'s contacts, reset, and the kinematics and task rows of its
    control step 10 at rest in ``q0``."""
    robot = scenario.robot
    controller.hold_contacts(scenario.contacts)
    controller.reset(robot, scenario.tasks, scenario.dt)
    kin = Kinematics(robot)
    kin.update(q0, np.zeros(robot.nv))
    tasks = list(scenario.tasks)
    for task in tasks:
        task.reset(kin, scenario.times)
    stack = TaskStack(tasks, robot.nv)
    stack.update(kin, 10)
    return kin, stack


def test_uf_qp_keeps_the_talos_on_its_feet_while_its_hand_reaches(talos):
    robot, q0 = talos
    scenario = _standing(robot, q0)
    engine = RolloutEngine(Problem.of(scenario, "uf-qp"))
    result = engine.run("manual", detail=True)
    assert result.feasible and result.reason is None, result.message
    start, end = np.linalg.norm(REACH), scenario.miss(result.end_effector)
    assert end < 0.5 * start  # the hand went most of the way
    assert not np.asarray(result.u)[:, :6].any()  # no torque on the base, ever
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(result.q)[-1])
    for foot in FEET:
        assert abs(data.oMf[robot.frame_id(foot)].translation[2]) < 1e-4  # the soles stayed on the floor
    wrenches = np.array(engine.simulator.wrenches)
    assert wrenches.shape == (scenario.n_steps, 12) and wrenches[:, [2, 8]].min() > 10.0


@pytest.mark.parametrize(
    ("alpha", "binds"), [((0.9, 0.5, 0.05), False), ((0.0, 1.0, 0.0), True)], ids=["balanced", "hand-only"]
)
def test_the_contact_qp_is_its_kkt_solution_and_the_simulator_agrees(talos, alpha, binds):
    robot, q0 = talos
    scenario = _standing(robot, q0)
    controller = UFQPController(metric="minimum-torque", lam=1e4)
    kin, stack = _standing_step(controller, scenario, q0)
    alpha = np.array(alpha)
    u = controller.torques(kin, stack, alpha)
    contact = controller._contact_qp
    H, g, C, low, up, lbx, ubx = contact.problem(
        kin, controller._task_objective(stack, alpha), "minimum-torque", controller._torque_weights(alpha),
        controller._bounds(kin),
    )  # fmt: skip
    x = contact.solution
    # the KKT conditions, on the rows the solution holds at a bound (independently of the solver)
    rows = np.vstack([C, np.eye(len(g))])
    lower, upper = np.r_[low, lbx], np.r_[up, ubx]
    value = rows @ x
    at_low, at_up = np.abs(value - lower) < 1e-6, np.abs(value - upper) < 1e-6
    active = at_low | at_up
    # the hand alone pulls the joints to their acceleration bounds: the active set is tested too
    assert (active.sum() > np.count_nonzero(low == up)) == binds
    kkt = np.block([[H, rows[active].T], [rows[active], np.zeros((active.sum(), active.sum()))]])
    solution = np.linalg.solve(kkt, np.r_[-g, np.where(at_up, upper, lower)[active]])
    assert np.allclose(solution[: len(g)], x, rtol=1e-6, atol=1e-6)
    multipliers = solution[len(g) :]
    only_up, only_low = (at_up & ~at_low)[active], (at_low & ~at_up)[active]
    # H x + g + C_a^T nu = 0: nu >= 0 on a row at its upper bound, <= 0 at its lower one
    assert np.all(multipliers[only_up] >= -1e-6) and np.all(multipliers[only_low] <= 1e-6)
    # Pinocchio's constrained dynamics under these torques: the QP's accelerations and wrenches
    qdd, wrench = _constrained_acceleration(robot, scenario, q0, u)
    assert np.allclose(qdd, x[: robot.nv], atol=1e-8) and np.allclose(wrench, x[robot.nv :], atol=1e-6)


def _constrained_acceleration(robot, scenario, q0, u):
    """``qdd`` and the wrenches of Pinocchio's constrained dynamics under ``u`` at rest."""
    from softprio_qp.simulators import ContactSimulator

    sim = ContactSimulator(robot, scenario.dt, scenario.contacts)
    sim.reset(q0, np.zeros(robot.nv))
    sim.step(u)
    return sim.last_acceleration, sim.wrench


def test_a_controller_that_cannot_stand_says_so(talos):
    from softprio_qp.controllers.base import Controller

    class Plain(Controller):  # a user's controller that says nothing about contacts
        name = "plain"

        def torques(self, kin, terms, alpha):  # type: ignore[no-untyped-def]
            return np.zeros(kin.robot.nv)

    robot, q0 = talos
    with pytest.raises(ConfigurationError, match="'plain' cannot stand on contacts yet.*uf-qp"):
        RolloutEngine(Problem.of(_standing(robot, q0), Plain()))


def test_contacts_take_the_compiled_backend_where_the_controller_compiles_on_them(talos):
    from softprio_qp.compiled.control import supports
    from softprio_qp.evaluation import resolve_backend

    robot, q0 = talos
    assert supports(Problem.of(_standing(robot, q0), "uf-qp")) is None
    assert supports(Problem.of(_standing(robot, q0), "uf")) is None  # the closed form compiles on contacts

    class NumericOnly(UFController):  # a controller that stands on contacts numerically only
        compiles_on_contacts = False

    numeric_only = Problem.of(_standing(robot, q0), NumericOnly())
    assert "no compiled form on contacts" in supports(numeric_only)
    assert resolve_backend("auto", numeric_only)[0] == "numpy"


def test_hqp_on_contacts_meets_each_level_as_a_general_solver_does(talos):
    """Each level of the cascade on contacts against the same level in the full space of
    ``(qdd, f)``, solved by Clarabel (an interior point method) at tight tolerances with every
    contact row, the same regularisation and the higher levels' accelerations held as equality
    constraints; then a whole episode: the hand on its goal, the soles down."""
    import qpsolvers
    from scipy import sparse

    from softprio_qp.controllers.contact_qp import LEVEL_WRENCH_REGULARIZATION
    from softprio_qp.controllers.hqp import HQPController, level_terms

    robot, q0 = talos
    scenario = _standing(robot, q0)
    controller = HQPController(orders="centre of mass>right hand>posture")
    kin, stack = _standing_step(controller, scenario, q0)
    controller.torques(kin, stack, np.zeros(1))
    cascade = controller._cascade_on_contacts
    points = cascade.last_levels
    nv, n = robot.nv, robot.nv + cascade.contact.n_wrench
    zero = (np.zeros((nv, nv)), np.zeros(nv))
    _, _, C, low, up, lbx, ubx = cascade.contact.problem(
        kin, zero, "minimum-torque", (0.0, 0.0), controller._bounds(kin)
    )
    equal = low == up
    rows, lower, upper = np.vstack([C[~equal], np.eye(n)]), np.r_[low[~equal], lbx], np.r_[up[~equal], ubx]
    has_low, has_up = np.isfinite(lower), np.isfinite(upper)
    G, h = sparse.csc_matrix(np.vstack([rows[has_up], -rows[has_low]])), np.r_[upper[has_up], -lower[has_low]]
    weights = np.r_[np.full(nv, controller.regularization), np.full(n - nv, LEVEL_WRENCH_REGULARIZATION)]
    above, x = C[equal], points[0]
    for level, index in enumerate(([0], [1], [2]), start=1):
        A, b = level_terms(stack, index)
        task = np.hstack([A, np.zeros((A.shape[0], n - nv))])
        _, sv, vt = np.linalg.svd(above)
        span = vt[: int(np.sum(sv > 1e-9 * sv[0]))]  # the rows held, without their redundancy
        P = 2.0 * (task.T @ task + np.diag(weights))
        g = -2.0 * (task.T @ b + weights * x)
        reference = qpsolvers.solve_qp(
            sparse.csc_matrix(P), g, G, h, sparse.csc_matrix(span), span @ x,
            solver="clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12,
        )  # fmt: skip
        assert reference is not None
        mine, theirs = np.linalg.norm(task @ points[level] - b), np.linalg.norm(task @ reference - b)
        assert -1e-4 * (1.0 + theirs) <= mine - theirs <= 1e-6 * (1.0 + theirs), (level, mine, theirs)
        assert np.allclose(above @ points[level], above @ x, atol=1e-8)  # the levels above are held
        x, above = points[level], np.vstack([above, task])
    scenario.manual_params = {"hqp": np.zeros(2)}
    scenario.controller_options["hqp"] = {"orders": "centre of mass>right hand>posture"}
    result = RolloutEngine(Problem.of(scenario, "hqp")).run("manual")
    assert result.feasible and scenario.miss(result.end_effector) < 0.005  # strict: the hand gets there
    assert not np.asarray(result.u)[:, :6].any()


def test_hqp_on_contacts_holds_the_soles_through_a_long_reach(talos):
    """A reach that bends the whole body (30 cm forward, 28 cm down, the centre of mass 10 cm
    lower): every level's rows hold the contacts' conditions, so the robot never falls (the
    levels once counted an absent bound as a finite one and let the soles' pressure out)."""
    robot, q0 = talos
    scenario = _standing(robot, q0, horizon=1.0)
    kin = Kinematics(robot)
    kin.update(q0, np.zeros(robot.nv))
    scenario.tasks[0].target = kin.com_position() - [0.0, 0.0, 0.10]
    scenario.tasks[1].target = np.array([0.40, -0.30, 0.50])
    scenario.manual_params = {"hqp": np.zeros(2)}
    scenario.controller_options["hqp"] = {"orders": "centre of mass>right hand>posture"}
    engine = RolloutEngine(Problem.of(scenario, "hqp", stop_on_violation=False))
    result = engine.run("manual")
    assert result.steps == scenario.n_steps and result.reason != "fall", result.message
    cone = engine.controller._cascade_on_contacts.contact
    wrenches = np.array(engine.simulator.wrenches)
    for k, contact in enumerate(cone.contacts):
        C, d = contact.rows()
        assert np.all(wrenches[:, 6 * k : 6 * k + 6] @ C.T <= d + 1e-9)


@pytest.mark.parametrize("name", ["uf-qp", "hqp"])
def test_check_controller_takes_a_robot_on_contacts(talos, name):
    """The controller contract on the floating Talos standing, at states around its standing
    posture: finite, deterministic torques within the limits, the symbolic step's torques, and
    for ``uf-qp`` the optimum of the QP it states over accelerations and wrenches (Clarabel's)."""
    from softprio_qp.controllers import make as make_controller
    from softprio_qp.testing import check_controller

    robot, q0 = talos
    scenario = _standing(robot, q0)
    options = {
        "uf-qp": {"metric": "minimum-torque", "lam": 1e4},
        "hqp": {"orders": "centre of mass>right hand>posture"},
    }
    report = check_controller(make_controller(name, **options[name]), scenario, states=3, around_start=0.1)
    checks = set(report.checked)
    assert report.ok and {"finite", "deterministic", "no base torque", "torque-limit"} <= checks, report.problems
    assert "symbolic torques" in checks
    assert ("optimality" in checks) == (name == "uf-qp")


def test_a_state_around_the_start_keeps_the_base_and_the_joint_limits(talos):
    """``state_around``: the floating base where it stands, every joint within its limits and
    within a few spreads of its start, and a spread that is not a number refused by name."""
    from softprio_qp.errors import ConfigurationError
    from softprio_qp.testing import state_around

    robot, q0 = talos
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd = state_around(robot, q0, rng, 0.3, speed=0.1)
        np.testing.assert_array_equal(q[:7], q0[:7])  # position and quaternion untouched
        angles = robot.joint_angles(q)[6:]
        assert np.all(angles >= robot.lower[6:] - 1e-12) and np.all(angles <= robot.upper[6:] + 1e-12)
        assert np.max(np.abs(angles - robot.joint_angles(q0)[6:])) < 6 * 0.3 and qd.shape == (robot.nv,)
    with pytest.raises(ConfigurationError, match="around_start"):
        state_around(robot, q0, rng, -1.0)
