"""Controllers behind one interface, and their registry.

>>> from softprio_qp import controllers
>>> ctrl = controllers.make("uf", metric="operational-space", lam=100.0)
"""

from .base import REGISTRY, Controller, Torques, as_torques, names, register
from .compensated import Compensated
from .factory import ControllerOptionsError, for_scenario, make
from .ghc import GHCController
from .hqp import HQPController
from .projectors import generalized_projectors, pair_priority_matrix
from .uf import UFController
from .uf_qp import UFQPController

__all__ = [
    "REGISTRY",
    "Compensated",
    "Controller",
    "ControllerOptionsError",
    "GHCController",
    "HQPController",
    "Torques",
    "UFController",
    "UFQPController",
    "as_torques",
    "for_scenario",
    "generalized_projectors",
    "make",
    "names",
    "pair_priority_matrix",
    "register",
]
