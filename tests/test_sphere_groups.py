"""Groups of cover spheres under bounding balls: the rule checked against every sphere's own
margin (computed here from Pinocchio's placements), and the compiled step against the numeric."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import softprio_qp as sp
from softprio_qp import RolloutEngine, controllers, scenarios
from softprio_qp.compiled.gradient import value_and_gradient
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.constraints import Limits, squared_violation
from softprio_qp.obstacles import Box, HalfSpace, MovingSphere
from softprio_qp.problem import Problem
from softprio_qp.scenarios.icub_table import SELF_COLLISION
from softprio_qp.sphere_groups import EXACT_BELOW, GROUP_FROM, LEAF, bounding_ball, group_pairs, group_spheres


def test_a_group_ball_holds_its_members_and_bounds_their_margins():
    rng = np.random.default_rng(0)
    obstacles = [
        Box([0.3, -0.2, 0.4], [0.1, 0.2, 0.05], rotation=pin.Quaternion(rng.normal(size=4)).normalized().matrix()),
        HalfSpace([0.3, 0.1, 0.9], -0.2),
        MovingSphere([0.0, 0.5, 0.3], [0.2, 0.0, 0.0], 0.1, 0.2, 1.2),
    ]
    for _ in range(50):
        centres = rng.normal(0.0, 0.1, (12, 3)) + rng.normal(0.0, 0.5, 3)
        radii = rng.uniform(0.005, 0.05, 12)
        centre, radius = bounding_ball(centres, radii)
        assert np.all(np.linalg.norm(centres - centre, axis=1) + radii <= radius)
        for obstacle in obstacles:  # every signed distance is 1-Lipschitz: the ball's margin is below
            ball = obstacle.signed_distance_at(centre[None], [0.7])[0] - radius
            members = obstacle.signed_distance_at(centres, [0.7] * 12) - radii
            assert ball <= members.min() + 1e-12


def test_capsule_covers_are_not_grouped_and_fitted_ones_are():
    floor = [HalfSpace([0.0, 0.0, 1.0], -0.3)]
    for name in ("jaco", "ur5", "panda", "iiwa", "kuka_lwr", "talos"):  # the shipped covers are fitted
        robot = sp.robots.load(name)
        capsules = sp.robots.with_capsule_cover(robot)
        assert np.bincount(capsules.cover.sphere_link).max() <= GROUP_FROM
        assert len(Limits(capsules, floor).groups) == 0
        groups = Limits(robot, floor).groups
        members = np.concatenate(groups.members)
        assert len(groups) > 20 and len(members) == len(set(members.tolist()))  # each sphere in one group
    assert group_spheres(np.zeros(30, int), np.zeros((30, 3)), np.ones(30), np.zeros((30, 0), bool)).members == ()


def _own_margins(robot: sp.Robot, obstacles: list, q: np.ndarray) -> np.ndarray:
    """Every cover sphere's margin to its nearest obstacle, from Pinocchio's placements."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    cover = robot.cover
    centres = np.array([data.oMi[int(j)].act(c) for j, c in zip(cover.sphere_joint, cover.sphere_center)])
    return np.min([o.signed_distance(centres) for o in obstacles], axis=0) - cover.sphere_radius


def _check_the_rule(grouped: np.ndarray, own: np.ndarray, cases: dict[str, int]) -> None:
    """The grouped margins of one state against the members' own: never above, exact when the
    worst is below EXACT_BELOW, a bound of at least EXACT_BELOW otherwise, the same penalty;
    counts the case met."""
    assert np.all(grouped <= own + 1e-12)  # never more clearance than the members have
    if own.min() < EXACT_BELOW:
        assert grouped.min() == pytest.approx(own.min(), abs=1e-12)
        cases["exact"] += 1
    else:
        assert EXACT_BELOW <= grouped.min() <= own.min() + 1e-12
        cases["bound"] += 1
    assert squared_violation(grouped[None])[0] == pytest.approx(squared_violation(own[None])[0], rel=1e-12, abs=1e-15)
    cases["violated"] += int(own.min() < 0)


def test_grouped_margins_are_exact_below_the_threshold_and_a_lower_bound_above(fitted_ur5):
    rng = np.random.default_rng(1)
    robot = fitted_ur5
    cases = {"exact": 0, "bound": 0, "violated": 0}
    for _ in range(150):
        obstacles = [
            Box(rng.uniform(-0.6, 0.6, 3), rng.uniform(0.03, 0.2, 3)),
            HalfSpace(rng.normal(size=3), -rng.uniform(0.3, 0.8)),
        ]
        limits = Limits(robot, obstacles)
        q = robot.configuration(rng.uniform(robot.lower, robot.upper))
        data = robot.model.createData()
        pin.forwardKinematics(robot.model, data, q)
        placements = np.array([data.oMi[j].homogeneous for j in limits.cover_joints])
        grouped = limits.clearances(placements)
        own = _own_margins(robot, obstacles, q)
        _check_the_rule(grouped, own, cases)
    assert min(cases.values()) >= 5, cases  # every case was met


