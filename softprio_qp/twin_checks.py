"""mypy holds both twins of a step to :class:`~softprio_qp.twins.StepKinematics`, and the
controllers to the protocol the engines read (:class:`~softprio_qp.control_law.ControlLaw`):
nothing runs here, the functions below are what the type checker reads."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .control_law import CarriesState, ControlLaw
from .controllers import Compensated, Controller
from .kinematics import Kinematics
from .symbolic import SymbolicKinematics
from .twins import StepKinematics


def numeric_twin(kin: Kinematics) -> StepKinematics[np.ndarray]:
    """The numeric step, as a step of NumPy arrays."""
    return kin


def symbolic_twin(skin: SymbolicKinematics) -> StepKinematics[ca.SX]:
    """The symbolic step, as a step of CasADi ``SX``."""
    return skin


def control_law(controller: Controller) -> ControlLaw:
    """A controller, as the engines see it."""
    return controller


def carries_state(controller: Compensated) -> CarriesState:
    """A controller with a disturbance observer, as the compiled step sees its carried state."""
    return controller
