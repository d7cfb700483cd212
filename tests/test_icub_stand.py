"""``icub-stand``: the iCub on its own feet, its right hand down and forward, balancing.

The start (both soles on the floor, their size from the feet's upright meshes), the manual
profiles' success in Pinocchio and on MuJoCo's floor for ``uf-qp`` and ``hqp``, and the iCub's
URDF made acceptable to MuJoCo (its point-mass bodies).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import scenarios
from softprio_qp.replay import replay
from softprio_qp.scenarios.balancing import TASK_NAMES
from softprio_qp.scenarios.icub_stand import FEET
from softprio_qp.simulators.mujoco_sim import POINT_MASS_GYRATION, solid_inertials


@pytest.fixture(scope="module")
def mission():
    return scenarios.make("icub-stand")


def test_the_icub_starts_on_both_soles_with_its_legs_free(mission):
    robot = mission.robot
    assert robot.floating and robot.n_actuated == 29 and "l_knee" in robot.joint_names
    assert "neck_pitch" not in robot.joint_names  # locked: the head is carried
    from softprio_qp.robots import ICUB_ARMATURE, ICUB_LEG_ARMATURE, load

    fixed = load("icub").joint_names  # ICUB_ARMATURE's order: the drives keep their inertia
    armature = dict(zip(robot.joint_names, robot.model.armature))
    assert all(armature[n] == a for n, a in zip(fixed, ICUB_ARMATURE) if n in armature)
    assert armature["l_knee"] == ICUB_LEG_ARMATURE
    assert [t.name for t in mission.tasks] == list(TASK_NAMES)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, mission.q0)
    assert max(abs(data.oMf[robot.frame_id(f)].translation[2]) for f in FEET) < 1e-6  # the URDF: 0.4 um apart
    sole = mission.contacts[0].resolved(robot)  # read from the foot's mesh, now upright
    assert 0.07 < sole.half_length < 0.09 and 0.025 < sole.half_width < 0.035


@pytest.mark.parametrize("controller", ["uf-qp", "hqp"])
def test_the_manual_profiles_reach_on_their_feet_in_pinocchio_and_in_mujoco(mission, controller):
    report = replay(mission, controller, "manual", sim="mujoco")
    assert report.reached == (True, True), (report.reference.message, report.miss_m)
    standing = report.standing
    assert standing is not None and standing.stayed_up
    assert max(standing.sole_slip_m.values()) < 0.005 and standing.base_height_gap_m < 0.01


def test_a_point_mass_gets_a_small_solid_inertia_for_mujoco_only():
    text = (
        '<robot><link name="ankle"><inertial><mass value="0.25"/><origin xyz="0 0 0"/>'
        '<inertia ixx="0" ixy="0" ixz="1e-20" iyy="0" iyz="0" izz="0"/></inertial></link>'
        '<link name="arm"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" '
        'izz="0.03"/></inertial></link></robot>'
    )
    solid = solid_inertials(text)
    values = [float(v) for v in __import__("re").findall(r'i(?:xx|yy|zz)="([^"]+)"', solid)]
    least = 0.25 * POINT_MASS_GYRATION**2
    assert np.allclose(values[:3], least, rtol=1e-9) and values[3:] == [0.01, 0.02, 0.03]