def test_the_symbolic_rule_inline_and_as_a_call_equals_the_numeric(fitted_ur5):
    robot = fitted_ur5
    obstacles = [Box([0.4, 0.1, 0.3], [0.05, 0.3, 0.2]), HalfSpace([0.0, 0.0, 1.0], -0.05)]
    limits = Limits(robot, obstacles)
    q_sym = ca.SX.sym("q", robot.nv)
    sym = sp.symbolic.SymbolicKinematics(sp.symbolic.SymbolicRobot(robot), q_sym, ca.SX.zeros(robot.nv))
    params = [ca.SX(o.parameters()) for o in obstacles]
    flat, inline = limits.symbolic_clearances(sym.placements, params, 0.0)
    recorder = sp.symbolic_qp.SymbolicQP()
    _, called = limits.symbolic_clearances(sym.placements, params, 0.0, recorder)
    [event] = recorder.events
    f_inline = ca.Function("inline", [q_sym], [flat, inline])
    f_call = ca.Function("call", [q_sym], event.inputs)
    rng = np.random.default_rng(2)
    near = 0
    for _ in range(40):
        angles = rng.uniform(robot.lower, robot.upper)
        flat_v, inline_v = (np.asarray(v) for v in f_inline(angles))
        called_v = np.asarray(event.function(*f_call(angles)))
        np.testing.assert_allclose(called_v, inline_v, atol=1e-12)
        data = robot.model.createData()
        pin.forwardKinematics(robot.model, data, robot.configuration(angles))
        placements = np.array([data.oMi[j].homogeneous for j in limits.cover_joints])
        numeric = limits.clearances(placements)
        assert min(flat_v.min(initial=np.inf), inline_v[0].min()) == pytest.approx(numeric.min(), abs=1e-12)
        assert np.sum(inline_v[1]) + np.sum(np.minimum(flat_v, 0.0) ** 2) == pytest.approx(
            squared_violation(numeric[None])[0], rel=1e-12, abs=1e-15
        )
        near += int(np.sum(inline_v[1]) > 0 or inline_v[0].min() < EXACT_BELOW)
    assert near >= 5


@pytest.fixture(scope="module")
def icub_limits() -> Limits:
    """The fitted iCub's limits with icub-table's 12 self-collision link pairs (15,026 sphere pairs)."""
    return Limits(sp.robots.load("icub"), (), SELF_COLLISION)


def _own_pair_clearances(limits: Limits, q: np.ndarray) -> np.ndarray:
    """Every self-collision sphere pair's clearance, from Pinocchio's placements."""
    robot = limits.robot
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    cover = robot.cover
    centres = np.array([data.oMi[int(j)].act(c) for j, c in zip(cover.sphere_joint, cover.sphere_center)])
    gaps = np.linalg.norm(centres[limits.pair_a] - centres[limits.pair_b], axis=1)
    return gaps - cover.sphere_radius[limits.pair_a] - cover.sphere_radius[limits.pair_b]


def test_sphere_pairs_are_grouped_by_units_that_hold_them(icub_limits):
    limits = icub_limits
    units = limits.pair_groups
    assert len(limits.pair_a) > 10_000 and 100 < len(units) < 400
    members = np.concatenate(units.members)
    assert len(members) == len(set(members.tolist()))  # each pair in one unit
    for g, (spheres_a, spheres_b) in enumerate(units.spheres):
        assert len(spheres_a) <= LEAF and len(spheres_b) <= LEAF
        assert set(zip(limits.pair_a[units.members[g]], limits.pair_b[units.members[g]])) == {
            (int(a), int(b)) for a in spheres_a for b in spheres_b
        }
    # two capsule-sized links (at most GROUP_FROM sphere pairs) are not grouped
    few = np.arange(4)
    assert len(group_pairs([(few, few + 4, 0)], np.zeros(8, int), np.zeros((8, 3)), np.ones(8))) == 0


