"""Simulators sharing one step API. The Pinocchio integrator is the fast default."""

from .base import Simulator
from .contact_sim import ContactSimulator
from .pinocchio_sim import PinocchioSimulator

__all__ = ["ContactSimulator", "PinocchioSimulator", "Simulator"]
