"""Scenario: a mission a user builds in Python (robot, tasks, obstacles, fitness, horizon)."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigurationError, ShapeError
from ..fitness import CONSTRAINTS, Fitness
from ..obstacles import Obstacle
from ..priorities import Priorities, RBFPriorities
from ..robots import Robot
from ..tasks import Task


@dataclass(eq=False)
class Scenario:
    """A mission for learning soft priorities.

    Build one directly; :meth:`priorities_for` gives the weight functions a controller needs.

    Attributes:
        name: Label used in result files.
        robot: The robot.
        tasks: Elementary tasks; bound to ``robot`` on construction.
        q0: Initial configuration, shape (nq,) (or joint angles, shape (nv,)).
        fitness: Mission fitness.
        end_effector: Frame whose path the fitness and the plots use.
        horizon: Duration ``T`` [s].
        dt: Control period [s].
        qd0: Initial joint velocities, shape (nv,) [rad/s]; zero by default.
        obstacles: Obstacles the link covers must not penetrate.
        constraints: Enforced constraints (a violation gives fitness -1), a subset of
            :data:`~softprio_qp.fitness.CONSTRAINTS`.
        n_basis: RBFs per priority profile.
        manual_params: Hand-tuned priority parameters, or ``None``: one vector (for every
            controller whose parameter count fits it) or one per controller name.
        controller_options: Per controller name, the options this mission is tuned for
            (e.g. ``{"uf": {"metric": "operational-space", "lam": 100}}``).
        substeps: Integration substeps per control period.
        joint_damping: Viscous joint friction of the simulated arm, scalar or (nv,)
            [N.m.s/rad]; unknown to the controllers.
        description: What the mission is, and how its constants were chosen.
    """

    name: str
    robot: Robot
    tasks: Sequence[Task]
    q0: np.ndarray
    fitness: Fitness
    end_effector: str
    horizon: float = 20.0
    dt: float = 0.01
    qd0: np.ndarray | None = None
    obstacles: Sequence[Obstacle] = ()
    constraints: Sequence[str] = ("collision", "joint-limit", "torque-limit")
    n_basis: int = 5
    manual_params: np.ndarray | dict[str, np.ndarray] | None = None
    controller_options: dict[str, dict[str, Any]] = field(default_factory=dict)
    substeps: int = 1
    joint_damping: float | Sequence[float] | np.ndarray = 0.0
    description: str = ""

    def __post_init__(self) -> None:
        robot = self.robot
        if not self.tasks:
            raise ConfigurationError(f"scenario {self.name!r} has no task")
        self.tasks = list(self.tasks)
        for task in self.tasks:
            task.bind(robot)
        q0 = np.asarray(self.q0, dtype=float).reshape(-1)
        if q0.size == robot.nv and robot.nq != robot.nv:
            q0 = robot.configuration(q0)
        self.q0 = robot.check_configuration(q0, f"scenario {self.name!r}: q0")
        qd0 = np.zeros(robot.nv) if self.qd0 is None else np.asarray(self.qd0, dtype=float).reshape(-1)
        if qd0.shape != (robot.nv,):
            raise ShapeError(f"scenario {self.name!r}: qd0 must have nv = {robot.nv} entries, got {qd0.size}")
        self.qd0 = qd0
        self.end_effector_id = robot.frame_id(self.end_effector)
        unknown = [c for c in self.constraints if c not in CONSTRAINTS]
        if unknown:
            raise ConfigurationError(f"unknown constraints {unknown}; choose from {', '.join(CONSTRAINTS)}")
        self.constraints = tuple(self.constraints)
        if not (self.horizon > 0.0 and self.dt > 0.0 and self.dt <= self.horizon):
            raise ConfigurationError(f"need 0 < dt <= horizon, got dt={self.dt}, horizon={self.horizon}")
        if isinstance(self.manual_params, dict):
            self.manual_params = {k: np.asarray(v, dtype=float) for k, v in self.manual_params.items()}
        elif self.manual_params is not None:
            self.manual_params = np.asarray(self.manual_params, dtype=float)

    @property
    def n_steps(self) -> int:
        """Number of control steps ``T / dt``."""
        return int(round(self.horizon / self.dt))

    @property
    def times(self) -> np.ndarray:
        """Times of the control steps, shape (n_steps,) [s]."""
        return np.arange(self.n_steps) * self.dt

    def manual_for(self, controller: str, n_params: int | None = None) -> np.ndarray | None:
        """The hand-tuned parameters for ``controller`` (``None`` when there are none that fit)."""
        manual = self.manual_params
        if isinstance(manual, dict):
            manual = manual.get(controller)
        if manual is None or (n_params is not None and len(manual) != n_params):
            return None
        return np.asarray(manual, dtype=float)

    def priorities_for(self, n_profiles: int) -> Priorities:
        """RBF weight functions (eq. 9) with ``n_profiles`` profiles over this horizon."""
        return RBFPriorities(n_profiles, self.n_basis, self.horizon)

    def with_horizon(self, horizon: float) -> Scenario:
        """A copy with another horizon [s] (shorter runs for tests and smoke checks).

        The priority profiles keep their parameter count, spread over the new horizon; the
        fitness keeps its scales.
        """
        other = copy.copy(self)
        other.tasks = copy.deepcopy(list(self.tasks))
        other.horizon = float(horizon)
        if not (other.dt <= other.horizon):
            raise ConfigurationError(f"horizon must be at least dt = {other.dt} s, got {horizon}")
        return other

    def summary(self) -> dict[str, Any]:
        """A JSON-friendly description of the mission."""
        return {
            "name": self.name,
            "robot": self.robot.name,
            "tasks": [t.name for t in self.tasks],
            "horizon": self.horizon,
            "dt": self.dt,
            "n_steps": self.n_steps,
            "obstacles": [o.as_dict() for o in self.obstacles],
            "constraints": list(self.constraints),
            "fitness": self.fitness.as_dict(),
            "n_basis": self.n_basis,
        }
