"""``talos-table``: the Talos on both feet, its hand low and forward past a table's edge.

The mission's manual profiles in Pinocchio (the success test), the equation of motion closed by
the contact wrenches at every step of an episode, the MuJoCo replay on a real floor (its state
conversion against MuJoCo's own kinematics, the robot staying up, the soles' forces carrying its
weight), and a profile that drives the centre of mass out of the soles caught as a fall in
Pinocchio, while the robot does fall in MuJoCo.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import RolloutEngine, scenarios
from softprio_qp.browser import find_chromium
from softprio_qp.kinematics import Kinematics
from softprio_qp.problem import Problem
from softprio_qp.replay import replay
from softprio_qp.scenarios.balancing import TASK_NAMES
from softprio_qp.scenarios.talos_table import FEET, GOAL
from softprio_qp.simulators import ContactSimulator
from softprio_qp.simulators.mujoco_sim import MujocoSimulator
from softprio_qp.standing import FOOT_TOLERANCE, standing_report
from softprio_qp.tasks import CentreOfMassTask

G = 9.81


@pytest.fixture(scope="module")
def mission():
    return scenarios.make("talos-table")


def test_the_mission_is_registered_with_its_manual_profiles(mission):
    assert mission.robot.floating and [c.name for c in mission.contacts] == list(FEET)
    assert [t.name for t in mission.tasks] == list(TASK_NAMES)
    assert np.allclose(mission.goal_points[0], GOAL)
    for controller in ("uf-qp", "hqp"):
        assert mission.manual_for(controller) is not None


class _Logged(ContactSimulator):
    """The contact simulator keeping each step's state before it, torque, acceleration and wrench."""

    def step(self, u, kin=None, step=-1):  # type: ignore[no-untyped-def]
        before = (self.q.copy(), self.qd.copy())
        q, qd = super().step(u, kin, step)
        self.log.append((*before, self.last_torque.copy(), self.last_acceleration.copy(), self.wrench.copy()))
        return q, qd


def test_uf_qp_stands_through_the_mission_and_the_wrenches_close_the_equation_of_motion(mission):
    robot = mission.robot
    sim = _Logged(robot, mission.dt, mission.contacts)
    sim.log = []
    result = RolloutEngine(Problem.of(mission, "uf-qp"), simulator=sim).run("manual", detail=True)
    assert result.feasible, result.message
    assert mission.miss(result.end_effector) < 0.03  # the manual profile: 2.2 cm (learning takes it under 2)
    data = robot.model.createData()
    worst = 0.0
    for q, qd, tau, qdd, wrench in sim.log:  # M qdd + h = S^T tau + J_c^T f, rebuilt independently
        inertia = pin.crba(robot.model, data, q)
        inertia = np.triu(inertia) + np.triu(inertia, 1).T
        jacobians = _sole_jacobians(robot, data, q)
        residual = inertia @ qdd + pin.nonLinearEffects(robot.model, data, q, qd) - tau - jacobians.T @ wrench
        worst = max(worst, float(np.abs(residual).max()))
        assert not tau[:6].any()  # nothing acts on the base
    assert len(sim.log) == mission.n_steps and worst < 1e-9


@pytest.fixture(scope="module")
def hqp_replay(mission, tmp_path_factory):
    """hqp's manual profile replayed on MuJoCo's floor, with its HTML page."""
    page = tmp_path_factory.mktemp("talos") / "replay.html"
    return replay(mission, "hqp", "manual", sim="mujoco", html=page), page


def test_hqp_reaches_the_goal_on_its_feet_in_pinocchio_and_in_mujoco(mission, hqp_replay):
    report, _ = hqp_replay
    for run in (report.reference, report.replay):
        assert mission.reached(run.feasible, run.end_effector), run.message  # within 2 cm, no fall, no contact
    standing = report.standing
    assert standing is not None and standing.stayed_up
    assert max(standing.sole_slip_m.values()) < FOOT_TOLERANCE and standing.base_height_gap_m < 0.01
    assert report.path_rms_m < 0.005 and standing.com_path_rms_m < 0.005
    assert report.reached == (True, True) and max(report.miss_m) < 0.02


