"""Optimisers behind one ask/tell interface, and their registry.

``cmaes`` (pycma), ``cmaes-constrained`` (CMA-ES with an augmented Lagrangian of the constraint
margins), ``casadi-gradient`` (L-BFGS on exact gradients of a smooth fitness through the
compiled rollout) and ``nevergrad:<Name>`` (any nevergrad optimiser).
"""

from .base import REGISTRY, GradientOptimizer, Optimizer, Start, default_popsize, losses, register
from .cmaes import CMAES
from .constrained import ConstrainedCMAES
from .gradient import CasadiGradient
from .lookup import make, names, resolve

__all__ = [
    "CMAES",
    "CasadiGradient",
    "REGISTRY",
    "ConstrainedCMAES",
    "GradientOptimizer",
    "Optimizer",
    "Start",
    "losses",
    "default_popsize",
    "make",
    "names",
    "register",
    "resolve",
]
