"""Optimisers behind one ask/tell interface, and their registry.

``cmaes`` (pycma), ``cmaes-constrained`` (CMA-ES with an augmented Lagrangian of the constraint
margins), ``cmaes-1p1-constrained`` (the (1+1)-CMA-ES with constrained covariance adaptation of
Arnold & Hansen 2012), ``casadi-gradient`` (L-BFGS on exact gradients of a smooth fitness through the
compiled rollout), ``cmaes+gradient`` (CMA-ES generations, then ``casadi-gradient`` from their
best) and ``nevergrad:<Name>`` (any nevergrad optimiser).
"""

from .base import REGISTRY, GradientOptimizer, Method, Optimizer, Searcher, Start, default_popsize, losses, register
from .cmaes import CMAES
from .constrained import ConstrainedCMAES
from .gradient import CasadiGradient
from .hybrid import CMAESThenGradient, OnePlusOneThenGradient
from .lookup import build, make, names, resolve
from .one_plus_one import OnePlusOneConstrained

__all__ = [
    "CMAES",
    "CMAESThenGradient",
    "CasadiGradient",
    "REGISTRY",
    "ConstrainedCMAES",
    "GradientOptimizer",
    "Method",
    "OnePlusOneConstrained",
    "OnePlusOneThenGradient",
    "Optimizer",
    "Searcher",
    "Start",
    "build",
    "losses",
    "default_popsize",
    "make",
    "names",
    "register",
    "resolve",
]
