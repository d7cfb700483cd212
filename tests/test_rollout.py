import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from softprio_qp import (
    Box,
    ConfigurationError,
    FramePositionTask,
    InvalidParametersError,
    PostureTask,
    ReachingFitness,
    RolloutEngine,
    Scenario,
    logit,
    robots,
    rollout,
)
from softprio_qp.problem import Problem

EE = "j2s6s200_end_effector"
FOLDED = [0.0, 2.9, 1.3, -2.07, 1.4, 0.0]


def _scenario(tasks, **kw):
    jaco = robots.load("jaco")
    defaults = dict(
        name="test",
        robot=jaco,
        tasks=tasks,
        q0=FOLDED,
        horizon=1.0,
        dt=0.01,
        end_effector=EE,
        fitness=ReachingFitness([0.0, -0.63, 0.7], eps_max=100.0, u_max=1e5),
        n_basis=3,
        controller_options={"uf": {"metric": "resolved-acceleration", "lam": 100.0}},
    )
    defaults.update(kw)
    return Scenario(**defaults)


def test_manual_profile_of_jaco_wall_is_feasible_stable_and_improvable(jaco_wall):
    result = rollout(jaco_wall, "uf", "manual")
    assert result.feasible and result.reason is None
    assert result.steps == 2000 and result.q.shape == (2001, 9) and result.u.shape == (2000, 6)
    assert -1.0 < result.fitness < -0.1  # clearly improvable
    assert result.margins["collision"] > 0.02  # passes the wall with room to spare
    # speeds are reported, not enforced (not among the paper's constraints)
    assert np.isfinite(result.margins["velocity-limit"])
    assert result.margins["torque-limit"] > 0.0 and result.margins["joint-limit"] > 0.0
    # the arm slows down in the last second (joint 3 still drifts at about 0.1 rad/s in the
    # null space, which eq. 8 leaves to gravity and friction), the hand near the goal
    assert np.abs(result.qd[-100:]).max() < 0.15
    assert result.task_errors[-1, 0] < 0.1
    # the wall is in the way: the end-effector alone at full priority hits it
    direct = rollout(jaco_wall, "uf", np.concatenate([np.full(5, 4.0), np.full(5, -4.0), np.full(5, 0.0)]))
    assert not direct.feasible and direct.reason == "collision"


def test_arrays_are_read_only(jaco_wall):
    result = rollout(jaco_wall.with_horizon(0.2), "uf", "manual")
    with pytest.raises(ValueError):
        result.q[0, 0] = 1.0


def test_collision_is_detected_at_the_start():
    task = PostureTask(FOLDED, kp=10.0)
    jaco = robots.load("jaco")
    from softprio_qp import Kinematics

    kin = Kinematics(jaco)
    kin.update(jaco.configuration(FOLDED), np.zeros(6))
    hand = kin.frame_position(jaco.frame_id(EE)).copy()
    scenario = _scenario([task], obstacles=[Box(hand, [0.05, 0.05, 0.05])])
    result = rollout(scenario, "uf", np.zeros(3))
    assert result.reason == "collision" and result.fitness == -1.0 and result.failure_step == 0
    assert result.margins["collision"] < 0.0
    assert "penetrates" in result.message


def test_torque_and_joint_limits():
    stiff = PostureTask([0.0, 5.3, 1.3, -2.07, 1.4, 0.0], kp=2000.0, kd=10.0)
    result = rollout(_scenario([stiff]), "uf", np.full(3, 5.0))
    assert result.reason == "torque-limit" and "exceeds 80 N.m" in result.message
    # same task with torque limits not enforced: it drives joint 2 past its upper limit
    beyond = PostureTask([0.0, 5.9, 1.3, -2.07, 1.4, 0.0], kp=50.0)
    result = rollout(_scenario([beyond], constraints=("joint-limit",)), "uf", np.full(3, 5.0))
    assert result.reason == "joint-limit" and result.margins["joint-limit"] < 0.0


def test_divergence_scores_minus_one_with_a_reason():
    wild = FramePositionTask(EE, [0.0, -0.63, 0.7], kp=1e6)
    scenario = _scenario([wild], constraints=(), controller_options={"uf": {"metric": "minimum-torque", "lam": 1e6}})
    result = rollout(scenario, "uf", np.full(3, 5.0))
    assert result.reason == "diverged" and result.fitness == -1.0 and not result.feasible
    assert result.steps < 100


