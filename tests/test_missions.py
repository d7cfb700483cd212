"""The paper's missions as the README states them: what `softprio learn` must achieve."""

import numpy as np
import pytest

from softprio_qp import learn, replay, rollout, scenarios


def _jaco_mission(seed):
    scenario = scenarios.make("jaco-wall")
    manual = rollout(scenario, "uf", "manual")
    result = learn(scenario, "uf", generations=80, seed=seed)  # `softprio learn jaco-wall --seed K`
    assert result.init == "manual" and result.backend == "casadi"
    assert result.feasible and result.fitness > manual.fitness
    goal = scenario.fitness.goal
    assert np.linalg.norm(result.rollout.end_effector[-1] - goal) <= 0.02  # the hand is at the goal
    report = replay.replay(scenario, "uf", result.params)
    assert report.replay.feasible and not report.replay_collides  # and in pybullet too
    assert np.linalg.norm(report.replay.end_effector[-1] - goal) <= 0.02
    assert report.path_rms_m <= 0.005


def test_the_jaco_reaches_the_goal_behind_the_wall():
    _jaco_mission(0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(1, 10))
def test_the_jaco_reaches_the_goal_behind_the_wall_from_every_seed(seed):
    _jaco_mission(seed)


def test_the_kuka_paper_rule_counts_collisions_only():
    paper, limits = scenarios.make("kuka-table-paper"), scenarios.make("kuka-table")
    assert paper.constraints == ("collision",)
    assert set(limits.constraints) == {"collision", "joint-limit", "torque-limit"}
    # the posture alone lays the upper arm on the plate (under both rules); the flange alone
    # passes above it and gets there
    posture = rollout(paper, "uf", np.concatenate([np.full(5, -20.0), np.full(5, 20.0)]))
    assert posture.reason == "collision" and "lwr_link" in posture.message
    flange = rollout(limits, "uf", np.concatenate([np.full(5, 20.0), np.full(5, -20.0)]))
    assert flange.feasible and np.linalg.norm(flange.end_effector[-1] - limits.fitness.goal) <= 0.02
    # a profile that takes joint 4 out of its range at 1.47 s: kuka-table stops it there,
    # kuka-table-paper lets it run on until link 7 touches the plate at 2.26 s
    wrist = np.array([-1.4, -2.9, 2.4, 3.2, -2.5, -2.4, -3.5, -1.9, -6.2, -2.3])
    assert rollout(limits, "uf", wrist).reason == "joint-limit"
    under_paper = rollout(paper, "uf", wrist)
    assert under_paper.reason == "collision" and under_paper.failure_step > rollout(limits, "uf", wrist).failure_step


def test_the_kuka_mission_is_reached_by_learning_from_the_manual_profile():
    # `softprio learn kuka-table --generations 80 --seed 0`
    scenario = scenarios.make("kuka-table")
    manual = rollout(scenario, "uf", "manual")
    assert manual.feasible and np.linalg.norm(manual.end_effector[-1] - scenario.fitness.goal) > 0.05
    result = learn(scenario, "uf", generations=80, seed=0)
    assert result.init == "manual" and result.backend == "casadi"
    assert result.feasible and result.fitness > manual.fitness
    assert np.linalg.norm(result.rollout.end_effector[-1] - scenario.fitness.goal) <= 0.02


@pytest.mark.parametrize("controller", ["uf-qp", "ghc"])
def test_the_qp_controllers_learn_the_jaco_mission_from_their_manual_profiles(controller):
    # `softprio learn jaco-wall --controller NAME` with the defaults (40 generations, seed 0)
    scenario = scenarios.make("jaco-wall")
    manual = rollout(scenario, controller, "manual")
    assert manual.feasible
    result = learn(scenario, controller)
    assert result.init == "manual" and result.feasible and result.fitness > manual.fitness
    assert np.linalg.norm(result.rollout.end_effector[-1] - scenario.fitness.goal) <= 0.02
