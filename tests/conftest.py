"""Shared fixtures: robots and scenarios are built once per test session."""

from __future__ import annotations

import numpy as np
import pytest

from softprio_qp import robots, scenarios


@pytest.fixture(scope="session")
def jaco() -> robots.Robot:
    return robots.load("jaco")


@pytest.fixture(scope="session")
def jaco_wall() -> scenarios.Scenario:
    return scenarios.make("jaco-wall")


@pytest.fixture(scope="session")
def kuka_table() -> scenarios.Scenario:
    return scenarios.make("kuka-table")


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def random_state(robot: robots.Robot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A configuration inside the joint limits and a random velocity."""
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    q = robot.configuration(rng.uniform(lo, hi))
    return q, rng.normal(0.0, 1.0, robot.nv)
