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
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .controllers import Controller
from .controllers import make as make_controller
from .errors import ConfigurationError, SimulationDiverged
from .kinematics import Kinematics
from .priorities import Priorities
from .scenarios import Scenario
from .simulators import PinocchioSimulator
from .stack import TaskStack


@dataclass(frozen=True)
class Rollout:
    """The result of one episode. Arrays are read-only.

    Attributes:
        t: Times of the recorded states, shape (k + 1,) [s].
        q: Configurations, shape (k + 1, nq).
        qd: Joint velocities, shape (k + 1, nv) [rad/s].
        u: Torques applied, shape (k, nv) [N.m].
        alpha: Priority values used, shape (k, n_profiles).
        task_errors: Norm of each task's error to its final target, shape (k + 1, n_tasks)
            [m or rad]; empty unless the rollout was run with ``detail=True``.
        end_effector: End-effector positions, shape (k + 1, 3) [m].
        fitness: Mission fitness in [-1, 0]; -1 when infeasible.
        raw_fitness: The fitness of the executed trajectory, whatever its feasibility.
        feasible: Whether every enforced constraint held and the loop did not fail.
        reason: ``None`` or the first failure: one of :data:`~softprio_qp.fitness.REASONS`.
        message: Detail on the failure.
        margins: Worst margin of each constraint over the episode (>= 0 satisfied):
            collision [m], joint-limit [rad], torque-limit [N.m], velocity-limit [rad/s].
        steps: Control steps executed (``k``), less than the horizon when stopped early.
        params: The priority parameters.
        failure_step: Step of the first failure, or ``None``.
        clearance: Smallest signed distance of the cover to the obstacles per state,
            shape (k + 1,) [m].
        violations: Per constraint, the sum over states (steps for torques) and over joints or
            cover spheres of the squared violations, ``sum_t sum_i min(margin_ti, 0)^2``: how
            deep, how long *and* how much of the arm crossed the limit (0 when it never was);
            constraint-aware optimisers use it.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    alpha: np.ndarray
    task_errors: np.ndarray
    end_effector: np.ndarray
    fitness: float
    raw_fitness: float
    feasible: bool
    reason: str | None
    message: str
    margins: dict[str, float]
    steps: int
    params: np.ndarray
    failure_step: int | None = None
    clearance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    violations: dict[str, float] = field(default_factory=dict)

    def save(self, path: str) -> None:
        """Write the arrays and scalars to an ``.npz`` file."""
        margins = {f"margin_{k}": np.float64(v) for k, v in self.margins.items()}
        np.savez_compressed(
            path,
            t=self.t,
            q=self.q,
            qd=self.qd,
            u=self.u,
            alpha=self.alpha,
            task_errors=self.task_errors,
            end_effector=self.end_effector,
            params=self.params,
            fitness=self.fitness,
            raw_fitness=self.raw_fitness,
            feasible=self.feasible,
            reason="" if self.reason is None else self.reason,
            steps=self.steps,
            clearance=self.clearance,
            **margins,  # type: ignore[arg-type]
        )


def _read_only(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


class RolloutEngine:
    """Reusable machinery to run many rollouts of one scenario with one controller.

    Args:
        scenario: The mission.
        controller: A controller instance, or a registered name (built with the scenario's
            tuned options for that name).
        stop_on_violation: End the episode at the first violated enforced constraint (fast,
            what the paper's fitness needs); ``False`` runs on to the horizon (except on
            divergence) so margins cover the whole episode.
        simulator: What integrates the dynamics: any object with ``reset(q0, qd0)`` and
            ``step(u, kin, k)`` returning ``(q, qd)``; the scenario's
            :class:`~softprio_qp.simulators.PinocchioSimulator` by default
            (:class:`~softprio_qp.simulators.pybullet_sim.PybulletSimulator` validates).
    """

    def __init__(
        self,
        scenario: Scenario,
        controller: Controller | str = "uf",
        stop_on_violation: bool = True,
        simulator: Any = None,
    ) -> None:
        if isinstance(controller, str):
            controller = make_controller(controller, **scenario.controller_options_for(controller))
        self.scenario = scenario
        self.controller = controller
        robot = scenario.robot
        self.robot = robot
        self.kin = Kinematics(robot)
        # Tasks keep per-rollout references: each engine works on its own copies.
        self.tasks = copy.deepcopy(list(scenario.tasks))
        if simulator is None:
            simulator = PinocchioSimulator(robot, scenario.dt, scenario.substeps, damping=scenario.joint_damping)
        self.simulator = simulator
        self.stack = TaskStack(self.tasks, robot.nv)
        self.priorities: Priorities = scenario.priorities_for(controller.profiles(len(self.tasks)))
        self.stop_on_violation = stop_on_violation
        self.times = scenario.times
        cover = robot.cover
        self._cover_joints = [int(j) for j in cover.joints]
        self._sphere_slot = np.searchsorted(self._cover_joints, cover.sphere_joint)
        self._sphere_center_h = np.hstack([cover.sphere_center, np.ones((len(cover.sphere_center), 1))])
        self._sphere_radius = cover.sphere_radius
        self.check_every = 10
        self._bounded_q = robot._angle_q_index[robot.bounded]
        self._lower = robot.lower[robot.bounded]
        self._upper = robot.upper[robot.bounded]
        self._effort = np.asarray(robot.effort_limit)
        self._velocity = np.asarray(robot.velocity_limit)
        self._enforced = frozenset(scenario.constraints)

    @property
    def n_params(self) -> int:
        """Length of the priority parameter vector."""
        return self.priorities.n_params

    def resolve_params(self, params: np.ndarray | str | None) -> np.ndarray:
        """``params`` as a checked vector; ``"manual"`` or ``None`` gives the manual profile."""
        if params is None or (isinstance(params, str) and params == "manual"):
            manual = self.scenario.manual_for(self.controller.name, self.n_params)
            if manual is None:
                raise ConfigurationError(
                    f"scenario {self.scenario.name!r} has no manual profile for controller "
                    f"{self.controller.name!r} ({self.n_params} parameters)"
                )
            params = manual
        elif isinstance(params, str):
            raise ConfigurationError(f"params must be a vector or 'manual', got {params!r}")
        return self.priorities.check(params)

    def sphere_centres(self, placements: np.ndarray) -> np.ndarray:
        """World centres of the cover spheres from joint placements.

        Args:
            placements: Homogeneous placements of the cover joints, shape (..., J, 4, 4).

        Returns:
            Centres, shape (..., s, 3) [m].
        """
        per_sphere = placements[..., self._sphere_slot, :3, :]  # (..., s, 3, 4)
        return np.einsum("...sij,sj->...si", per_sphere, self._sphere_center_h)

    def clearances(self, placements: np.ndarray) -> np.ndarray:
        """Signed distance of every cover sphere to the nearest obstacle, shape (..., s) [m]."""
        centres = self.sphere_centres(placements)
        if not self.scenario.obstacles:
            return np.full(centres.shape[:-1], np.inf)
        distance = self.scenario.obstacles[0].signed_distance(centres)
        for obstacle in self.scenario.obstacles[1:]:
            distance = np.minimum(distance, obstacle.signed_distance(centres))
        return distance - self._sphere_radius

    def collision_distances(self, kin: Kinematics) -> np.ndarray:
        """Signed distance of every cover sphere to the nearest obstacle at ``kin``'s state [m]."""
        return self.clearances(kin.joint_placements(self._cover_joints))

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
        theta = self.resolve_params(params)
        scenario, kin, sim, stack, controller = self.scenario, self.kin, self.simulator, self.stack, self.controller
        times = self.times
        n_steps = len(times)
        alpha = self.priorities.profile(theta, times)  # (T, P), once per rollout
        nv, nq = self.robot.nv, self.robot.nq
        tasks = self.tasks
        n_tasks = len(tasks)
        q_log = np.empty((n_steps + 1, nq))
        qd_log = np.empty((n_steps + 1, nv))
        u_log = np.empty((n_steps, nv))
        ee_log = np.empty((n_steps + 1, 3))
        placements = np.empty((n_steps + 1, len(self._cover_joints), 4, 4))
        err_log = np.empty((n_steps + 1 if detail else 0, n_tasks))
        checker = _ConstraintLog(self, n_steps)
        ee_id = scenario.end_effector_id
        cover_joints = self._cover_joints
        check_every = self.check_every
        reason: str | None = None
        message = ""
        failure_step: int | None = None

        q, qd = sim.reset(scenario.q0, np.asarray(scenario.qd0))
        kin.update(q, qd)
        for task in tasks:
            task.reset(kin, times)
        controller.reset(self.robot, tasks)
        q_log[0], qd_log[0] = q, qd
        ee_log[0] = kin.frame_position(ee_id)
        kin.joint_placements(cover_joints, placements[0])
        if detail:
            err_log[0] = [np.linalg.norm(t.error(kin)) for t in tasks]

        steps = 0
        checked = 0
        for k in range(n_steps):
            stack.update(kin, k)
            u = controller.torques(kin, stack, alpha[k])
            failure = controller.failure
            if failure is not None:
                reason, message, failure_step = "qp-failed", failure, k
                if self.stop_on_violation:
                    break
            try:
                q, qd = sim.step(u, kin, k)
                kin.update(q, qd)
            except SimulationDiverged as exc:
                reason, message, failure_step = "diverged", f"{exc} at t = {times[k]:.2f} s", k
                break
            u_log[k] = u
            steps = k + 1
            q_log[steps], qd_log[steps] = q, qd
            ee_log[steps] = kin.frame_position(ee_id)
            kin.joint_placements(cover_joints, placements[steps])
            if detail:
                err_log[steps] = [np.linalg.norm(t.error(kin)) for t in tasks]
            if steps - checked >= check_every:
                checker.check(checked, steps, q_log, qd_log, u_log, placements)
                checked = steps
                if self.stop_on_violation and checker.first is not None:
                    break
        checker.check(checked, steps, q_log, qd_log, u_log, placements)
        violation = checker.first
        if violation is not None and (failure_step is None or violation[0] <= failure_step):
            cut, reason, message = violation
            failure_step = cut
            if self.stop_on_violation:
                steps = min(steps, max(cut, 1))
        return self._finish(
            theta,
            steps,
            q_log,
            qd_log,
            u_log,
            ee_log,
            err_log,
            alpha,
            checker.margins(steps),
            reason,
            message,
            failure_step,
            checker.clearance[: steps + 1],
            checker.violations(steps),
        )

    def _finish(
        self,
        theta: np.ndarray,
        steps: int,
        q_log: np.ndarray,
        qd_log: np.ndarray,
        u_log: np.ndarray,
        ee_log: np.ndarray,
        err_log: np.ndarray,
        alpha: np.ndarray,
        margins: dict[str, float],
        reason: str | None,
        message: str,
        failure_step: int | None,
        clearance: np.ndarray,
        violations: dict[str, float],
    ) -> Rollout:
        scenario = self.scenario
        ee = ee_log[: steps + 1]
        u = u_log[:steps]
        raw = scenario.fitness(ee[1:], u, scenario.dt) if steps > 0 else -1.0
        feasible = reason is None and steps == len(self.times)
        if reason is None and not feasible:
            reason, message = "diverged", "episode ended early"
        result = Rollout(
            t=np.arange(steps + 1) * scenario.dt,
            q=q_log[: steps + 1],
            qd=qd_log[: steps + 1],
            u=u,
            alpha=alpha[:steps],
            task_errors=err_log[: steps + 1] if len(err_log) else err_log,
            end_effector=ee,
            fitness=float(raw) if feasible else -1.0,
            raw_fitness=float(raw),
            feasible=bool(feasible),
            reason=reason,
            message=message,
            margins={k: float(v) for k, v in margins.items()},
            steps=steps,
            params=theta.copy(),
            failure_step=failure_step,
            clearance=clearance.copy(),
            violations=violations,
        )
        _read_only(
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
    engine = RolloutEngine(scenario, controller, stop_on_violation=stop_on_violation)
    return engine.run(params, detail=detail)


def _squared_violation(margins: np.ndarray) -> np.ndarray:
    """Per row, ``sum_i min(margin_i, 0)^2`` (non-finite margins count as satisfied)."""
    below = np.minimum(np.where(np.isfinite(margins), margins, 0.0), 0.0)
    return np.einsum("ij,ij->i", below, below)


class _ConstraintLog:
    """Per-step margins of the constraints, filled block by block from the rollout's logs."""

    def __init__(self, engine: RolloutEngine, n_steps: int) -> None:
        self.engine = engine
        self.enforced = engine._enforced
        self.joint = np.full(n_steps + 1, np.inf)  # per state [rad]
        self.velocity = np.full(n_steps + 1, np.inf)  # per state [rad/s]
        self.clearance = np.full(n_steps + 1, np.inf)  # per state [m]
        self.torque = np.full(n_steps, np.inf)  # per step [N.m]
        # per state (step for torques): sum over joints / spheres of min(margin, 0)^2
        self.squared = {name: np.zeros(n_steps + 1) for name in ("collision", "joint-limit", "velocity-limit")}
        self.squared["torque-limit"] = np.zeros(n_steps)
        self.first: tuple[int, str, str] | None = None
        self._times = engine.times
        self._dt = engine.scenario.dt

    def check(self, k0: int, k1: int, q: np.ndarray, qd: np.ndarray, u: np.ndarray, placements: np.ndarray) -> None:
        """Margins of states ``k0..k1`` and torques ``k0..k1-1``; remember the first violation."""
        engine = self.engine
        states = slice(k0, k1 + 1)
        if len(engine._bounded_q):
            angles = q[states][:, engine._bounded_q]
            joint = np.minimum(angles - engine._lower, engine._upper - angles)
            self.joint[states] = joint.min(axis=1)
            self.squared["joint-limit"][states] = _squared_violation(joint)
        velocity = engine._velocity - np.abs(qd[states])
        self.velocity[states] = velocity.min(axis=1)
        self.squared["velocity-limit"][states] = _squared_violation(velocity)
        if engine.scenario.obstacles:
            clearance = engine.clearances(placements[states])
            self.clearance[states] = clearance.min(axis=1)
            self.squared["collision"][states] = _squared_violation(clearance)
        if k1 > k0:
            torque = engine._effort - np.abs(u[k0:k1])
            self.torque[k0:k1] = torque.min(axis=1)
            self.squared["torque-limit"][k0:k1] = _squared_violation(torque)
        if self.first is None:
            self._find_first(k0, k1, q, qd, u, placements)

    def _find_first(
        self, k0: int, k1: int, q: np.ndarray, qd: np.ndarray, u: np.ndarray, placements: np.ndarray
    ) -> None:
        engine = self.engine
        found: list[tuple[int, str, str]] = []

        def first_negative(values: np.ndarray, offset: int) -> int | None:
            bad = np.flatnonzero(values < 0.0)
            return int(bad[0]) + offset if len(bad) else None

        if "torque-limit" in self.enforced and k1 > k0:
            i = first_negative(self.torque[k0:k1], k0)
            if i is not None:
                j = int(np.argmax(np.abs(u[i]) - engine._effort))
                found.append(
                    (
                        i + 1,
                        "torque-limit",
                        f"joint {j + 1} torque {u[i, j]:.3g} N.m exceeds "
                        f"{engine._effort[j]:g} N.m at t = {self._times[i]:.2f} s",
                    )
                )
        for name, values, unit in (
            ("joint-limit", self.joint, "rad"),
            ("velocity-limit", self.velocity, "rad/s"),
            ("collision", self.clearance, "m"),
        ):
            if name not in self.enforced:
                continue
            i = first_negative(values[k0 : k1 + 1], k0)
            if i is None:
                continue
            t = i * self._dt
            if name == "collision":
                per_sphere = engine.clearances(placements[i])
                link = engine.robot.cover.capsules[engine.robot.cover.sphere_link[int(np.argmin(per_sphere))]].link
                text = f"{link} penetrates an obstacle by {-values[i] * 100:.1f} cm at t = {t:.2f} s"
            elif name == "joint-limit":
                angles = q[i, engine._bounded_q]
                j = int(np.argmin(np.minimum(angles - engine._lower, engine._upper - angles)))
                joint = int(np.flatnonzero(engine.robot.bounded)[j])
                text = (
                    f"{engine.robot.joint_names[joint]} at {angles[j]:.3f} rad is outside "
                    f"[{engine._lower[j]:.3f}, {engine._upper[j]:.3f}] at t = {t:.2f} s"
                )
            else:
                j = int(np.argmin(engine._velocity - np.abs(qd[i])))
                text = (
                    f"{engine.robot.joint_names[j]} moves at {abs(qd[i, j]):.3g} {unit}, above its limit "
                    f"{engine._velocity[j]:.3g} {unit} at t = {t:.2f} s"
                )
            found.append((i, name, text))
        if found:
            self.first = min(found, key=lambda item: item[0])

    def violations(self, steps: int) -> dict[str, float]:
        """Sum over states ``0..steps`` (torques ``0..steps-1``) and over joints or cover spheres
        of the squared violations ``min(margin, 0)^2``."""
        return {
            name: float(values[: steps if name == "torque-limit" else steps + 1].sum())
            for name, values in self.squared.items()
        }

    def margins(self, steps: int) -> dict[str, float]:
        """Worst margin of each constraint over states ``0..steps`` and torques ``0..steps-1``."""
        return {
            "collision": float(self.clearance[: steps + 1].min()),
            "joint-limit": float(self.joint[: steps + 1].min()),
            "torque-limit": float(self.torque[:steps].min()) if steps else float("inf"),
            "velocity-limit": float(self.velocity[: steps + 1].min()),
        }