def test_the_mujoco_state_is_pinocchios_on_the_floor_and_the_soles_carry_the_weight(mission):
    import mujoco

    robot = mission.robot
    sim = MujocoSimulator(robot, mission.dt, contacts=mission.contacts)
    rng = np.random.default_rng(3)
    q = pin.integrate(robot.model, mission.q0, 0.1 * rng.standard_normal(robot.nv))
    qd = rng.standard_normal(robot.nv)
    sim.reset(q, qd)
    back_q, back_qd = sim._read()
    assert np.allclose(back_q, q, atol=1e-12) and np.allclose(back_qd, qd, atol=1e-12)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q, qd)
    pin.updateFramePlacements(robot.model, data)
    velocity = np.zeros(6)
    for k, foot in enumerate(FEET):  # MuJoCo's own kinematics of each sole box against Pinocchio's
        fid = robot.frame_id(foot)
        sole = mission.contacts[k].resolved(robot)
        _, _, (cx, cy) = sole.rectangle()
        centre = data.oMf[fid].act(np.array([cx, cy, 0.005]))
        geom = sim.model.geom(f"sole{k}").id
        assert np.allclose(sim.data.geom_xpos[geom], centre, atol=1e-9)
        mujoco.mj_objectVelocity(sim.model, sim.data, mujoco.mjtObj.mjOBJ_GEOM, geom, velocity, 0)
        twist = pin.getFrameVelocity(robot.model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        linear = twist.linear + np.cross(twist.angular, centre - data.oMf[fid].translation)
        assert np.allclose(velocity[:3], twist.angular, atol=1e-9) and np.allclose(velocity[3:], linear, atol=1e-9)
    # held at rest (each step's torque: the base rows of h = J^T f solved for the least-norm
    # wrenches, the joints' rows giving tau), the two soles carry the robot's weight
    sim.reset(mission.q0, np.zeros(robot.nv))
    for step in range(50):
        h = pin.nonLinearEffects(robot.model, data, sim.q, sim.qd)
        jac = _sole_jacobians(robot, data, sim.q)
        wrench = np.linalg.lstsq(jac[:, :6].T, h[:6], rcond=None)[0]
        sim.step(h - jac.T @ wrench, step=step)
    forces = np.array(sim.sole_forces)
    assert forces.shape == (51, 2, 6)
    weight = pin.computeTotalMass(robot.model) * G
    assert forces[-1, :, 2].sum() == pytest.approx(weight, rel=0.02)


def _sole_jacobians(robot, data, q):  # type: ignore[no-untyped-def]
    """Both soles' 6-D Jacobians in their own frames, stacked (12, nv)."""
    pin.computeJointJacobians(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    return np.vstack([pin.getFrameJacobian(robot.model, data, robot.frame_id(f), pin.LOCAL) for f in FEET])


def test_a_centre_of_mass_driven_out_of_the_soles_is_a_fall_and_the_robot_falls_in_mujoco(mission):
    scenario = scenarios.make("talos-table")
    scenario.obstacles, scenario.constraints = [], ()  # nothing but the contacts can end the episode
    kin = Kinematics(scenario.robot)
    kin.update(scenario.q0, np.zeros(scenario.robot.nv))
    out = kin.com_position() + [0.30, 0.0, 0.0]  # 30 cm forward: the soles' front edges are at 10 cm
    scenario.tasks[1] = CentreOfMassTask(out, kp=40.0, kd=2.0 * np.sqrt(40.0), duration=1.0)
    scenario.tasks[1].bind(scenario.robot)
    params = np.array([[-9.0] * 3, [6.0] * 3, [-9.0] * 3, [-9.0] * 3]).ravel()  # the CoM task alone
    problem = Problem.of(scenario, "uf-qp", stop_on_violation=False)
    fallen = RolloutEngine(problem).run(params, detail=True)
    assert fallen.reason == "fall" and fallen.fitness == -1.0
    assert any(foot in fallen.message for foot in FEET) and "centre of pressure" in fallen.message
    sim = MujocoSimulator(scenario.robot, scenario.dt, contacts=scenario.contacts)
    in_mujoco = RolloutEngine(problem, simulator=sim).run(params, detail=True)
    standing = standing_report(scenario.robot, scenario.contacts, fallen.q, in_mujoco.q)
    assert not standing.stayed_up and max(standing.sole_lift_m.values()) > 2 * FOOT_TOLERANCE  # tipped onto its toes


@pytest.mark.skipif(find_chromium() is None, reason="no Chromium installed (.ci/run installs Debian's chromium)")
def test_the_html_replay_shows_the_robot_on_the_floor_with_its_forces(hqp_replay, tmp_path):
    from PIL import Image

    from softprio_qp.browser import screenshot

    _, page = hqp_replay
    shot = np.asarray(Image.open(screenshot(page, tmp_path / "shot.png", wait_ms=6000)).convert("RGB"), dtype=int)
    r, g, b = shot[:, :, 0], shot[:, :, 1], shot[:, :, 2]
    floor = (np.abs(r - 216) < 25) & (np.abs(g - 216) < 25) & (np.abs(b - 209) < 25)
    arrows = (g > 120) & (r < 80) & (b < 110)  # the soles' forces, green
    polygon = (r > 200) & (g > 90) & (g < 170) & (b < 60)  # the support polygon, orange (and the grippers)
    assert floor.sum() > 50_000 and arrows.sum() > 100 and polygon.sum() > 50
    # the robot, see-through, stands on the floor: its dark links are drawn
    grey = (np.abs(r - b) < 20) & (np.abs(r - g) < 20) & (shot.max(axis=2) > 25) & (shot.max(axis=2) < 110)
    assert grey.sum() > 2000
