"""The joint-limit bounds on ``qdd``: what the held parabola of each bound does over the
look-ahead window, checked by sampling the parabola itself (not the bound's formula)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from softprio_qp import ConfigurationError, Kinematics, robots
from softprio_qp.controllers.bounds import AccelerationBounds
from softprio_qp.controllers.qp import QPOptions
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
    sym = SymbolicRobot(arm)
    theta, qd = ca.SX.sym("theta", sym.n_config), ca.SX.sym("qd", arm.nv)
    bounds = AccelerationBounds(arm, DT, HORIZON, margin=MARGIN, path=True)
    skin = SymbolicKinematics(sym, theta, qd)
    function = ca.Function("bounds", [theta, qd], skin.substitute(list(bounds.symbolic(skin))))
    for _ in range(10):
        angles, speeds = _near_the_lower_stops(arm, rng)
        speeds *= rng.choice([-1.0, 1.0], arm.nv)  # towards and away from the stops
        kin = Kinematics(arm)
        kin.update(arm.configuration(angles), speeds)
        lo, hi = bounds(kin)
        lo_s, hi_s = (np.asarray(v).ravel() for v in function(angles, speeds))
        np.testing.assert_allclose(lo_s, lo, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(hi_s, hi, rtol=1e-12, atol=1e-9)


def test_the_joint_bound_option_is_checked():
    assert QPOptions(joint_bound="path").joint_bound == "path"
    with pytest.raises(ConfigurationError, match="joint_bound"):
        QPOptions(joint_bound="stop")
