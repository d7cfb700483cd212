"""Simulators sharing one step API. The Pinocchio integrator is the fast default."""

from .base import Simulator
from .pinocchio_sim import PinocchioSimulator

__all__ = ["PinocchioSimulator", "Simulator"]
