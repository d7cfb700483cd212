"""softprio_qp: learn the soft task priorities of multi-task controllers for redundant robots."""

from . import controllers, robots, scenarios
from .errors import (
    ConfigurationError,
    InvalidParametersError,
    ShapeError,
    SimulationDiverged,
    SoftPrioError,
    UnknownNameError,
)
from .fitness import CONSTRAINTS, REASONS, Fitness, ReachingFitness
from .kinematics import Kinematics
from .obstacles import Box, HalfSpace, Obstacle
from .priorities import ConstantPriorities, Priorities, RBFPriorities, logit
from .records import Evaluation, Rollout
from .robots import Robot, from_urdf
from .rollout import RolloutEngine, rollout
from .scenarios import Scenario
from .tasks import FramePoseTask, FramePositionTask, PostureTask, Task, TaskTerms
from .version import __version__

__all__ = [
    "__version__",
    "CONSTRAINTS",
    "REASONS",
    "Box",
    "ConfigurationError",
    "ConstantPriorities",
    "Evaluation",
    "Fitness",
    "FramePoseTask",
    "FramePositionTask",
    "HalfSpace",
    "InvalidParametersError",
    "Kinematics",
    "Obstacle",
    "PostureTask",
    "Priorities",
    "RBFPriorities",
    "ReachingFitness",
    "Robot",
    "Rollout",
    "RolloutEngine",
    "Scenario",
    "ShapeError",
    "SimulationDiverged",
    "SoftPrioError",
    "Task",
    "TaskTerms",
    "UnknownNameError",
    "controllers",
    "from_urdf",
    "logit",
    "robots",
    "rollout",
    "scenarios",
]

from . import optimizers  # noqa: E402
from .learn import learn  # noqa: E402
from .records import GenerationReport, LearnResult, RestartsResult  # noqa: E402
from .restarts import learn_restarts  # noqa: E402

__all__ += ["GenerationReport", "LearnResult", "RestartsResult", "learn", "learn_restarts", "optimizers"]
