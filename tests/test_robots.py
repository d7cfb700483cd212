import pickle
import re

import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import ConfigurationError, UnknownNameError, robots
from softprio_qp.errors import ShapeError
from softprio_qp.robots import example_robot_data_dir, example_robot_urdf, from_urdf


def test_jaco_model_and_limits(jaco):
    assert (jaco.nq, jaco.nv) == (9, 6)  # joints 1, 4, 6 are continuous (cos, sin)
    np.testing.assert_allclose(jaco.effort_limit, [40, 80, 40, 20, 20, 20])
    np.testing.assert_allclose(jaco.velocity_limit[:3], 0.628318530718)
    np.testing.assert_allclose(jaco.velocity_limit[3:], 0.837758040957)
    np.testing.assert_allclose(jaco.lower[[1, 2, 4]], [0.820304748437, 0.331612557879, 0.523598775598])
    np.testing.assert_allclose(jaco.upper[[1, 2, 4]], [5.46288055874, 5.9515727493, 5.75958653158])
    assert np.all(np.isinf(jaco.lower[[0, 3, 5]]))
    assert "j2s6s200_end_effector" in jaco.frame_names


def test_joint_angle_round_trip(jaco, rng):
    angles = rng.uniform(-3.0, 3.0, 6)
    angles[[1, 2, 4]] = [2.9, 1.3, 1.4]
    np.testing.assert_allclose(jaco.joint_angles(jaco.configuration(angles)), angles, atol=1e-12)
    with pytest.raises(ShapeError, match="6 entries"):
        jaco.configuration([0.0, 1.0])


def test_unknown_frame_lists_the_frames(jaco):
    with pytest.raises(UnknownNameError) as info:
        jaco.frame_id("j2s6s200_end_efector")
    message = str(info.value)
    assert "j2s6s200_end_effector" in message and "Did you mean" in message and "j2s6s200_link_4" in message


def test_unknown_robot_lists_the_robots():
    with pytest.raises(UnknownNameError, match="Valid robots: .*jaco"):
        robots.load("jacoo")


def _link_vertices(robot, joint_id):
    """Collision mesh vertices of the geometry attached to ``joint_id``, in the joint frame."""
    points = []
    for obj in robot.geometry_model.geometryObjects:
        if obj.parentJoint == joint_id:
            if hasattr(obj.geometry, "vertices"):
                vertices = np.asarray(obj.geometry.vertices()) * np.asarray(obj.meshScale)
            elif type(obj.geometry).__name__ == "Box":  # its corners
                half = np.asarray(obj.geometry.halfSide)
                vertices = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
            elif type(obj.geometry).__name__ == "Cylinder":  # dense rim points
                r, h = obj.geometry.radius, obj.geometry.halfLength
                a = np.linspace(0, 2 * np.pi, 721)
                ring = np.column_stack([r * np.cos(a), r * np.sin(a)])
                vertices = np.vstack([np.column_stack([ring, np.full(721, s)]) for s in (-h, h)])
            else:  # a sphere: points on its surface
                d = np.random.default_rng(0).normal(size=(2000, 3))
                vertices = obj.geometry.radius * d / np.linalg.norm(d, axis=1, keepdims=True)
            points.append(vertices @ obj.placement.rotation.T + obj.placement.translation)
    return np.vstack(points)


@pytest.mark.parametrize("name", ["jaco", "ur5", "iiwa", "kuka_lwr"])
def test_cover_contains_every_mesh_vertex(name):
    robot = robots.load(name)
    cover = robot.cover
    assert len(cover.capsules) == robot.nv
    for index, capsule in enumerate(cover.capsules):
        vertices = _link_vertices(robot, capsule.joint_id)
        assert len(vertices) >= 8
        # inside the capsule: distance to the segment <= radius
        assert np.max(capsule.distance_to_points(vertices)) <= 0.0
        # inside the union of the link's spheres
        mine = cover.sphere_link == index
        centres, radii = cover.sphere_center[mine], cover.sphere_radius[mine]
        gaps = np.linalg.norm(vertices[:, None, :] - centres[None], axis=2) - radii[None]
        assert np.max(gaps.min(axis=1)) <= 1e-12  # a URDF sphere is its own ball, to rounding
        # and not absurdly large: the radius is below the diagonal of the vertices' bounding box
        assert capsule.radius <= np.linalg.norm(np.ptp(vertices, axis=0))