def test_grouped_pair_clearances_are_exact_below_the_threshold_and_a_lower_bound_above(icub_limits):
    limits, robot = icub_limits, icub_limits.robot
    rng = np.random.default_rng(5)
    cases = {"exact": 0, "bound": 0, "violated": 0}
    for _ in range(300):
        q = robot.configuration(rng.uniform(robot.lower, robot.upper))
        data = robot.model.createData()
        pin.forwardKinematics(robot.model, data, q)
        placements = np.array([data.oMi[j].homogeneous for j in limits.cover_joints])
        grouped = limits.clearances(placements)[len(limits.sphere_radius) :]
        own = _own_pair_clearances(limits, q)
        _check_the_rule(grouped, own, cases)
    assert min(cases.values()) >= 5, cases


def test_the_symbolic_pair_rule_inline_and_as_a_call_equals_the_numeric(icub_limits):
    limits, robot = icub_limits, icub_limits.robot
    q_sym = ca.SX.sym("q", robot.nv)
    sym = sp.symbolic.SymbolicKinematics(sp.symbolic.SymbolicRobot(robot), q_sym, ca.SX.zeros(robot.nv))
    flat, inline = limits.symbolic_clearances(sym.placements, [], 0.0)
    recorder = sp.symbolic_qp.SymbolicQP()
    _, called = limits.symbolic_clearances(sym.placements, [], 0.0, recorder)
    [event] = recorder.events  # no obstacle: the pairs' call only
    f_inline = ca.Function("inline", [q_sym], [flat, inline])
    f_call = ca.Function("call", [q_sym], event.inputs)
    rng = np.random.default_rng(6)
    near = 0
    for _ in range(80):
        angles = rng.uniform(robot.lower, robot.upper)
        flat_v, inline_v = (np.asarray(v) for v in f_inline(angles))
        called_v = np.asarray(event.function.call([f_call(angles)])[0])
        np.testing.assert_allclose(called_v, inline_v, atol=1e-12)
        data = robot.model.createData()
        pin.forwardKinematics(robot.model, data, robot.configuration(angles))
        placements = np.array([data.oMi[j].homogeneous for j in limits.cover_joints])
        numeric = limits.clearances(placements)[len(limits.sphere_radius) :]
        assert min(flat_v.min(initial=np.inf), inline_v[0].min()) == pytest.approx(numeric.min(), abs=1e-12)
        assert np.sum(inline_v[1]) + np.sum(np.minimum(flat_v, 0.0) ** 2) == pytest.approx(
            squared_violation(numeric[None])[0], rel=1e-12, abs=1e-15
        )
        near += int(inline_v[0].min() < EXACT_BELOW)
    assert near >= 5


@pytest.fixture(scope="module")
def ur5_via_fitted(fitted_ur5):
    base = scenarios.make("ur5-via")
    return dataclasses.replace(base, robot=dataclasses.replace(fitted_ur5, name=base.robot.name))


def test_the_compiled_episode_follows_the_numeric_one_with_a_fitted_cover(ur5_via_fitted, tmp_path):
    scenario = ur5_via_fitted
    controller = controllers.for_scenario(scenario, "uf")
    engine = RolloutEngine(Problem.of(scenario, controller, stop_on_violation=False))
    compiled = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), cache=tmp_path)
    assert len(compiled.limits.groups) > 20
    rng = np.random.default_rng(4)
    manual = scenario.manual_for("uf")
    reasons, worst = set(), []
    for candidate in [manual, *[manual + rng.normal(0.0, 1.5, manual.size) for _ in range(5)]]:
        reference = engine.run(candidate)
        [evaluation] = compiled.evaluate([candidate])
        assert evaluation.feasible == reference.feasible and evaluation.reason == reference.reason
        assert abs(evaluation.fitness - reference.fitness) < 1e-9
        if reference.reason != "diverged":
            assert evaluation.margins["collision"] == pytest.approx(reference.margins["collision"], abs=1e-9)
            assert evaluation.violations["collision"] == pytest.approx(reference.violations["collision"], abs=1e-12)
        reasons.add(reference.reason)
        worst.append(reference.margins["collision"])
    assert min(worst) < EXACT_BELOW  # some group's members were checked one by one


def test_the_gradient_passes_through_the_groups(ur5_via_fitted, tmp_path):
    short = ur5_via_fitted.with_horizon(1.0)
    compiled = CasadiRollout(
        Problem.of(short, controllers.for_scenario(short, "uf"), stop_on_violation=False), cache=tmp_path
    )
    x = short.manual_for("uf") + 0.2
    weights = [10.0] * 4
    loss, grad, _ = value_and_gradient(compiled, x, weights)
    for i in (0, 3):
        step = np.zeros_like(x)
        step[i] = 1e-5
        plus = value_and_gradient(compiled, x + step, weights)[0]
        minus = value_and_gradient(compiled, x - step, weights)[0]
        assert grad[i] == pytest.approx((plus - minus) / 2e-5, rel=1e-4, abs=1e-9)
