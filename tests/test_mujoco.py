"""MuJoCo as the third simulator: its own reading of the URDF, the loop, contacts, the replay."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import scenarios
from softprio_qp.cli import main
from softprio_qp.errors import ConfigurationError
from softprio_qp.replay import replay
from softprio_qp.run_config import Keep
from softprio_qp.simulators.mujoco_sim import MujocoSimulator


@pytest.mark.parametrize("name", ["jaco-wall", "kuka-table", "iiwa-ball"])
def test_mujoco_reads_the_urdf_as_pinocchio_does(name):
    """Mass matrix (with the drives' armature) and bias forces of MuJoCo's own URDF import against
    Pinocchio's, at random states: an independent reading of the same file."""
    scenario = scenarios.make(name)
    robot = scenario.robot
    sim = MujocoSimulator(robot, scenario.dt, obstacles=scenario.obstacles)
    data = robot.model.createData()
    rng = np.random.default_rng(4)
    for _ in range(3):
        angles, speeds = rng.uniform(-1.5, 1.5, robot.nv), rng.uniform(-1.0, 1.0, robot.nv)
        q = robot.configuration(angles)
        sim.reset(q, speeds)
        full = np.zeros((sim.model.nv, sim.model.nv))
        mujoco.mj_fullM(sim.model, sim.data, full)
        dofs = sim._dofs
        inertia = pin.crba(robot.model, data, q)
        inertia = np.triu(inertia) + np.triu(inertia, 1).T
        np.testing.assert_allclose(full[np.ix_(dofs, dofs)], inertia, atol=1e-8)
        bias = pin.nonLinearEffects(robot.model, data, q, speeds)
        np.testing.assert_allclose(sim.data.qfrc_bias[dofs], bias, atol=1e-7)


def test_one_substep_is_pinocchios_semi_implicit_euler():
    """At one step per control period MuJoCo's Euler (friction implicit) is the Pinocchio
    simulator's integrator: the closed loop follows the same path to rounding; at four it is off
    by the integration step alone (millimetres)."""
    exact = replay("kuka-table", "uf", "manual", sim="mujoco", substeps=1)
    assert exact.path_rms_m < 1e-6
    assert exact.replay.feasible == exact.reference.feasible
    finer = replay("kuka-table", "uf", "manual", sim="mujoco", substeps=4)
    assert 1e-5 < finer.path_rms_m < 5e-3


def test_mujoco_sees_the_collision_pybullet_and_pinocchio_see():
    theta = np.concatenate([np.full(5, 5.0), np.full(5, -5.0), np.full(5, 5.0)])  # link 4 off
    report = replay("jaco-wall", "uf", theta, sim="mujoco", substeps=2)
    assert report.reference_collides and report.replay.reason == "collision"
    assert report.mesh_distance_m["wall"] < 0.0  # a cover sphere inside the wall: a contact
    first_cover = report.reference.t[report.reference.failure_step]
    assert abs(report.mesh_contact_time_s - first_cover) < 0.2
    assert report.to_dict()["mujoco"]["reason"] == "collision"


def test_a_moving_sphere_is_a_mocap_body_on_its_path():
    scenario = scenarios.make("iiwa-ball")
    ball = next(o for o in scenario.obstacles if type(o).__name__ == "MovingSphere")
    sim = MujocoSimulator(scenario.robot, scenario.dt, obstacles=scenario.obstacles)
    sim.reset(scenario.q0, np.zeros(scenario.robot.nv))
    for _ in range(50):
        sim.step(np.zeros(scenario.robot.nv))
    mocap = sim._moving[0][1]
    np.testing.assert_allclose(sim.data.mocap_pos[mocap], ball.centre_at(np.array([50 * scenario.dt]))[0])


def test_the_replay_command_runs_mujoco_and_refuses_what_it_cannot_do(tmp_path, capsys):
    from softprio_qp import learn

    folder = tmp_path / "run"
    learn("ur5-via", generations=1, seed=0, keep=Keep(out=folder))
    assert main(["replay", str(folder), "--sim", "mujoco"]) == 0
    assert "Pinocchio vs mujoco" in capsys.readouterr().out
    record = json.loads((folder / "replay-mujoco.json").read_text())
    assert record["path_rms_m"] < 5e-3 and "mujoco" in record
    assert main(["replay", str(folder), "--sim", "gazebo"]) == 2
    assert "pybullet, mujoco" in capsys.readouterr().err
    with pytest.raises(ConfigurationError, match="--render draws pybullet"):
        replay("ur5-via", "uf", "manual", sim="mujoco", render=tmp_path / "x.gif")