def test_stop_on_violation_false_runs_to_the_horizon(jaco_wall):
    short = jaco_wall.with_horizon(6.0)
    direct = np.concatenate([np.full(5, 4.0), np.full(5, -4.0), np.full(5, 0.0)])
    stopped = RolloutEngine(Problem.of(short, "uf")).run(direct)
    full = RolloutEngine(Problem.of(short, "uf", stop_on_violation=False)).run(direct)
    assert stopped.reason == full.reason == "collision"
    assert stopped.steps < full.steps == short.n_steps
    assert full.margins["collision"] <= stopped.margins["collision"]
    np.testing.assert_array_equal(full.q[: stopped.steps + 1], stopped.q)
    # what the learning loop keeps of it: every scalar field, the violations too
    kept = full.evaluation()
    assert (kept.fitness, kept.raw_fitness, kept.feasible, kept.reason, kept.steps) == (
        full.fitness, full.raw_fitness, full.feasible, full.reason, full.steps
    )  # fmt: skip
    assert kept.margins == full.margins and kept.violations == full.violations and kept.violations["collision"] > 0


def test_bad_parameters_are_refused(jaco_wall):
    engine = RolloutEngine(Problem.of(jaco_wall.with_horizon(0.1), "uf"))
    with pytest.raises(InvalidParametersError, match="15 values"):
        engine.run(np.zeros(3))
    with pytest.raises(InvalidParametersError, match="finite"):
        engine.run(np.full(15, np.nan))
    with pytest.raises(ConfigurationError, match="manual"):
        engine.run("manaul")


_SHORT = None


def _short_engine():
    global _SHORT
    if _SHORT is None:
        from softprio_qp import scenarios

        _SHORT = RolloutEngine(Problem.of(scenarios.make("jaco-wall").with_horizon(1.5), "uf"))
    return _SHORT


@settings(max_examples=40, deadline=None)
@given(
    arrays(
        np.float64,
        15,
        elements=st.one_of(
            st.floats(-1e12, 1e12, allow_nan=False),
            st.floats(-1e-12, 1e-12),
            st.sampled_from([-50.0, 0.0, 50.0]),
        ),
    )
)
def test_any_finite_parameters_give_a_fitness_in_range(theta):
    result = _short_engine().run(theta)
    assert -1.0 <= result.fitness <= 0.0
    assert (result.reason is None) == result.feasible
    assert np.all(np.isfinite(result.u))


def test_the_same_parameters_give_the_same_rollout(jaco_wall):
    short = jaco_wall.with_horizon(1.0)
    theta = logit(np.full(15, 0.5))
    a = RolloutEngine(Problem.of(short, "uf")).run(theta)
    b = RolloutEngine(Problem.of(short, "uf")).run(theta)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.fitness == b.fitness


def test_a_policy_gives_the_rollouts_torques_at_its_states():
    # the one-step API: at every logged state of a rollout, the torque the rollout applied
    from softprio_qp import Policy, Problem, scenarios
    from softprio_qp.errors import ConfigurationError, ShapeError

    short = scenarios.make("kuka-table").with_horizon(0.5)
    problem = Problem.of(short, "uf")
    episode = RolloutEngine(problem).run("manual", detail=True)
    policy = Policy(problem, "manual")
    for k in (0, 7, 25, episode.steps - 1):
        np.testing.assert_allclose(policy(episode.t[k], episode.q[k], episode.qd[k]), episode.u[k], rtol=0, atol=1e-9)
        angles = short.robot.joint_angles(episode.q[k])  # joint angles or a configuration
        np.testing.assert_array_equal(
            policy(episode.t[k], angles, episode.qd[k]), policy(episode.t[k], episode.q[k], episode.qd[k])
        )
    assert policy.step(-5.0) == 0 and policy.step(1e9) == short.n_steps - 1
    with pytest.raises(ConfigurationError, match="finite time"):
        policy(float("nan"), episode.q[0], episode.qd[0])
    with pytest.raises(ShapeError, match="finite joint velocities"):
        policy(0.0, episode.q[0], episode.qd[0][:2])
    with pytest.raises(ConfigurationError, match="takes a Problem"):
        Policy(short)
