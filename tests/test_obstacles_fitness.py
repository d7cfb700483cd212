import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import Box, ConfigurationError, HalfSpace, ReachingFitness, ShapeError


def test_box_signed_distance_at_known_points():
    box = Box([1.0, 0.0, 0.5], [0.5, 0.2, 0.5])
    points = np.array(
        [
            [1.0, 0.0, 0.5],  # centre: depth = smallest half extent
            [1.0, 0.5, 0.5],  # 0.3 beyond the +y face
            [2.0, 1.2, 0.5],  # beyond an edge: sqrt(0.5^2 + 1.0^2)
            [1.6, 0.3, 1.1],  # beyond a corner
            [1.4, 0.0, 0.5],  # inside, 0.1 from the +x face
        ]
    )
    expected = [-0.2, 0.3, np.hypot(0.5, 1.0), np.sqrt(3 * 0.1**2), -0.1]
    np.testing.assert_allclose(box.signed_distance(points), expected, atol=1e-12)


def test_rotated_box_equals_rotated_points():
    rotation = pin.utils.rpyToMatrix(0.4, -0.3, 1.1)
    box = Box([0.2, -0.1, 0.3], [0.3, 0.1, 0.2], rotation)
    aligned = Box([0.0, 0.0, 0.0], [0.3, 0.1, 0.2])
    points = np.random.default_rng(0).normal(size=(200, 3))
    np.testing.assert_allclose(
        box.signed_distance(points), aligned.signed_distance((points - box.center) @ rotation), atol=1e-12
    )


def test_half_space_and_bad_shapes():
    ground = HalfSpace()
    np.testing.assert_allclose(ground.signed_distance(np.array([[0, 0, 0.3], [1, 2, -0.1]])), [0.3, -0.1])
    with pytest.raises(ShapeError):
        Box([0, 0], [1, 1, 1])
    with pytest.raises(ShapeError, match="positive"):
        Box([0, 0, 0], [1, 0, 1])
    with pytest.raises(ShapeError):
        HalfSpace([0, 0, 0])


def test_reaching_fitness_formulas():
    goal = np.array([0.0, -0.63, 0.7])
    path = goal + np.array([[0.3, 0.0, 0.4]] * 10)  # 0.5 m away for 10 steps
    torques = np.full((10, 6), 2.0)  # |u|^2 = 24 per step
    fitness = ReachingFitness(goal, eps_max=100.0, u_max=1200.0)
    assert fitness(path, torques, 0.01) == pytest.approx(-0.5 * (10 * 0.5 / 100.0 + 10 * 24 / 2400.0))
    kuka = ReachingFitness(goal, eps_max=100.0, u_max=4.0, effort="max-inf")
    assert kuka(path, torques, 0.01) == pytest.approx(-0.5 * (0.05 + 2.0 / 4.0))
    far = ReachingFitness(goal, eps_max=1.0, u_max=1.0)
    assert far(path, torques, 0.01) == -1.0  # clipped to [-1, 0]
    with pytest.raises(ConfigurationError):
        ReachingFitness(goal, eps_max=0.0, u_max=1.0)
    with pytest.raises(ConfigurationError, match="effort"):
        ReachingFitness(goal, eps_max=1.0, u_max=1.0, effort="l1")


def test_a_link_turned_only_about_the_floor_normal_is_not_checked_against_that_floor():
    """A UR5's shoulder on the floor it is bolted to: its cover reaches below the floor in every
    configuration, so the pair is exempt; every other link, and a box, is still checked."""
    from softprio_qp import robots
    from softprio_qp.constraints import Limits

    robot = robots.load("ur5")
    limits = Limits(robot, [HalfSpace([0.0, 0.0, 1.0], 0.0, "floor"), Box([1.0, 0.0, 0.0], [0.1, 0.1, 0.1])])
    links = np.array([robot.cover.capsules[i].link for i in robot.cover.sphere_link])
    assert set(links[limits.exempt[:, 0]]) == {"shoulder_link"}
    assert not limits.exempt[:, 1].any()
    # the exempt spheres' heights are the same whatever the joints do (an independent check)
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(7)
    heights = []
    for _ in range(5):
        pin.forwardKinematics(model, data, robot.configuration(rng.uniform(-3.0, 3.0, robot.nv)))
        heights.append(
            [data.oMi[int(j)].act(c)[2] for j, c in zip(robot.cover.sphere_joint, robot.cover.sphere_center)]
        )
    spread = np.ptp(np.array(heights), axis=0)
    assert np.all(spread[limits.exempt[:, 0]] < 1e-9) and np.all(spread[~limits.exempt[:, 0]] > 1e-6)
