"""The humanoid's parts: gaze and joint-subset tasks, self-collision, a skeleton cover, the
two-point fitness, and the icub-table mission on both backends."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from softprio_qp import learn, plots, robots, scenarios
from softprio_qp.compiled.rollout import CasadiRollout, compiler
from softprio_qp.constraints import Limits
from softprio_qp.contexts import variant
from softprio_qp.controllers import for_scenario
from softprio_qp.errors import ConfigurationError, ShapeError, UnknownNameError
from softprio_qp.fitness import ReachingFitness
from softprio_qp.kinematics import Kinematics
from softprio_qp.problem import Problem
from softprio_qp.replay import replay_run
from softprio_qp.rollout import RolloutEngine
from softprio_qp.run_config import Keep
from softprio_qp.scenarios import icub_table as it
from softprio_qp.tasks import GazeTask, JointTask

from .conftest import random_state


@pytest.fixture(scope="module")
def icub() -> robots.Robot:
    return robots.load("icub")


@pytest.fixture(scope="module")
def mission() -> scenarios.Scenario:
    return scenarios.make("icub-table")


def test_the_icub_is_the_20_joint_upper_body(icub):
    assert icub.nv == 20
    assert not any(name.split("_", 1)[1] in ("hip_pitch", "knee", "ankle_roll") for name in icub.joint_names)
    assert {"torso_pitch", "neck_yaw", "l_wrist_yaw", "r_elbow"} <= set(icub.joint_names)
    assert np.all(icub.model.armature > 0)


def test_a_skeleton_cover_lies_where_its_segments_say(rng):
    # from_urdf(..., cover_segments=...): capsules on the kinematic chain instead of the meshes;
    # the forearms' segments run from the elbow's joint to the wrist's (0.137 m along y)
    segments = [
        (f"{side}_wrist_prosup", (0.0, 0.0, 0.0), (0.0, s * 0.137, 0.0), 0.03) for side, s in (("l", 1.0), ("r", -1.0))
    ]
    icub = robots.from_urdf(
        robots.example_robot_urdf("icub_description/robots/icub.urdf"), name="icub-skeleton",
        package_dirs=[robots.example_robot_data_dir()], locked_joints=robots.ICUB_LEG_JOINTS, cover_segments=segments,
    )  # fmt: skip
    assert [c.link for c in icub.cover.capsules] == ["l_forearm", "r_forearm"]
    kin = Kinematics(icub)
    q, _ = random_state(icub, rng)
    kin.update(q, np.zeros(20))
    for cap, side in zip(icub.cover.capsules, ("l", "r")):
        placement = kin.data.oMi[cap.joint_id]
        ends = sorted([placement.act(cap.a), placement.act(cap.b)], key=lambda p: float(np.linalg.norm(p)))
        elbow = kin.frame_position(icub.frame_id(f"{side}_forearm"))
        wrist = kin.frame_position(icub.frame_id(f"{side}_hand"))
        assert min(np.linalg.norm(e - elbow) for e in ends) < 0.02
        assert min(np.linalg.norm(e - wrist) for e in ends) < 0.02
        assert cap.radius == pytest.approx(0.03)
    with pytest.raises(
        ConfigurationError, match="hand-written capsules \\(cover_segments\\): --cover-tolerance fits none"
    ):
        robots.with_fitted_cover(icub, 0.01)
    assert robots.with_capsule_cover(icub) is icub


def test_gaze_rows_against_finite_differences(icub, rng):
    task = GazeTask("head", [-1.0, 0.0, 0.0], [-0.3, 0.2, 0.2], kp=10.0)
    task.bind(icub)
    for _ in range(3):
        q, qd = random_state(icub, rng)

        def axis(x):
            k = Kinematics(icub)
            k.update(x, np.zeros(20))
            return k.frame_rotation(task.frame_id) @ task.axis

        kin = Kinematics(icub)
        kin.update(q, qd)
        h = 1e-5
        np.testing.assert_allclose(task.jacobian(kin) @ qd, (axis(q + h * qd) - axis(q - h * qd)) / (2 * h), atol=1e-7)
        h = 1e-4
        second = (axis(q + h * qd) - 2 * axis(q) + axis(q - h * qd)) / h**2
        np.testing.assert_allclose(task.drift(kin), second, atol=1e-4)


def test_the_gaze_error_vanishes_when_the_axis_points_at_the_point(icub):
    task = GazeTask("head", [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    task.bind(icub)
    kin = Kinematics(icub)
    kin.update(np.zeros(20), np.zeros(20))
    point = kin.frame_position(task.frame_id) + 0.7 * (kin.frame_rotation(task.frame_id) @ task.axis)
    np.testing.assert_allclose(task.error_to(kin, point, 0), 0.0, atol=1e-12)
    away = kin.frame_position(task.frame_id) - 0.7 * (kin.frame_rotation(task.frame_id) @ task.axis)
    assert np.linalg.norm(task.error_to(kin, away, 0)) == pytest.approx(2.0)
    with pytest.raises(ShapeError, match="axis must be a non-zero 3-vector"):
        GazeTask("head", [0, 0, 0], [0, 0, 0])


def test_a_joint_task_selects_its_joints(icub, rng):
    task = JointTask(["neck_roll", "torso_pitch"], [0.1, -0.2], kp=4.0)
    task.bind(icub)
    q, qd = random_state(icub, rng)
    kin = Kinematics(icub)
    kin.update(q, qd)
    names = icub.joint_names
    rows = task.jacobian(kin)
    assert rows.shape == (2, 20) and rows[0, names.index("neck_roll")] == 1 and rows[1, names.index("torso_pitch")] == 1
    assert rows.sum() == 2
    expected = [0.1 - q[names.index("neck_roll")], -0.2 - q[names.index("torso_pitch")]]
    np.testing.assert_allclose(task.error(kin), expected)
    with pytest.raises(UnknownNameError, match="unknown joint 'nek_roll'.*Did you mean 'neck_roll'"):
        JointTask(["nek_roll"], [0.0]).bind(icub)


def test_self_collision_clearance_is_the_sphere_gap(icub, rng):
    # the capsule cover: few enough pairs that none is grouped (the fitted cover's grouped pairs:
    # tests/test_sphere_groups.py)
    icub = robots.with_capsule_cover(icub)
    limits = Limits(icub, (), [("l_hand", "r_hand")])
    assert len(limits.pair_groups) == 0
    cover = icub.cover
    links = [c.link for c in cover.capsules]
    left = np.flatnonzero(cover.sphere_link == links.index("l_hand"))
    right = np.flatnonzero(cover.sphere_link == links.index("r_hand"))
    assert len(limits.pair_a) == len(left) * len(right)
    q, _ = random_state(icub, rng)
    kin = Kinematics(icub)
    kin.update(q, np.zeros(20))
    placements = kin.joint_placements(limits.cover_joints)
    centres = limits.sphere_centres(placements)
    clear = limits.clearances(placements)
    expected = [
        np.linalg.norm(centres[i] - centres[j]) - cover.sphere_radius[i] - cover.sphere_radius[j]
        for i in left
        for j in right
    ]
    np.testing.assert_allclose(clear[len(cover.sphere_radius) :], expected)
    assert np.all(np.isinf(clear[: len(cover.sphere_radius)]))  # no obstacle
    assert limits.describe_clearance(len(cover.sphere_radius)) == "l_hand and r_hand"
    with pytest.raises(UnknownNameError, match="unknown covered link 'l_foot'"):
        Limits(icub, (), [("l_foot", "r_hand")])


def test_hands_that_meet_collide_with_a_message_naming_both(mission):
    # the hands driven across each other (the right one to the left of the left one's goal):
    # the self-collision pair stops the episode (at t = 3.00 s)
    tasks = it.icub_tasks(mission.robot, 2)
    tasks[0].target, tasks[1].target = np.array([-0.2, -0.03, 0.15]), np.array([-0.2, 0.03, 0.15])
    bumping = scenarios.Scenario(
        "hands-meet", mission.robot, tasks, mission.q0, ReachingFitness(np.zeros(3), 800.0, 1e6),
        "r_hand", horizon=4.0, self_collision=[("l_hand", "r_hand")], n_basis=2, constraints=("collision",),
        controller_options={"uf": {"metric": "resolved-acceleration", "lam": 1000.0, "bias": "once"}},
    )  # fmt: skip
    result = RolloutEngine(Problem.of(bumping, for_scenario(bumping, "uf"))).run(np.full(4, 4.0))
    assert result.reason == "collision"
    assert "the covers of l_hand and r_hand overlap by" in result.message


def test_a_two_point_fitness_sums_both_distances(mission):
    f = ReachingFitness(np.array([0, 0, 0, 1, 0, 0.0]), eps_max=2.0, u_max=1.0)
    points = np.array([[0, 0, 1, 1, 0, 0.0], [0, 3, 4, 1, 0, 0.0]])  # distances (1, 0) then (5, 0)
    assert f.terms(points, np.zeros((2, 1)))[0] == pytest.approx(6.0 / 2.0)
    with pytest.raises(ShapeError, match="the fitness goal has 3 entries; it needs 3 per point"):
        scenarios.Scenario(
            "x", mission.robot, it.icub_tasks(mission.robot, 1), mission.q0,
            ReachingFitness(np.zeros(3), 1.0, 1.0), "r_hand", fitness_frames=("l_hand",),
        )  # fmt: skip


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_icub_table_manual_is_feasible_and_both_backends_agree(mission):
    assert len(mission.tasks) >= 10 and mission.robot.nv >= 15
    controller = for_scenario(mission, "uf")
    manual = mission.manual_for("uf")
    numpy = RolloutEngine(Problem.of(mission, controller, stop_on_violation=False)).run(manual)
    rollout = CasadiRollout(Problem.of(mission, controller, stop_on_violation=False), threads=2)
    compiled = rollout.evaluate([manual])[0]
    assert numpy.feasible and compiled.feasible
    assert compiled.fitness == pytest.approx(numpy.fitness, abs=1e-9)
    for name in ("collision", "joint-limit", "torque-limit"):
        assert compiled.margins[name] == pytest.approx(numpy.margins[name], abs=1e-7)
    # the self-collision pairs are in the margin: at the start, hands and chest are apart
    assert numpy.margins["collision"] > 0
    # the hands driven across each other, on the mission's own library: the grouped sphere pairs
    # come near and overlap (6 cm), and the compiled step's units measure them as numpy does
    tasks = [copy.deepcopy(t) for t in mission.tasks]
    tasks[0].target, tasks[1].target = np.array([-0.2, -0.03, 0.15]), np.array([-0.2, 0.03, 0.15])
    crossing = variant(mission, tasks=tasks)
    reference = RolloutEngine(Problem.of(crossing, controller, stop_on_violation=False)).run(manual)
    [shared] = rollout.evaluate([manual], [rollout.inputs_for(crossing)])
    assert reference.margins["collision"] < -0.05
    assert shared.margins["collision"] == pytest.approx(reference.margins["collision"], abs=1e-7)
    assert shared.violations["collision"] == pytest.approx(reference.violations["collision"], rel=1e-6)


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_icub_table_learns_past_its_manual_profile_and_can_be_looked_at(mission, tmp_path):
    result = learn(mission, "uf", generations=12, seed=0, keep=Keep(out=tmp_path / "run"))
    assert result.backend == "casadi" and result.feasible
    assert result.fitness > result.manual_fitness + 0.005
    # its figures (a two-handed goal), its pybullet replay (the legs locked, the meshes as
    # pybullet's collision shapes) and its HTML page
    written = plots.write_plots(tmp_path / "run")
    assert {p.name for p in written} >= {"summary.png", "end_effector_path.png"}
    report = replay_run(tmp_path / "run", html=tmp_path / "run" / "replay.html")
    assert report.replay.feasible and not report.replay_collides
    assert report.path_rms_m < 0.005
    assert (tmp_path / "run" / "replay.html").stat().st_size > 100_000


def test_the_joints_and_gaze_axis_are_structure_a_variant_cannot_change(mission):
    # a JointTask's joints and a GazeTask's axis are constants of the compiled code: a variant
    # that changes them needs its own compilation, however equal the task types and frames
    from softprio_qp.compiled.parts import structure_differs
    from softprio_qp.contexts import variant

    tasks = list(mission.tasks)
    assert structure_differs(mission, variant(mission, tasks=tasks)) is None
    joints = tasks.copy()
    joints[5] = JointTask(["neck_pitch", "neck_roll", "neck_yaw"], np.zeros(3), name="torso upright")
    assert "its tasks differ" in structure_differs(mission, variant(mission, tasks=joints))
    gaze = tasks.copy()
    gaze[4] = GazeTask("head", np.array([0.0, 0.0, 1.0]), it.R_GOAL, follow="r_hand", name="gaze")
    assert "its tasks differ" in structure_differs(mission, variant(mission, tasks=gaze))
