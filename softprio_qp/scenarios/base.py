"""Scenario: a mission a user builds in Python (robot, tasks, obstacles, fitness, horizon)."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..contacts import Contact
from ..contexts import ContextSpace
from ..errors import ConfigurationError, ShapeError, float_array
from ..fitness import CONSTRAINTS, Fitness
from ..obstacles import Obstacle
from ..plant import Plant
from ..priorities import Priorities, RBFPriorities
from ..robots import Robot
from ..tasks import Task

#: The most control steps a horizon may hold (a day at 100 Hz is 8.6e6).
MAX_STEPS = 10_000_000


def check_timing(horizon: float, dt: float) -> None:
    """Refuse a horizon and control period that are not finite, ``0 < dt <= horizon``, or hold more
    than :data:`MAX_STEPS` steps."""
    if not (0.0 < dt < np.inf and 0.0 < horizon < np.inf and dt <= horizon):
        raise ConfigurationError(f"need 0 < dt <= horizon, both finite [s], got dt={dt}, horizon={horizon}")
    if horizon / dt > MAX_STEPS:
        raise ConfigurationError(f"a horizon of {horizon} s at dt = {dt} s holds more than {MAX_STEPS} control steps")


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
        contexts: The goals, obstacle poses or starts the mission may vary over, and its
            held-out set (:mod:`softprio_qp.contexts`), or ``None``.
        self_collision: Pairs of covered link names whose covers must not overlap (checked as
            part of the ``collision`` constraint).
        fitness_frames: Frames whose positions the fitness reads after the end effector's (a
            two-handed mission: the other hand); the fitness then sees (T, 3 (1 + k)) positions.
        reach_tolerance: The mission's success test: a feasible episode whose end effector ends
            within this distance of its goal [m] accomplished it.
        plant: How the simulated robot and loop differ from the model the controllers use
            (:class:`~softprio_qp.plant.Plant`: inertias, armature, friction, delay, torque
            noise), or ``None``: they are the model.
        dynamics: The plants the mission may meet (a :class:`~softprio_qp.contexts.ContextSpace`
            whose variants set :attr:`plant`, e.g. :func:`~softprio_qp.contexts.dynamics_space`),
            or ``None``. Learn over it with ``ContextLearning(space="dynamics")`` (or ``"both"``
            with :attr:`contexts`).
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
    contexts: ContextSpace | None = None
    self_collision: Sequence[tuple[str, str]] = ()
    fitness_frames: Sequence[str] = ()
    reach_tolerance: float = 0.02
    plant: Plant | None = None
    dynamics: ContextSpace | None = None
    contacts: Sequence[Contact] = ()

    def __post_init__(self) -> None:
        robot = self.robot
        if not self.tasks:
            raise ConfigurationError(f"scenario {self.name!r} has no task")
        self.tasks = list(self.tasks)
        bad = [o for o in self.obstacles if not isinstance(o, Obstacle)]
        if bad:
            raise ConfigurationError(
                f"scenario {self.name!r}: obstacles must be Obstacle objects (Box, HalfSpace, MovingSphere, ...), "
                f"got {bad[0]!r}"
            )
        for task in self.tasks:
            task.bind(robot)
        q0 = float_array(self.q0, f"{self.name}: q0").reshape(-1)
        if q0.size == robot.nv and robot.nq != robot.nv:
            q0 = robot.configuration(q0)
        self.q0 = robot.check_configuration(q0, f"scenario {self.name!r}: q0")
        qd0 = np.zeros(robot.nv) if self.qd0 is None else float_array(self.qd0, f"{self.name}: qd0").reshape(-1)
        if qd0.shape != (robot.nv,):
            raise ShapeError(f"scenario {self.name!r}: qd0 must have nv = {robot.nv} entries, got {qd0.size}")
        self.qd0 = qd0
        self.end_effector_id = robot.frame_id(self.end_effector)
        self.fitness_frames = tuple(self.fitness_frames)
        self.fitness_frame_ids = [robot.frame_id(f) for f in self.fitness_frames]
        goal = getattr(self.fitness, "goal", None)
        if goal is not None and np.size(goal) != 3 * (1 + len(self.fitness_frames)):
            raise ShapeError(
                f"scenario {self.name!r}: the fitness goal has {np.size(goal)} entries; it needs 3 per point it "
                f"reads: the end effector and {len(self.fitness_frames)} fitness frame(s)"
            )
        unknown = [c for c in self.constraints if c not in CONSTRAINTS]
        if unknown:
            raise ConfigurationError(f"unknown constraints {unknown}; choose from {', '.join(CONSTRAINTS)}")
        self.constraints = tuple(self.constraints)
        self.self_collision = [(str(pair[0]), str(pair[1])) for pair in self.self_collision]
        links = [c.link for c in robot.cover.capsules]
        for pair in self.self_collision:
            if any(name not in links for name in pair):
                raise ConfigurationError(
                    f"scenario {self.name!r}: self_collision pair {pair} must name two covered links of "
                    f"{robot.name}: {', '.join(links)}"
                )
        if not (np.isfinite(self.reach_tolerance) and self.reach_tolerance > 0.0):
            raise ConfigurationError(f"reach_tolerance must be a positive distance [m], got {self.reach_tolerance}")
        check_timing(self.horizon, self.dt)
        if self.plant is not None:
            if not isinstance(self.plant, Plant):
                raise ConfigurationError(f"scenario {self.name!r}: plant must be a Plant (Plant.of(robot, ...))")
            self.plant.check(robot)
        self.contacts = _resolved_contacts(self.name, robot, self.contacts)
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

    @property
    def goal_points(self) -> np.ndarray | None:
        """The fitness' goal as points (k, 3) [m] — the end effector's first, then one per
        ``fitness_frames`` entry — or ``None`` when the fitness has no goal."""
        goal = getattr(self.fitness, "goal", None)
        return None if goal is None else np.asarray(goal, dtype=float).reshape(-1, 3)

    @property
    def via_points(self) -> np.ndarray:
        """The points the end effector must pass on the way, in order (k, 3) [m]; (0, 3) when
        the fitness has none."""
        return np.asarray(getattr(self.fitness, "via", np.zeros((0, 3))), dtype=float).reshape(-1, 3)

    def miss(self, end_effector: np.ndarray) -> float:
        """Distance of the end effector's last position (of a path (T, 3)) to its goal [m]
        (``nan`` when the fitness has no goal)."""
        goals = self.goal_points
        return float("nan") if goals is None else float(np.linalg.norm(np.asarray(end_effector)[-1, :3] - goals[0]))

    def reached(self, feasible: bool, end_effector: np.ndarray) -> bool:
        """The success test: feasible, the end effector ends within :attr:`reach_tolerance` of its
        goal, and the path did what the fitness asks on the way (its via points, in order)."""
        path = np.asarray(end_effector)
        return bool(feasible) and self.miss(path) <= self.reach_tolerance and self.fitness.completed(path[1:])

    def manual_for(self, controller: str, n_params: int | None = None) -> np.ndarray | None:
        """The hand-tuned parameters for ``controller`` (``None`` when the scenario has none).

        Raises:
            ConfigurationError: When ``n_params`` is given and the manual profile has another
                length (the controller's options or the scenario's basis changed the number of
                parameters): naming both lengths, never a silent random start.
        """
        manual = self.manual_params
        if isinstance(manual, dict):
            manual = manual.get(controller)
        if manual is None:
            return None
        if n_params is not None and len(manual) != n_params:
            raise ConfigurationError(
                f"scenario {self.name!r}: the manual profile for controller {controller!r} has {len(manual)} "
                f"parameters, but the controller as configured takes {n_params}; give it a manual profile of "
                f"{n_params} (manual_params={{{controller!r}: ...}}) or start at random (init='random')"
            )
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
        if isinstance(horizon, bool) or not isinstance(horizon, (int, float, np.integer, np.floating)):
            raise ConfigurationError(f"horizon must be a number of seconds, got {horizon!r}")
        other.horizon = float(horizon)
        check_timing(other.horizon, other.dt)
        return other

    def summary(self) -> dict[str, Any]:
        """A JSON-friendly description of the mission."""
        summary = {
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
            "reach_tolerance": self.reach_tolerance,
        }
        if self.contexts is not None:
            summary["contexts"] = self.contexts.as_dict()
        if self.dynamics is not None:
            summary["dynamics"] = self.dynamics.as_dict()
        if self.plant is not None:
            summary["plant"] = self.plant.as_dict()
        if self.fitness_frames:
            summary["fitness_frames"] = list(self.fitness_frames)
        if self.self_collision:
            summary["self_collision"] = [list(p) for p in self.self_collision]
        return summary


def _resolved_contacts(name: str, robot: Robot, contacts: Sequence[Any]) -> tuple[Contact, ...]:
    """The scenario's contacts, each checked and resolved on ``robot``.

    Raises:
        ConfigurationError: On something that is not a contact, or two on one frame.
    """
    from ..contacts import PointContact, SoleContact

    bad = [c for c in contacts if not isinstance(c, (SoleContact, PointContact))]
    if bad:
        raise ConfigurationError(f"scenario {name!r}: contacts must be SoleContact or PointContact, got {bad[0]!r}")
    frames = [c.frame for c in contacts]
    if len(set(frames)) != len(frames):
        raise ConfigurationError(f"scenario {name!r}: two contacts on one frame ({frames})")
    return tuple(c.resolved(robot) for c in contacts)
