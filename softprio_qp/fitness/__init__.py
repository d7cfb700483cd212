"""Mission fitness functions (higher is better, in [-1, 0]) and the constraint names.

A fitness sees the recorded trajectory of a rollout. Constraint violations are not its
business: the rollout sets the fitness to -1 with a reason when an enforced constraint is
violated (paper Sec. III-A), and keeps the value the fitness would have had as
``raw_fitness`` for optimisers that handle constraints themselves.

A fitness the compiled engine can run also has a symbolic form: a few *accumulators* carried
through the episode (updated per state and per torque), and the value computed from them by
the same formula the numeric form uses.
"""

from ..constraints import CONSTRAINTS, REASONS
from .base import Fitness
from .reaching import ReachingFitness
from .via_points import ViaPointFitness

__all__ = ["CONSTRAINTS", "REASONS", "Fitness", "ReachingFitness", "ViaPointFitness"]
