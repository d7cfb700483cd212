"""The joint-limit bounds on ``qdd``: what the held parabola of each bound does over the
look-ahead window, checked by sampling the parabola itself (not the bound's formula)."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from softprio_qp import ConfigurationError, Kinematics, Problem, RolloutEngine, controllers, robots, scenarios
from softprio_qp.controllers.bounds import AccelerationBounds
from softprio_qp.controllers.qp import QPOptions
from softprio_qp.plant import Plant
from softprio_qp.symbolic import SymbolicKinematics, SymbolicRobot

DT, HORIZON, MARGIN = 0.01, 10, 0.01


@pytest.fixture(scope="module")
def arm():
    return robots.load("jaco")


def _near_the_lower_stops(robot, rng):
    """A state with every bounded joint just inside its lower margin, moving towards it (the
    continuous joints, which have no stop, at 0)."""
    angles = np.where(robot.bounded, robot.lower + MARGIN, 0.0) + rng.uniform(0.0, 0.03, robot.nv)
    speeds = -rng.uniform(0.0, 3.0, robot.nv)
    return angles, speeds


def _lowest_point(q, qd, qdd, h):
    """The lowest point of ``q + qd t + qdd t^2 / 2`` over ``t`` in ``[0, h]``, by sampling."""
    t = np.linspace(0.0, h, 2001)[:, None]
    return (q + qd * t + 0.5 * qdd * t**2).min(axis=0)


def _bounds(robot, angles, speeds, path):
    kin = Kinematics(robot)
    kin.update(robot.configuration(angles), speeds)
    bounds = AccelerationBounds(robot, DT, HORIZON, velocity=False, margin=MARGIN, path=path)
    return bounds, kin, bounds(kin)


def _symbolic_twin(robot, symbolic):
    """``symbolic(skin) -> (lo, hi)`` as a function of the state: ``twin(angles, speeds)``."""
    sym = SymbolicRobot(robot)
    theta, qd = ca.SX.sym("theta", sym.n_config), ca.SX.sym("qd", robot.nv)
    skin = SymbolicKinematics(sym, theta, qd)
    function = ca.Function("bounds", [theta, qd], skin.substitute(list(symbolic(skin))))
    return lambda angles, speeds: [np.asarray(v).ravel() for v in function(angles, speeds)]


def _same_bounds(got, expected):
    for side, reference in zip(got, expected, strict=True):
        np.testing.assert_allclose(side, reference, rtol=1e-12, atol=1e-9)


def test_the_path_bound_keeps_every_point_of_the_look_ahead_inside_the_margin(arm):
    rng = np.random.default_rng(0)
    h = HORIZON * DT
    bounded = arm.bounded
    for _ in range(20):
        angles, speeds = _near_the_lower_stops(arm, rng)
        _, _, (lo, hi) = _bounds(arm, angles, speeds, path=True)
        lo, hi = lo[bounded], hi[bounded]
        for qdd in (lo, lo + rng.uniform(0.0, 1.0, len(lo)) * (np.minimum(hi, lo + 50.0) - lo)):
            lowest = _lowest_point(angles[bounded], speeds[bounded], qdd, h)
            assert np.all(lowest >= arm.lower[bounded] + MARGIN - 1e-9)


def test_the_end_bound_lets_the_parabola_dip_past_the_margin_and_the_path_bound_is_tight(arm):
    """The default bound holds only the window's end: at its own least acceleration a joint
    braking towards its stop turns back past the margin; the path bound's least acceleration
    turns it exactly on the margin (its parabola touches it, to the sampling's resolution)."""
    rng = np.random.default_rng(1)
    h = HORIZON * DT
    angles, speeds = _near_the_lower_stops(arm, rng)
    j = int(np.flatnonzero(arm.bounded)[0])
    angles[j], speeds[j] = arm.lower[j] + MARGIN + 0.005, -1.0  # 5 mm inside, 1 rad/s towards it
    _, _, (lo_end, _) = _bounds(arm, angles, speeds, path=False)
    _, _, (lo_path, _) = _bounds(arm, angles, speeds, path=True)
    limit = arm.lower[j] + MARGIN
    assert _lowest_point(angles[j], speeds[j], lo_end[j], h)[0] < limit - 1e-3  # dips 1 mm and more past it
    assert _lowest_point(angles[j], speeds[j], lo_path[j], h)[0] == pytest.approx(limit, abs=1e-7)
    assert lo_path[j] == pytest.approx(speeds[j] ** 2 / (2 * 0.005))


def test_the_two_bounds_agree_where_the_turning_point_is_beyond_the_window(arm):
    rng = np.random.default_rng(2)
    middle = np.zeros(arm.nv)
    middle[arm.bounded] = 0.5 * (arm.lower[arm.bounded] + arm.upper[arm.bounded])
    angles = middle + rng.uniform(-0.1, 0.1, arm.nv)  # far from the stops
    speeds = rng.uniform(-0.5, 0.5, arm.nv)
    _, _, end = _bounds(arm, angles, speeds, path=False)
    _, _, path = _bounds(arm, angles, speeds, path=True)
    np.testing.assert_array_equal(end[0], path[0])
    np.testing.assert_array_equal(end[1], path[1])


def test_the_symbolic_path_bound_is_the_numeric_one(arm):
    rng = np.random.default_rng(3)
    bounds = AccelerationBounds(arm, DT, HORIZON, margin=MARGIN, path=True)
    twin = _symbolic_twin(arm, bounds.symbolic)
    for _ in range(10):
        angles, speeds = _near_the_lower_stops(arm, rng)
        speeds *= rng.choice([-1.0, 1.0], arm.nv)  # towards and away from the stops
        kin = Kinematics(arm)
        kin.update(arm.configuration(angles), speeds)
        _same_bounds(twin(angles, speeds), bounds(kin))


def test_the_joint_bound_option_is_checked():
    assert QPOptions(joint_bound="path").joint_bound == "path"
    with pytest.raises(ConfigurationError, match="joint_bound"):
        QPOptions(joint_bound="stop")


def test_the_velocity_horizon_option_is_checked():
    assert QPOptions(velocity_horizon=3).velocity_horizon == 3
    for bad in (0, 2.5, -1):
        with pytest.raises(ConfigurationError, match="velocity_horizon"):
            QPOptions(velocity_horizon=bad)


def _speed_on_its_bound(robot, n, delay, steps):
    """A joint driven at its speed limit through the velocity bound on a plant ``delay`` periods
    late: the first joint asks for far more acceleration than the bound allows, so every
    applied ``qdd`` is the bound computed ``delay`` periods before. The speeds' distances to the
    limit, one per period."""
    bounds = AccelerationBounds(robot, DT, HORIZON, position=False, velocity_horizon=n)
    kin = Kinematics(robot)
    vmax = robot.velocity_limit[0]
    qd = np.zeros(robot.nv)
    qd[0] = vmax - 0.5
    queue = [0.0] * delay  # the accelerations on their way to the plant
    gaps = []
    for _ in range(steps):
        kin.update(robot.configuration(np.zeros(robot.nv)), qd)
        queue.append(min(1e12, bounds(kin)[1][0]))  # the controller wants more than any bound gives
        qd = qd.copy()
        qd[0] += DT * queue.pop(0)
        gaps.append(qd[0] - vmax)
    return np.array(gaps)


@pytest.mark.parametrize("n, delay", [(1, 2), (2, 2), (3, 2), (3, 3)])
def test_the_velocity_bound_on_a_late_plant_moves_as_the_roots_say(arm, n, delay):
    """The speed's distance to its limit shrinks or grows by the largest modulus of the roots of
    ``z^(d+1) - z^d + 1/n`` a period (the class text's figures): the dead-beat bound (``n = 1``)
    grows an oscillation on a plant two periods late, ``n >= 2`` damps it."""
    gaps = _speed_on_its_bound(arm, n, delay, steps=120)
    rate = (np.abs(gaps[60:]).max() / np.abs(gaps[:60]).max()) ** (1.0 / 60.0)
    modulus = max(abs(np.roots([1.0, -1.0, *([0.0] * (delay - 1)), 1.0 / n])))
    assert rate == pytest.approx(modulus, rel=0.03)
    assert (modulus > 1.0) == (n == 1)


@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_a_speed_below_its_limit_never_crosses_it_on_a_plant_on_time(arm, n):
    gaps = _speed_on_its_bound(arm, n, delay=0, steps=60)
    assert np.all(gaps <= 1e-12)
    assert gaps[-1] > -1e-3  # and gets there: within 1 mrad/s of the limit after 60 periods


def test_the_symbolic_velocity_bound_takes_its_horizon(arm):
    rng = np.random.default_rng(4)
    bounds = AccelerationBounds(arm, DT, HORIZON, margin=MARGIN, velocity_horizon=3)
    twin = _symbolic_twin(arm, bounds.symbolic)
    one_period = AccelerationBounds(arm, DT, HORIZON, margin=MARGIN, position=False)
    for _ in range(10):
        angles = rng.uniform(-0.5, 0.5, arm.nv)
        speeds = rng.uniform(-1.0, 1.0, arm.nv) * arm.velocity_limit
        kin = Kinematics(arm)
        kin.update(arm.configuration(angles), speeds)
        _same_bounds(twin(angles, speeds), bounds(kin))
        velocity_only = AccelerationBounds(arm, DT, HORIZON, position=False, velocity_horizon=3)(kin)
        np.testing.assert_allclose(velocity_only[1], one_period(kin)[1] / 3.0, rtol=1e-12)


def test_on_a_plant_two_periods_late_the_dead_beat_bound_fails_where_three_periods_hold():
    """jaco-wall's manual ``hqp`` on a plant applying each torque two periods late: with the
    dead-beat velocity bound a joint swings across its speed limit (more than 0.5 rad/s past it;
    jaco-wall does not enforce speeds, so the episode goes on), and with the observer the
    swings grow until the limits conflict; with ``velocity_horizon=3`` no speed passes its limit
    and the compensated hand ends within 2 cm of the goal."""
    scenario = scenarios.make("jaco-wall")
    late = dataclasses.replace(scenario, plant=Plant.of(scenario.robot, delay=2))

    def run(n: int, gain: float):
        options = {"velocity_horizon": n, **({"observer_gain": gain} if gain else {})}
        return RolloutEngine(Problem.of(late, "hqp", controller_options=options)).run("manual")

    assert run(1, 0.0).margins["velocity-limit"] < -0.5
    assert run(3, 0.0).margins["velocity-limit"] >= 0.0
    swinging, held = run(1, 10.0), run(3, 10.0)
    assert not swinging.feasible and swinging.reason == "qp-failed" and "limits conflict" in swinging.message
    assert held.feasible and scenario.reached(held.feasible, held.end_effector)
    assert held.margins["velocity-limit"] >= 0.0


@pytest.mark.parametrize("name", ["uf-qp", "ghc", "hqp"])
def test_every_qp_controller_bounds_both_forms_with_the_velocity_horizon(name):
    """The option reaches the bounds each QP controller solves with, numeric and symbolic."""
    rng = np.random.default_rng(6)
    scenario = scenarios.make("jaco-wall")
    arm = scenario.robot
    controller = controllers.make(name, velocity_horizon=3)
    controller.reset(arm, scenario.tasks, DT)
    twin = _symbolic_twin(arm, controller.symbolic_bounds)
    reference = AccelerationBounds(arm, DT, controller.horizon, velocity_horizon=3)
    for _ in range(5):
        angles, speeds = rng.uniform(-0.5, 0.5, arm.nv), rng.uniform(-1.0, 1.0, arm.nv) * arm.velocity_limit
        kin = Kinematics(arm)
        kin.update(arm.configuration(angles), speeds)
        _same_bounds(controller._bounds(kin), reference(kin))
        _same_bounds(twin(angles, speeds), reference(kin))