def test_spheres_contain_the_capsule(jaco, rng):
    jaco = robots.with_capsule_cover(jaco)
    for index, capsule in enumerate(jaco.cover.capsules):
        mine = jaco.cover.sphere_link == index
        centres, radii = jaco.cover.sphere_center[mine], jaco.cover.sphere_radius[mine]
        # random points inside the capsule
        s = rng.uniform(0.0, 1.0, 500)
        direction = rng.normal(size=(500, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        radius = capsule.radius * rng.uniform(0.0, 1.0, 500) ** (1 / 3)
        points = capsule.a + s[:, None] * (capsule.b - capsule.a) + radius[:, None] * direction
        gaps = np.linalg.norm(points[:, None, :] - centres[None], axis=2) - radii[None]
        assert np.max(gaps.min(axis=1)) <= 1e-12


def test_from_urdf_loads_any_urdf_and_locks_joints():
    urdf = example_robot_urdf("panda_description/urdf/panda.urdf")
    panda = from_urdf(
        urdf,
        package_dirs=[robots.example_robot_data_dir()],
        locked_joints=["panda_finger_joint1", "panda_finger_joint2"],
    )
    assert panda.nv == 7 and panda.name == "panda"
    with pytest.raises(UnknownNameError, match="panda_joint1"):
        from_urdf(urdf, package_dirs=[robots.example_robot_data_dir()], locked_joints=["no_such_joint"])
    with pytest.raises(FileNotFoundError):
        from_urdf("/nonexistent/robot.urdf")


def test_robot_pickles_as_its_recipe(jaco):
    data = pickle.dumps(jaco)
    assert len(data) < 10_000  # meshes are not shipped
    assert pickle.loads(data) is jaco  # same process: the cached robot


def test_urdf_limits_match_pinocchio(jaco):
    model = pin.buildModelFromUrdf(jaco.urdf)
    assert np.allclose(model.effortLimit, jaco.effort_limit)


def test_kuka_lwr_follows_the_specification():
    lwr = robots.load("kuka_lwr")
    assert lwr.nv == 7
    np.testing.assert_allclose(lwr.effort_limit, [176, 176, 100, 100, 100, 38, 38])
    np.testing.assert_allclose(np.rad2deg(lwr.velocity_limit), [110, 110, 128, 128, 204, 184, 184], atol=1e-3)
    np.testing.assert_allclose(np.rad2deg(lwr.upper), [170, 120, 170, 120, 170, 120, 170], atol=1e-3)
    assert sum(inertia.mass for inertia in lwr.model.inertias) == pytest.approx(16.0)
    # straight up: the flange is 0.3105 + 0.4 + 0.39 + 0.078 m above the base
    data = lwr.model.createData()
    pin.framesForwardKinematics(lwr.model, data, np.zeros(7))
    np.testing.assert_allclose(data.oMf[lwr.frame_id("lwr_flange")].translation, [0, 0, 1.1785], atol=1e-12)


def test_a_urdf_pinocchio_cannot_read_is_a_clear_error(tmp_path):
    from softprio_qp import ConfigurationError

    broken = tmp_path / "broken.urdf"
    broken.write_text(
        '<robot name="x"><link name="a"/><joint name="j" type="revolute"><parent link="a"/></joint></robot>'
    )
    with pytest.raises(ConfigurationError, match="cannot read the URDF .*broken.urdf"):
        robots.from_urdf(str(broken))


def test_armature_is_the_drives_inertia_on_the_diagonal_of_m():
    from softprio_qp.robots import JACO_ARMATURE, example_robot_data_dir

    jaco = robots.load("jaco")
    np.testing.assert_allclose(jaco.model.armature, JACO_ARMATURE)
    urdf = example_robot_urdf("kinova_description/robots/kinova.urdf")
    bare = from_urdf(urdf, package_dirs=[example_robot_data_dir()])
    assert not np.any(bare.model.armature)
    q = jaco.configuration(np.linspace(0.5, 2.5, 6))
    m_bare = pin.crba(bare.model, bare.model.createData(), q)
    m_jaco = pin.crba(jaco.model, jaco.model.createData(), q)
    np.testing.assert_allclose(np.triu(m_jaco - m_bare), np.diag(JACO_ARMATURE), atol=1e-12)
    again = pickle.loads(pickle.dumps(from_urdf(urdf, package_dirs=[example_robot_data_dir()], armature=0.2)))
    np.testing.assert_allclose(again.model.armature, 0.2)  # workers rebuild it with the armature
    with pytest.raises(ConfigurationError, match="nv = 6 of them"):
        from_urdf(urdf, package_dirs=[example_robot_data_dir()], armature=[0.1, 0.2])
    with pytest.raises(ConfigurationError, match="non-negative"):
        from_urdf(urdf, package_dirs=[example_robot_data_dir()], armature=-1.0)


# the iCub's bones: (mesh of the link, the joint it moves with, the next joint down the chain)
ICUB_BONES = [
    ("r_upper_arm", "r_shoulder_yaw", "r_elbow"), ("l_upper_arm", "l_shoulder_yaw", "l_elbow"),
    ("r_upper_leg", "r_hip_yaw", "r_knee"), ("l_upper_leg", "l_hip_yaw", "l_knee"),
    ("r_lower_leg", "r_knee", "r_ankle_pitch"), ("l_lower_leg", "l_knee", "l_ankle_pitch"),
]  # fmt: skip


def _farthest_from_bones(model, geometry_model):
    """Per bone, the largest distance of its collision mesh's points from the segment between
    its two joints at the neutral posture [m]."""
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    out = {}
    for mesh, joint, child in ICUB_BONES:
        obj = next(o for o in geometry_model.geometryObjects if o.name.startswith(mesh))
        placed = data.oMi[obj.parentJoint] * obj.placement
        points = np.asarray(obj.geometry.vertices()) @ placed.rotation.T + placed.translation
        a, b = data.oMi[model.getJointId(joint)].translation, data.oMi[model.getJointId(child)].translation
        t = np.clip((points - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        out[mesh] = float(np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1).max())
    return out


def test_the_icubs_y_up_meshes_sit_on_their_links():
    """The iCub's COLLADA meshes declare Y_UP; turned upright (robots.collada) each lies along
    its bone, within the link's radius; as assimp reads them (raw) some are 15-30 cm off."""
    from softprio_qp.robots.collada import up_axis

    urdf = str(example_robot_urdf("icub_description/robots/icub.urdf"))
    robot = from_urdf(urdf, package_dirs=[example_robot_data_dir()])
    meshes = [o.meshPath for o in robot.geometry_model.geometryObjects]
    assert meshes and all(up_axis(m) == "Y_UP" for m in meshes)
    upright = _farthest_from_bones(robot.model, robot.geometry_model)
    assert max(upright.values()) < 0.08, upright
    raw = pin.buildGeomFromUrdf(robot.model, urdf, pin.COLLISION, package_dirs=[str(example_robot_data_dir())])
    assert max(_farthest_from_bones(robot.model, raw).values()) > 0.15
    # the shipped arms' meshes are Z_UP: nothing turned
    for name in ("jaco", "panda", "ur5"):
        assert all(up_axis(o.meshPath) == "Z_UP" for o in robots.load(name).geometry_model.geometryObjects)


def test_a_y_up_mesh_in_a_urdf_copy_gets_the_same_turn(tmp_path):
    from softprio_qp.robots.collada import upright, upright_urdf

    mesh = tmp_path / "m.dae"
    mesh.write_text('<?xml version="1.0"?><COLLADA version="1.4.1"><asset><up_axis>Y_UP</up_axis></asset></COLLADA>')
    text = (
        f'<robot><link name="a"><visual><origin xyz="0.1 0 0" rpy="0.3 0 0"/><geometry><mesh filename="{mesh}"/>'
        f'</geometry></visual><collision><geometry><mesh filename="{mesh}"/></geometry></collision></link></robot>'
    )
    turned = upright_urdf(text)
    rpys = [np.array(r.split(), dtype=float) for r in re.findall(r'rpy="([^"]+)"', turned)]
    assert len(rpys) == 2 and 'xyz="0.1 0.0 0.0"' in turned
    expected = pin.rpy.rpyToMatrix(0.3, 0.0, 0.0) @ upright(str(mesh))
    assert np.allclose(pin.rpy.rpyToMatrix(*rpys[0]), expected, atol=1e-12)
    assert np.allclose(pin.rpy.rpyToMatrix(*rpys[1]), upright(str(mesh)), atol=1e-12)
    flat = tmp_path / "z.dae"  # a Z_UP mesh keeps its origin as written
    flat.write_text(mesh.read_text().replace("Y_UP", "Z_UP"))
    assert upright_urdf(text.replace(str(mesh), str(flat))) == text.replace(str(mesh), str(flat))
    with pytest.raises(ConfigurationError, match="three finite numbers"):
        upright_urdf(text.replace('rpy="0.3 0 0"', 'rpy="0.3 nan"'))
