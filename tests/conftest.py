"""Shared fixtures: robots and scenarios are built once per test session; every test runs in a
fresh folder of its own, so what a user ran in the checkout before (``runs/`` of the quick start)
or what another test wrote cannot change its outcome."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from softprio_qp import robots, scenarios
from softprio_qp.testing import random_state  # noqa: F401 - the tests' random states, the public checker's

#: The checkout: tests read the project's own files from here, never from the current folder.
ROOT = Path(__file__).resolve().parent.parent

# the compiled rollouts built at -O1 (the package's default is -O3): about half the compile
# time, which is most of the suite's; the same IEEE arithmetic, so every comparison holds as is
os.environ.setdefault("SOFTPRIO_OPTIMISE", "-O1")


@pytest.fixture(autouse=True)
def _in_a_folder_of_its_own(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run the test in an empty folder (default output folders such as ``runs/`` land there)."""
    monkeypatch.chdir(tmp_path_factory.mktemp("cwd"))


@pytest.fixture(scope="session")
def jaco() -> robots.Robot:
    return robots.load("jaco")


@pytest.fixture(scope="session")
def fitted_ur5() -> robots.Robot:
    """A UR5 loaded from its URDF under its own name, its cover fitted at 9 mm (the fit cached on disk)."""
    return robots.from_urdf(
        robots.example_robot_urdf("ur_description/urdf/ur5_robot.urdf"), name="ur5-fitted",
        package_dirs=[robots.example_robot_data_dir()], armature=0.05, cover_tolerance=0.009,
    )  # fmt: skip


@pytest.fixture(scope="session")
def jaco_wall() -> scenarios.Scenario:
    return scenarios.make("jaco-wall")


@pytest.fixture(scope="session")
def kuka_table() -> scenarios.Scenario:
    return scenarios.make("kuka-table")


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)
