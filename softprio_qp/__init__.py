"""softprio_qp: learn the soft task priorities of multi-task controllers for redundant robots.

The names below are imported on first use (PEP 562), so ``import softprio_qp`` and the
``softprio`` command's ``--help`` stay fast; ``softprio_qp.learn`` and ``softprio_qp.rollout``
are the functions, as they always were (their modules are ``softprio_qp.learn`` and
``softprio_qp.rollout`` in ``sys.modules``).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

from .version import __version__

#: Public name -> the module (relative to the package) that defines it.
_EXPORTS = {
    "CONSTRAINTS": "fitness",
    "REASONS": "fitness",
    "Fitness": "fitness",
    "ReachingFitness": "fitness",
    "ViaPointFitness": "fitness",
    "ConfigurationError": "errors",
    "InvalidParametersError": "errors",
    "ShapeError": "errors",
    "SimulationDiverged": "errors",
    "SoftPrioError": "errors",
    "UnknownNameError": "errors",
    "Kinematics": "kinematics",
    "Box": "obstacles",
    "HalfSpace": "obstacles",
    "MovingSphere": "obstacles",
    "Obstacle": "obstacles",
    "ConstantPriorities": "priorities",
    "Priorities": "priorities",
    "RBFPriorities": "priorities",
    "logit": "priorities",
    "Evaluation": "records",
    "Rollout": "records",
    "GenerationReport": "records",
    "LearnResult": "records",
    "RestartsResult": "records",
    "Robot": "robots",
    "from_urdf": "robots",
    "RolloutEngine": "rollout",
    "rollout": "rollout",
    "Scenario": "scenarios",
    "FramePoseTask": "tasks",
    "FrameOrientationTask": "tasks",
    "FramePositionTask": "tasks",
    "PostureTask": "tasks",
    "RepellerTask": "tasks",
    "Task": "tasks",
    "TaskTerms": "tasks",
    "GazeTask": "tasks",
    "JointTask": "tasks",
    "ContextSpace": "contexts",
    "ContextLearning": "contexts",
    "evaluate_contexts": "evaluation",
    "learn": "learn",
    "Problem": "problem",
    "Policy": "policy",
    "Search": "run_config",
    "Execution": "run_config",
    "Keep": "run_config",
    "TwinTask": "tasks",
    "TaskError": "tasks",
    "learn_restarts": "restarts",
    "learn_per_context": "restarts",
}
#: Subpackages reachable as attributes (``softprio_qp.controllers``) without an import statement.
_SUBPACKAGES = ("controllers", "optimizers", "robots", "scenarios")
#: Functions named like the module that defines them: the import system's binding of the
#: submodule on the package must not replace the function.
_SHADOWED = frozenset({"learn", "rollout"})

__all__ = sorted(["__version__", *_EXPORTS, *_SUBPACKAGES])


def __getattr__(name: str) -> Any:
    if name in _SUBPACKAGES:
        value: Any = importlib.import_module(f".{name}", __name__)
    elif name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


class _Package(types.ModuleType):
    def __setattr__(self, name: str, value: Any) -> None:
        if name in _SHADOWED and isinstance(value, types.ModuleType):
            return  # `import softprio_qp.learn` binding the module: keep the function
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package

if TYPE_CHECKING:  # what the names are, for type checkers and editors
    from . import controllers, optimizers, robots, scenarios
    from .contexts import ContextLearning, ContextSpace
    from .errors import (
        ConfigurationError,
        InvalidParametersError,
        ShapeError,
        SimulationDiverged,
        SoftPrioError,
        UnknownNameError,
    )
    from .evaluation import evaluate_contexts
    from .fitness import CONSTRAINTS, REASONS, Fitness, ReachingFitness, ViaPointFitness
    from .kinematics import Kinematics
    from .learn import learn
    from .obstacles import Box, HalfSpace, MovingSphere, Obstacle
    from .policy import Policy
    from .priorities import ConstantPriorities, Priorities, RBFPriorities, logit
    from .problem import Problem
    from .records import Evaluation, GenerationReport, LearnResult, RestartsResult, Rollout
    from .restarts import learn_per_context, learn_restarts
    from .robots import Robot, from_urdf
    from .rollout import RolloutEngine, rollout
    from .run_config import Execution, Keep, Search
    from .scenarios import Scenario
    from .tasks import (
        FrameOrientationTask,
        FramePoseTask,
        FramePositionTask,
        GazeTask,
        JointTask,
        PostureTask,
        RepellerTask,
        Task,
        TaskError,
        TaskTerms,
        TwinTask,
    )
