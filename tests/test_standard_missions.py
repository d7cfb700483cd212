"""The standard benchmark's own missions: their fitness and obstacle forms against hand
derivations, the two backends against each other, and the manual profiles as documented."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import (
    ConfigurationError,
    Kinematics,
    MovingSphere,
    RepellerTask,
    ShapeError,
    controllers,
    replay,
    rollout,
    scenarios,
)
from softprio_qp.compiled.rollout import CasadiRollout, compiler
from softprio_qp.fitness import ViaPointFitness
from softprio_qp.problem import Problem
from softprio_qp.rollout import RolloutEngine

from .conftest import random_state

GOAL = np.array([1.0, 0.0, 0.0])
VIA = np.array([[0.0, 1.0, 0.0]])


def _fitness(**kw):
    return ViaPointFitness(GOAL, eps_max=1.0, u_max=1.0, via=VIA, pass_radius=0.1, **kw)


def test_via_point_distance_is_what_is_still_to_go():
    fitness = _fitness()
    leg = np.sqrt(2.0)  # from the via point to the goal
    path = np.array([[0.0, 0.0, 0.0], [0.0, 0.95, 0.0], [0.5, 0.5, 0.0], [1.0, 0.0, 0.0]])
    distances, passed = fitness.distances(path)
    # before and at the pass: to the via point, then the leg; after it: to the goal
    np.testing.assert_allclose(distances, [1.0 + leg, 0.05 + leg, np.sqrt(0.5), 0.0], atol=1e-12)
    assert passed == 1 and fitness.completed(path)
    assert fitness.legs_to_go.tolist() == pytest.approx([leg, 0.0])


def test_skipping_the_via_point_never_earns_the_goal():
    fitness = _fitness()
    straight = np.linspace([0.0, 0.0, 0.0], GOAL, 5)  # straight to the goal, the via point skipped
    distances, passed = fitness.distances(straight)
    assert passed == 0 and not fitness.completed(straight)
    expected = np.linalg.norm(straight - VIA[0], axis=1) + np.sqrt(2.0)
    np.testing.assert_allclose(distances, expected, atol=1e-12)
    # the goal reached first and the via point after: passed, but the goal then counts from there
    back = np.vstack([straight, [[0.0, 1.0, 0.0]]])
    assert fitness.completed(back) and fitness.distances(back)[0][-1] == pytest.approx(np.sqrt(2.0))
    torques = np.zeros((len(straight), 2))
    wide = ViaPointFitness(GOAL, eps_max=100.0, u_max=1.0, via=VIA, pass_radius=0.1)
    assert wide(straight, torques, 0.01) == pytest.approx(-0.5 * expected.sum() / 100.0)


def test_via_point_fitness_rejects_bad_input():
    with pytest.raises(ShapeError, match="via must be"):
        ViaPointFitness(GOAL, eps_max=1.0, u_max=1.0, via=np.zeros((0, 3)))
    with pytest.raises(ShapeError, match="goal must have 3"):
        ViaPointFitness(np.zeros(6), eps_max=1.0, u_max=1.0, via=VIA)
    with pytest.raises(ConfigurationError, match="pass_radius"):
        _fitness_bad_radius()


def _fitness_bad_radius():
    return ViaPointFitness(GOAL, eps_max=1.0, u_max=1.0, via=VIA, pass_radius=0.0)


@pytest.mark.parametrize("name", ["panda-shelf", "ur5-via", "iiwa-ball"])
def test_the_new_missions_are_listed_with_a_description(name):
    assert name in scenarios.names()
    scenario = scenarios.make(name)
    assert scenario.description and set(scenario.manual_params) == {"uf", "uf-qp", "ghc", "hqp"}


# what each module's docstring claims of its manual profiles: (feasible, accomplished)
CLAIMS = {
    ("panda-shelf", "uf"): (True, False),
    ("panda-shelf", "ghc"): (True, False),
    ("panda-shelf", "hqp"): (True, True),
    ("ur5-via", "uf"): (True, True),
    ("ur5-via", "uf-qp"): (True, True),
    ("ur5-via", "ghc"): (True, False),
    ("ur5-via", "hqp"): (True, True),
    ("iiwa-ball", "uf"): (True, True),
    ("iiwa-ball", "uf-qp"): (True, True),
    ("iiwa-ball", "ghc"): (True, True),
    ("iiwa-ball", "hqp"): (True, True),
}


@pytest.mark.parametrize("mission, controller", sorted(CLAIMS))
def test_manual_profiles_do_what_their_mission_says(mission, controller):
    scenario = scenarios.make(mission)
    result = rollout(scenario, controller, "manual")
    feasible, accomplished = CLAIMS[mission, controller]
    assert result.feasible == feasible, result.message
    assert scenario.reached(result.feasible, result.end_effector) == accomplished


def test_the_ur5_goal_alone_cuts_through_the_pole_and_the_via_point_alone_stops_short():
    scenario = scenarios.make("ur5-via")
    goal_only = rollout(scenario, "uf", np.r_[np.full(5, -8.0), np.full(5, 8.0), np.full(5, -8.0)])
    assert goal_only.reason == "collision" and "pole" in goal_only.message
    via_only = rollout(scenario, "uf", np.r_[np.full(5, 8.0), np.full(5, -8.0), np.full(5, -8.0)])
    assert via_only.feasible and not scenario.reached(True, via_only.end_effector)
    assert scenario.fitness.completed(via_only.end_effector)  # it passed the via point, no further


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_the_via_point_fitness_compiles_and_follows_numpy():
    scenario = scenarios.make("ur5-via")
    controller = controllers.for_scenario(scenario, "uf")
    compiled, engine = (
        CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False)),
        RolloutEngine(Problem.of(scenario, controller)),
    )
    rng = np.random.default_rng(2)
    manual = scenario.manual_for("uf")
    candidates = [manual, *[manual + rng.normal(0.0, 1.0, manual.size) for _ in range(5)]]
    for candidate, evaluation in zip(candidates, compiled.evaluate(candidates)):
        reference = engine.run(candidate)
        assert evaluation.feasible == reference.feasible and evaluation.reason == reference.reason
        assert evaluation.fitness == pytest.approx(reference.fitness, abs=1e-9)


# -- the moving obstacle and the repeller ------------------------------------------------------
BALL = MovingSphere(start=[0.2, -0.6, 0.5], end=[-0.4, -0.2, 0.7], radius=0.08, t_start=1.0, t_end=3.0)


def test_a_moving_sphere_rests_then_moves_on_a_minimum_jerk_schedule():
    centres = BALL.centre_at(np.array([0.0, 1.0, 2.0, 3.0, 5.0]))
    np.testing.assert_allclose(centres[:2], [BALL.start, BALL.start], atol=1e-12)
    np.testing.assert_allclose(centres[2], (BALL.start + BALL.end) / 2, atol=1e-12)  # halfway at mid-time
    np.testing.assert_allclose(centres[3:], [BALL.end, BALL.end], atol=1e-12)
    _, velocity, _ = BALL.motion(np.array([2.0]))
    # minimum jerk peaks at 15/8 of the mean speed
    np.testing.assert_allclose(velocity[0], 1.875 * (BALL.end - BALL.start) / 2.0, atol=1e-12)
    with pytest.raises(ShapeError, match="t_start < t_end"):
        MovingSphere(BALL.start, BALL.end, 0.1, t_start=2.0, t_end=1.0)


def test_a_moving_sphere_has_one_distance_in_both_forms():
    point, t = ca.SX.sym("p", 3), ca.SX.sym("t")
    f = ca.Function("d", [point, t], [BALL.symbolic_signed_distance_at(point, ca.DM(BALL.parameters()), t)])
    rng = np.random.default_rng(4)
    points, times = rng.normal(0.0, 0.5, (20, 3)), rng.uniform(0.0, 4.0, 20)
    numeric = BALL.signed_distance_at(points, times)
    symbolic = [float(f(p, s)) for p, s in zip(points, times)]
    np.testing.assert_allclose(symbolic, numeric, atol=1e-12)
    np.testing.assert_allclose(numeric, np.linalg.norm(points - BALL.centre_at(times), axis=1) - 0.08, atol=1e-12)
    # a clearance widens the sphere the robot is checked against, in both forms, not the ball
    kept = MovingSphere(BALL.start, BALL.end, 0.08, 1.0, 3.0, clearance=0.01)
    g = ca.Function("g", [point, t], [kept.symbolic_signed_distance_at(point, ca.DM(kept.parameters()), t)])
    np.testing.assert_allclose(kept.signed_distance_at(points, times), numeric - 0.01, atol=1e-12)
    np.testing.assert_allclose([float(g(p, s)) for p, s in zip(points, times)], numeric - 0.01, atol=1e-12)
    assert kept.radius == 0.08 and kept.as_dict()["clearance"] == 0.01


@pytest.mark.parametrize("pushes", [True, False])
def test_the_repeller_imposes_its_rectified_law_on_the_distance(jaco, rng, pushes):
    """If A qdd = b, the distance to the moving centre has d'' = Kp max(d_s - d, 0) - Kd d'
    (finite differences along the motion, the ball moving too)."""
    kin = Kinematics(jaco)
    q, qd = random_state(jaco, rng)
    kin.update(q, qd)
    frame = "j2s6s200_link_4"
    times = np.arange(300) * 0.01
    step = 200  # t = 2 s, the ball at its fastest
    centre = BALL.centre_at(times[step])
    d_now = float(np.linalg.norm(kin.frame_position(jaco.frame_id(frame)) - centre))
    task = RepellerTask(frame, BALL, safe_distance=d_now + 0.3 if pushes else 0.01, kp=50.0, kd=10.0)
    task.bind(jaco)
    task.reset(kin, times)
    A, b = task.terms(kin, step)
    qdd = np.linalg.lstsq(A, b, rcond=None)[0]
    h = 1e-5

    def distance_at(s):
        kin.update(pin.integrate(jaco.model, q, s * qd + 0.5 * s * s * qdd), qd + s * qdd)
        return float(np.linalg.norm(kin.frame_position(task.frame_id) - BALL.centre_at(times[step] + s)))

    d0, dp, dm = distance_at(0.0), distance_at(h), distance_at(-h)
    velocity, acceleration = (dp - dm) / (2 * h), (dp - 2 * d0 + dm) / h**2
    spring = 50.0 * max(task.safe_distance - d0, 0.0)
    assert (spring > 0.0) == pushes
    desired = spring - 10.0 * velocity
    assert acceleration == pytest.approx(desired, abs=2e-3 * max(1.0, desired))


def test_the_ball_hits_the_arm_unless_the_repeller_acts_and_pybullet_agrees():
    scenario = scenarios.make("iiwa-ball")
    held = np.r_[np.full(5, 4.0), np.full(5, -2.0), np.full(5, -8.0)]  # hand and posture, no repeller
    hit = rollout(scenario, "uf", held)
    assert hit.reason == "collision" and "the ball" in hit.message
    assert 2.3 < hit.failure_step * scenario.dt < 2.75  # as the ball arrives, not before it moves
    report = replay.replay(scenario, "uf", held)
    # pybullet's ball, moved along the same path, meets the arm's meshes too (its contact then
    # pushes the arm: a touch, where Pinocchio's conservative capsules already overlap)
    assert report.mesh_distance_m["ball"] < 1e-3
    manual = replay.replay(scenario, "uf", "manual")
    assert manual.replay.feasible and not manual.replay_collides
    assert manual.mesh_distance_m["ball"] > 0.01
    assert scenario.reached(True, manual.replay.end_effector)


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
@pytest.mark.parametrize("controller", ["uf", "hqp"])
def test_the_repeller_and_the_moving_ball_compile_and_follow_numpy(controller):
    scenario = scenarios.make("iiwa-ball")
    built = controllers.for_scenario(scenario, controller)
    compiled, engine = (
        CasadiRollout(Problem.of(scenario, built, stop_on_violation=False)),
        RolloutEngine(Problem.of(scenario, built)),
    )
    manual = scenario.manual_for(controller)
    reference = engine.run(manual, detail=True)
    traj = compiled.trajectory(manual)
    np.testing.assert_allclose(traj["end_effector"], reference.end_effector, atol=1e-6)
    np.testing.assert_allclose(traj["u"], reference.u, atol=1e-6)
    rng = np.random.default_rng(1)
    candidates = [manual + rng.normal(0.0, 1.5, manual.size) for _ in range(4)]
    for candidate, evaluation in zip(candidates, compiled.evaluate(candidates)):
        expected = engine.run(candidate)
        assert evaluation.feasible == expected.feasible and evaluation.reason == expected.reason
        assert evaluation.fitness == pytest.approx(expected.fitness, abs=1e-6)
