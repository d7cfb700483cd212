"""Scenarios: the missions we ship, by name, and the Scenario class users build their own with."""

from __future__ import annotations

from . import icub_stand, icub_table, iiwa_ball, jaco_wall, kuka_table, panda_shelf, talos_table, ur5_via  # noqa: F401  (register the missions)
from .base import Scenario
from .registry import REGISTRY, make, names, register

__all__ = ["REGISTRY", "Scenario", "make", "names", "register"]
