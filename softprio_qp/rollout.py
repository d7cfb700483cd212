"""One episode of a scenario under a controller and priority parameters.

The loop, per control step ``k``::

    kin.update(q, qd)                      # the one dynamics pass (M, chol(M), f, J, Jdot qd)
    stack.update(kin, k)                   # every task writes its rows A_i, b_i
    u = controller.torques(kin, stack, alpha[k])
    q, qd = simulator.step(u, kin)         # reuses chol(M) and f
    constraints, margins, path             # from the next kin.update

``RolloutEngine`` holds the reusable parts (kinematics buffers, simulator, task stack, the
controller) so a learning run builds them once per process.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from .constraints import ConstraintLog, Limits, first_failure
from .controllers import Controller, as_torques
from .errors import ConfigurationError, Fall, SimulationDiverged
from .kinematics import Kinematics
from .priorities import Priorities
from .problem import Problem, require_problem
from .records import Rollout, read_only
from .scenarios import Scenario
from .simulators import ContactSimulator, PinocchioSimulator, Simulator
from .stack import TaskStack


class RolloutEngine:
    """Reusable machinery to run many rollouts of one scenario with one controller.

    Args:
        problem: The :class:`~softprio_qp.problem.Problem` (its stop rule: end the episode at the
            first violated enforced constraint, what the paper's fitness needs, or run on to the
            horizon, except on divergence, so that margins cover the whole episode).
        simulator: What integrates the dynamics, a :class:`~softprio_qp.simulators.Simulator`;
            the scenario's :class:`~softprio_qp.simulators.PinocchioSimulator` by default
            (:class:`~softprio_qp.simulators.pybullet_sim.PybulletSimulator` validates).

    Raises:
        ConfigurationError: On anything but a Problem (``Problem.of(scenario, controller)``).
    """

    def __init__(self, problem: Problem, simulator: Simulator | None = None) -> None:
        problem = require_problem(problem, "RolloutEngine")
        self.problem = problem
        scenario, controller = problem.scenario, problem.controller
        self.scenario = scenario
        self.controller = controller
        robot = scenario.robot
        self.robot = robot
        self.kin = Kinematics(robot)
        # Tasks keep per-rollout references: each engine works on its own copies.
        self.tasks = copy.deepcopy(list(scenario.tasks))
        if simulator is None and scenario.contacts:
            simulator = ContactSimulator(
                robot, scenario.dt, scenario.contacts, scenario.substeps, damping=scenario.joint_damping,
                plant=scenario.plant,
            )  # fmt: skip
        elif simulator is None:
            simulator = PinocchioSimulator(
                robot, scenario.dt, scenario.substeps, damping=scenario.joint_damping, plant=scenario.plant
            )
        controller.hold_contacts(scenario.contacts)
        self.simulator: Simulator = simulator
        self.stack = TaskStack(self.tasks, robot.nv)
        self.priorities: Priorities = problem.priorities
        self.stop_on_violation = problem.stop_on_violation
        self.times = scenario.times
        self.limits = Limits(robot, scenario.obstacles, scenario.self_collision)
        self.cover_joints = self.limits.cover_joints
        self.check_every = 10

    @property
    def n_params(self) -> int:
        """Length of a candidate (:attr:`~softprio_qp.problem.Problem.n_params`)."""
        return self.priorities.n_params

    def resolve_params(self, params: np.ndarray | str | None) -> np.ndarray:
        """``params`` as a checked vector; ``"manual"`` or ``None`` gives the manual profile."""
        if params is None or (isinstance(params, str) and params == "manual"):
            manual = self.problem.manual()
            if manual is None:
                raise ConfigurationError(
                    f"scenario {self.scenario.name!r} has no manual profile for controller "
                    f"{self.controller.name!r} ({self.n_params} parameters)"
                )
            params = manual
        elif isinstance(params, str):
            raise ConfigurationError(f"params must be a vector or 'manual', got {params!r}")
        return self.priorities.check(params)

    def collision_distances(self, kin: Kinematics, t: float = 0.0) -> np.ndarray:
        """Signed distance of every cover sphere to the nearest obstacle at ``kin``'s state and
        time ``t`` [s] (where the moving obstacles are) [m]."""
        return self.limits.clearances(kin.joint_placements(self.cover_joints), t)

    def run(self, params: np.ndarray | str | None = "manual", detail: bool = False) -> Rollout:
        """Run one episode.

        Constraints are evaluated vectorised over blocks of ``check_every`` steps from the
        logged states, torques and joint placements; with ``stop_on_violation`` the episode
        ends at the block holding the first violation and is cut at that step.

        Args:
            params: Priority parameters, or ``"manual"``.
            detail: Also record the task errors (costs a little more per step).

        Raises:
            InvalidParametersError: On parameters of the wrong size or non-finite values.
        """
        pi = self.resolve_params(params)  # the priority parameters (and a learned gain's)
        self.problem.apply(pi)
        scenario, kin, times = self.scenario, self.kin, self.times
        alpha = self.priorities.profile(pi, times)  # (T, P), once per rollout
        point_ids = [scenario.end_effector_id, *scenario.fitness_frame_ids]
        logs = _Logs(len(times), self.robot, point_ids, self.cover_joints, self.tasks, detail)
        checker = ConstraintLog(self.limits, scenario.constraints, times, len(times))
        q, qd = self.simulator.reset(scenario.q0, np.asarray(scenario.qd0))
        kin.update(q, qd)
        for task in self.tasks:
            task.reset(kin, times)
        self.controller.reset(self.robot, self.tasks, scenario.dt)
        logs.record(0, kin)
        steps, loop_failure = self._steps(alpha, logs, checker)
        reason: str | None = None
        message, failure_step = "", None
        if loop_failure is not None:
            failure_step, reason, message = loop_failure
        first = first_failure([e for e in (checker.first, loop_failure) if e is not None])
        if first is not None and first is checker.first:
            cut, reason, message = checker.first
            failure_step = cut
            if self.stop_on_violation:
                steps = min(steps, max(cut, 1))
        return self._finish(pi, steps, logs, alpha, checker, reason, message, failure_step)

    def _steps(self, alpha: np.ndarray, logs: _Logs, checker: ConstraintLog) -> tuple[int, tuple[int, str, str] | None]:
        """Run the control loop from the state in ``self.kin``: the steps done, and the loop's
        first failure ``(step, reason, message)`` (a failed QP, a diverged simulation) or ``None``.
        The constraints are checked every ``check_every`` steps on the logs, and once at the end."""
        kin, sim, stack, controller, times = self.kin, self.simulator, self.stack, self.controller, self.times
        failure: tuple[int, str, str] | None = None
        steps = checked = 0
        for k in range(len(times)):
            stack.update(kin, k)
            u, why = as_torques(controller.torques(kin, stack, alpha[k]))
            if why is not None and failure is None:  # the first failure is reported
                failure = (k, "qp-failed", f"{why} at t = {times[k]:.2f} s")
                if self.stop_on_violation:
                    break
            try:
                q, qd = sim.step(u, kin, k)
                kin.update(q, qd)
            except SimulationDiverged as exc:
                if failure is None:
                    what = "fall" if isinstance(exc, Fall) else "diverged"
                    failure = (k, what, f"{exc} at t = {times[k]:.2f} s")
                break
            logs.u[k] = u
            steps = k + 1
            logs.record(steps, kin)
            if steps - checked >= self.check_every:
                checker.check(checked, steps, logs.q, logs.qd, logs.u, logs.placements)
                checked = steps
                if self.stop_on_violation and checker.first is not None:
                    break
        checker.check(checked, steps, logs.q, logs.qd, logs.u, logs.placements)
        return steps, failure

    def _finish(
        self,
        pi: np.ndarray,
        steps: int,
        logs: _Logs,
        alpha: np.ndarray,
        checker: ConstraintLog,
        reason: str | None,
        message: str,
        failure_step: int | None,
    ) -> Rollout:
        scenario = self.scenario
        ee = logs.ee[: steps + 1]
        u = logs.u[:steps]
        raw = scenario.fitness(ee[1:], u, scenario.dt) if steps > 0 else -1.0
        feasible = reason is None and steps == len(self.times)
        if reason is None and not feasible:
            reason, message = "diverged", "episode ended early"
        result = Rollout(
            t=np.arange(steps + 1) * scenario.dt,
            q=logs.q[: steps + 1],
            qd=logs.qd[: steps + 1],
            u=u,
            alpha=alpha[:steps],
            task_errors=logs.err[: steps + 1] if len(logs.err) else logs.err,
            end_effector=np.ascontiguousarray(ee[:, :3]),
            fitness=float(raw) if feasible else -1.0,
            raw_fitness=float(raw),
            feasible=bool(feasible),
            reason=reason,
            message=message,
            margins={k: float(v) for k, v in checker.margins(steps).items()},
            steps=steps,
            params=pi.copy(),
            failure_step=failure_step,
            clearance=checker.clearance[: steps + 1].copy(),
            violations=checker.violations(steps),
        )
        read_only(
            result.t,
            result.q,
            result.qd,
            result.u,
            result.alpha,
            result.task_errors,
            result.end_effector,
            result.params,
            result.clearance,
        )
        return result


class _Logs:
    """An episode's logs, allocated once for the whole horizon and written a state at a time:
    configurations, velocities, torques, the fitness' points, the cover's joint placements and,
    with ``detail``, each task's error to its final target."""

    def __init__(
        self, n_steps: int, robot: Any, point_ids: list[int], cover_joints: Any, tasks: Any, detail: bool
    ) -> None:
        self.q = np.empty((n_steps + 1, robot.nq))
        self.qd = np.empty((n_steps + 1, robot.nv))
        self.u = np.empty((n_steps, robot.nv))
        self.ee = np.empty((n_steps + 1, 3 * len(point_ids)))  # the end effector, then the fitness' frames
        self.placements = np.empty((n_steps + 1, len(cover_joints), 4, 4))
        self.err = np.empty((n_steps + 1 if detail else 0, len(tasks)))
        self.point_ids, self.cover_joints, self.tasks, self.detail = point_ids, cover_joints, tasks, detail

    def record(self, k: int, kin: Kinematics) -> None:
        """State ``k`` from ``kin``."""
        self.q[k], self.qd[k] = kin.q, kin.qd
        self.ee[k] = _points(kin, self.point_ids)
        kin.joint_placements(self.cover_joints, self.placements[k])
        if self.detail:
            self.err[k] = [np.linalg.norm(t.error(kin)) for t in self.tasks]


def _points(kin: Kinematics, frame_ids: list[int]) -> np.ndarray:
    """The positions the fitness reads: the end effector's, then the fitness frames' (3 k,)."""
    if len(frame_ids) == 1:
        return kin.frame_position(frame_ids[0])
    return np.concatenate([kin.frame_position(i) for i in frame_ids])


def rollout(
    scenario: Scenario | str,
    controller: Controller | str = "uf",
    params: np.ndarray | str | None = "manual",
    *,
    detail: bool = True,
    stop_on_violation: bool = True,
) -> Rollout:
    """Run one episode of ``scenario`` with ``controller`` and priority ``params``.

    Args:
        scenario: A :class:`Scenario` or a registered scenario name.
        controller: A controller instance or a registered name.
        params: Priority parameters, or ``"manual"`` for the scenario's hand-tuned profile.
        detail: Record the task errors.
        stop_on_violation: End at the first violated constraint.
    """
    if isinstance(scenario, str):
        from .scenarios import make as make_scenario

        scenario = make_scenario(scenario)
    engine = RolloutEngine(Problem.of(scenario, controller, stop_on_violation=stop_on_violation))
    return engine.run(params, detail=detail)
