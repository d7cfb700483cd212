"""Checks a user runs on their own task or controller: the contract, against independent numbers.

:func:`check_task` tests a task's rows against finite differences of its own error along a
trajectory, and its numeric form against its symbolic (CasADi) one; :func:`check_controller`
tests a controller's torques: finite, deterministic, inside the limits it says it enforces, and
its numeric form against its symbolic one. Both return a :class:`CheckReport` and raise
:class:`ContractError` naming every failed check (``raise_on_failure=False``: return it).
The package's own tests run them on every shipped task and controller::

    from softprio_qp.testing import check_task
    check_task(MyTask("tool0", [0.4, 0.0, 0.5]), robots.load("ur5"))

What the task check relies on (the task contract, :class:`~softprio_qp.tasks.Task`): the rows
``A qdd = b`` with ``b = xdd* + Kd (xd* - v) + Kp e - drift`` say that the error
``e = x* (-) x`` has ``e'' = xdd* - A qdd - drift``. Along ``q(t)``, ``qd(t) = qd + t qdd``
from a random state, with the task's own reference over time, the second difference of
``error_to`` is compared with that, for two random ``qdd`` (which tests ``A``) and their drift.
The reference is held at the state's own value (the task's path from the state, made
``HOLD_DURATION`` long; a held target whose space is known, e.g. a
:class:`~softprio_qp.tasks.TwinTask`'s: set to the task's value there, :meth:`Task.value`), so
that the error is zero at the state, where a rotation error's second derivative is exact. A
state where the error does not move (a one-sided task, e.g. a repeller outside its safety
distance) is not counted; a check that found no state where the task acts fails.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError, SoftPrioError, check_number
from .kinematics import Kinematics
from .robots import Robot
from .symbolic import theta_of

#: Relative agreement of a controller's torques with those of its stated QP's optimum found by
#: another solver: measured 1e-9 to 4e-8 (``uf-qp``) and up to 1e-6 (``ghc``, whose reduced
#: objective is worse conditioned) on the shipped missions; the solvers' own tolerances are 1e-7.
OPTIMALITY_TOLERANCE = 1e-5
#: Clarabel's gaps and feasibility for the contact QPs' reference optimum: at its default settings (1e-8)
#: its optimum of ``ghc``'s QP on the Talos (condition number about 3e6) was 1e-3 off in the
#: torques and its objective above DAQP's; at these, within 1e-7 of DAQP's in the variables.
CLARABEL_TIGHT: dict[str, Any] = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}

#: The duration given to the task's reference path: from the state, it does not move within the
#: finite differences [s].
HOLD_DURATION = 1e6
#: Time step of the finite differences along the trajectory [s].
FD_STEP = 1e-4
#: Largest error of the rows against the finite differences, relative to ``1 + |e''|``.
FD_TOLERANCE = 1e-5
#: Largest difference between the numeric and the symbolic form, relative to ``1 + |value|``.
TWIN_TOLERANCE = 1e-8


class ContractError(SoftPrioError, AssertionError):
    """A task or controller failed a check of :mod:`softprio_qp.testing` (the message lists them)."""


@dataclass
class CheckReport:
    """What a check found.

    Attributes:
        name: The part checked.
        checked: How many states each check ran at, by check.
        worst: The worst relative error of each check.
        problems: One line per failed check (empty: the part keeps its contract).
    """

    name: str
    checked: dict[str, int] = field(default_factory=dict)
    worst: dict[str, float] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Whether every check passed."""
        return not self.problems

    def book(self, check: str, error: float, tolerance: float, where: str) -> None:
        """Count one state of ``check`` with relative ``error``; a problem above ``tolerance``."""
        self.checked[check] = self.checked.get(check, 0) + 1
        self.worst[check] = max(self.worst.get(check, 0.0), float(error))
        if not error <= tolerance:
            self.problems.append(f"{self.name}: {check} off by {error:.3g} (allowed {tolerance:g}) {where}")

    def finish(self, raise_on_failure: bool) -> CheckReport:
        """This report, or :class:`ContractError` listing its problems when ``raise_on_failure``."""
        if raise_on_failure and self.problems:
            raise ContractError("\n".join(self.problems))
        return self


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(b)), initial=0.0))


def random_state(robot: Robot, rng: np.random.Generator, speed: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A configuration inside the joint limits (``+-pi`` where there are none) and a random
    velocity of standard deviation ``speed`` [rad/s]."""
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    return robot.configuration(rng.uniform(lo, hi)), rng.normal(0.0, speed, robot.nv)


def state_around(
    robot: Robot, q0: np.ndarray, rng: np.random.Generator, spread: float, speed: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """``q0`` with a normal spread of ``spread`` [rad] on each actuated joint (kept inside its
    limits; a floating base stays where it is) and a random velocity of standard deviation
    ``speed`` [rad/s]."""
    spread = check_number("around_start", spread, 0.0, 10.0)
    step = np.where(robot.actuated, rng.normal(0.0, spread, robot.nv), 0.0)
    q = pin.integrate(robot.model, robot.check_configuration(np.asarray(q0, dtype=float)), step)
    plain = robot.actuated & ~robot.continuous
    index = robot.angle_q_index[plain]
    q[index] = np.clip(q[index], robot.lower[plain], robot.upper[plain])
    return q, rng.normal(0.0, speed, robot.nv)


def _check_options(states: Any, seed: Any) -> None:
    """Refuse a check of no state (it could not fail) or a seed that is not a whole number."""
    if isinstance(states, bool) or not isinstance(states, int) or states < 1:
        raise ConfigurationError(
            f"states must be a whole number >= 1 (a check of no state cannot fail), got {states!r}"
        )
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigurationError(f"seed must be a whole number >= 0, got {seed!r}")


# -- tasks ------------------------------------------------------------------------------------
def check_task(
    task: Any, robot: Robot, *, states: int = 6, seed: int = 0, time: float = 0.0, raise_on_failure: bool = True
) -> CheckReport:
    """Check ``task`` on ``robot`` at ``states`` random states (a copy is bound; ``task`` is left
    as it was), its reference sampled around ``time`` [s] (for a reference that moves by
    itself, e.g. a repeller's obstacle).

    Checks: ``rows`` (``A`` and the drift against the second difference of the error along a
    trajectory, see the module text) and, when the task has a symbolic form, ``symbolic rows``
    (the CasADi rows equal the numeric ones).

    Raises:
        ContractError: Listing every failed check (unless ``raise_on_failure`` is false).
    """
    _check_options(states, seed)
    if not np.isfinite(time):
        raise ConfigurationError(f"check_task: time must be a finite time [s], got {time}")
    probe = copy.copy(task)
    probe.duration = HOLD_DURATION  # a path from the state that does not move: the error is zero there
    probe.bind(robot)
    report = CheckReport(f"task {task.name!r} ({type(task).__name__})")
    rng = np.random.default_rng(seed)
    twin = _symbolic_rows(probe, robot) if probe.symbolic_form() is None else None
    for i in range(states):
        q, qd = random_state(robot, rng)
        _check_rows(probe, robot, q, qd, time, rng, report, f"at state {i}")
        if twin is not None:
            _check_twin(probe, robot, twin, q, qd, report, f"at state {i}")
    if not report.checked.get("rows"):
        report.problems.append(f"{report.name}: rows not checked: its error did not move at any of the {states} states")
    return report.finish(raise_on_failure)


def _trajectory(robot: Robot, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, t: float) -> tuple[Any, Any]:
    """The state at time ``t`` of constant acceleration ``qdd`` from ``(q, qd)``."""
    return pin.integrate(robot.model, q, t * qd + 0.5 * t * t * qdd), qd + t * qdd


def _check_rows(
    task: Any, robot: Robot, q: Any, qd: Any, time: float, rng: np.random.Generator, report: CheckReport, where: str
) -> None:
    """``e'' = xdd* - A qdd - drift`` at ``(q, qd)`` along two trajectories through it, at ``time``."""
    h, kin = FD_STEP, Kinematics(robot)
    kin.update(q, qd)
    if task.reference.kind == "held" and (value := task.value(kin)) is not None:
        task.target = value  # a held target: held where the error is zero, the task's own value
    task.reset(kin, time + np.array([-h, 0.0, h]))  # steps 0, 1, 2
    for _ in range(2):
        qdd = rng.normal(0.0, 1.0, robot.nv)
        errors = []
        for step in (0, 2, 1):  # the state itself last: the rows read there
            kin.update(*_trajectory(robot, q, qd, qdd, (step - 1) * h))
            errors.append(task.error_to(kin, task.split_reference(task.ref[step])[0]))
        A, drift = task.jacobian(kin, 1), task.drift(kin, 1)
        errors = [errors[0], errors[2], errors[1]]
        e_dd = (errors[0] - 2.0 * errors[1] + errors[2]) / h**2
        if np.all(errors[0] == errors[1]) and np.all(errors[1] == errors[2]):
            continue  # the error does not move here (a one-sided task at rest)
        xdd_ref = task.split_reference(task.ref[1])[2]
        report.book("rows", _relative(e_dd, xdd_ref - A @ qdd - drift), FD_TOLERANCE, where)


def _symbolic_rows(task: Any, robot: Robot) -> Any:
    """``(theta, qd, ref, kp, kd) -> (A, b)``: the task's symbolic rows as one CasADi function."""
    import casadi as ca

    from .symbolic import SymbolicKinematics, SymbolicRobot

    nv, width, sym = robot.nv, task.ref_size + 2 * task.dim, SymbolicRobot(robot)
    theta, qd, ref = ca.SX.sym("theta", sym.n_config), ca.SX.sym("qd", nv), ca.SX.sym("ref", width)
    kp, kd = ca.SX.sym("kp", task.dim), ca.SX.sym("kd", task.dim)
    skin = SymbolicKinematics(sym, theta, qd)
    rows = skin.substitute(list(task.symbolic_terms(skin, ref, kp, kd)))
    return ca.Function("rows", [theta, qd, ref, kp, kd], rows)


def _check_twin(
    task: Any, robot: Robot, rows: Any, q: np.ndarray, qd: np.ndarray, report: CheckReport, where: str
) -> None:
    """The symbolic rows at ``(q, qd)`` and the reference row of step 1 equal the numeric ones."""
    kin = Kinematics(robot)
    kin.update(q, qd)
    A, b = task.terms(kin, 1)
    A_s, b_s = (np.asarray(v) for v in rows(theta_of(robot, q), qd, task.ref[1], task.kp, task.kd))
    error = max(_relative(A_s, A), _relative(b_s.ravel(), b))
    report.book("symbolic rows", error, TWIN_TOLERANCE, where)


# -- controllers --------------------------------------------------------------------------------
def check_controller(
    controller: Any,
    scenario: Any,
    *,
    states: int = 4,
    seed: int = 0,
    around_start: float | None = None,
    raise_on_failure: bool = True,
) -> CheckReport:
    """Check ``controller`` on ``scenario``'s robot and tasks at ``states`` random states, steps
    and priority parameters: configurations uniform in the joint limits, or, with
    ``around_start`` [rad], the scenario's start posture with that spread on its actuated
    joints (:func:`state_around`; a robot standing on its feet keeps its base where it stands).

    Checks: ``finite`` torques, ``deterministic`` (the same step twice after a reset gives the
    same torques, bit for bit), ``no base torque`` on a floating base, the ``torque-limit`` when
    the controller says it enforces it,
    ``optimality`` when it states the QP a step solves (``Controller.stated_qp``: the torques
    are those of that QP's optimum found by another solver, Clarabel's interior point, see
    :data:`OPTIMALITY_TOLERANCE`), and, when it has a symbolic form, ``symbolic torques`` (the
    CasADi step, evaluated without compiling, gives the numeric torques). On contacts
    (``scenario.contacts``) ``optimality`` is of the QP over accelerations and wrenches a
    controller states by ``stated_contact_qp``.

    Raises:
        ContractError: Listing every failed check (unless ``raise_on_failure`` is false).
    """
    from .problem import Problem
    from .rollout import RolloutEngine

    _check_options(states, seed)
    problem = Problem.of(scenario, controller)
    engine = RolloutEngine(problem)
    report = CheckReport(f"controller {controller.name!r} on {scenario.name}")
    rng = np.random.default_rng(seed)
    graph = _control_graph(problem)
    for i in range(states):
        if around_start is None:
            q, qd = random_state(scenario.robot, rng, speed=0.3)
        else:
            q, qd = state_around(scenario.robot, scenario.q0, rng, around_start, speed=0.3)
        step = int(rng.integers(scenario.n_steps))
        params = rng.normal(0.0, 1.0, engine.n_params)
        u = _numeric_torques(engine, q, qd, step, params)
        where = f"at state {i} (step {step})"
        report.book("finite", 0.0 if np.all(np.isfinite(u)) else np.inf, 0.0, where)
        report.book("deterministic", _relative(_numeric_torques(engine, q, qd, step, params), u), 0.0, where)
        if scenario.robot.floating:  # no torque acts on a floating base: a controller puts none there
            report.book("no base torque", float(np.max(np.abs(u[~scenario.robot.actuated]))), 0.0, where)
        if "torque-limit" in controller.enforces:
            over = np.max(np.abs(u) - np.asarray(scenario.robot.effort_limit), initial=0.0)
            report.book("torque-limit", max(float(over), 0.0), 1e-6, where)
        stated = engine.controller.stated_qp(engine.kin, engine.stack, _alpha(engine, step, params))
        if stated is not None and (optimum := _independent_optimum(stated)) is not None:
            report.book("optimality", _relative(u, stated.torques(optimum)), OPTIMALITY_TOLERANCE, where)
        _check_contact_optimality(engine, step, params, u, report, where)
        if graph is not None:
            report.book("symbolic torques", _relative(_symbolic_torques(graph, q, qd, step, params), u), 1e-6, where)
    return report.finish(raise_on_failure)


def _check_contact_optimality(
    engine: Any, step: int, params: np.ndarray, u: np.ndarray, report: CheckReport, where: str
) -> None:
    """On contacts, ``optimality`` of the QP over accelerations and wrenches the controller
    states (``stated_contact_qp``), its optimum found by Clarabel."""
    state = getattr(engine.controller, "stated_contact_qp", None)
    stated = state(engine.kin, engine.stack, _alpha(engine, step, params)) if state is not None else None
    if stated is None:
        return
    import qpsolvers
    from scipy import sparse

    H, g, C, low, up, lbx, ubx = stated
    rows, lower, upper = np.vstack([C, np.eye(len(g))]), np.r_[low, lbx], np.r_[up, ubx]
    equal = lower == upper
    has_up, has_low = ~equal & np.isfinite(upper), ~equal & np.isfinite(lower)
    x = qpsolvers.solve_qp(
        sparse.csc_matrix(0.5 * (H + H.T)), g, sparse.csc_matrix(np.vstack([rows[has_up], -rows[has_low]])),
        np.r_[upper[has_up], -lower[has_low]], sparse.csc_matrix(rows[equal]), upper[equal], solver="clarabel",
        **CLARABEL_TIGHT,
    )  # fmt: skip
    if x is not None and np.all(np.isfinite(x)):
        torques = engine.controller.contact_torques(np.asarray(x, dtype=float))
        report.book("optimality", _relative(u, torques), OPTIMALITY_TOLERANCE, where)


def _alpha(engine: Any, step: int, params: np.ndarray) -> np.ndarray:
    """The priorities of control step ``step`` for ``params``."""
    return np.asarray(engine.priorities.profile(engine.priorities.check(params), engine.times)[step])


def _independent_optimum(qp: Any) -> np.ndarray | None:
    """The stated QP's solution by Clarabel (an interior-point method: neither DAQP's nor
    ProxSuite's algorithm), or ``None`` where it finds none (then nothing is checked)."""
    import qpsolvers
    from scipy import sparse

    P = sparse.csc_matrix(0.5 * (qp.H + qp.H.T))
    G = sparse.csc_matrix(np.vstack([qp.mass, -qp.mass]))
    h = np.concatenate([qp.upper, -qp.lower])
    x = qpsolvers.solve_qp(P, qp.g, G, h, lb=qp.lbx, ub=qp.ubx, solver="clarabel")
    return None if x is None or not np.all(np.isfinite(x)) else np.asarray(x, dtype=float)


def prepare_step(engine: Any, q: np.ndarray, qd: np.ndarray, step: int) -> None:
    """Put ``engine`` (a :class:`~softprio_qp.rollout.RolloutEngine`) where a rollout's control
    step ``step`` at ``(q, qd)`` has it: its tasks' references sampled from the scenario's start,
    the controller reset, the kinematics at ``(q, qd)`` and the stacked rows of that step; then
    ``engine.controller.torques(engine.kin, engine.stack, alpha)`` is that step."""
    scenario, kin = engine.scenario, engine.kin
    kin.update(scenario.q0, np.asarray(scenario.qd0))
    for task in engine.tasks:
        task.reset(kin, engine.times)
    engine.controller.reset(scenario.robot, engine.tasks, scenario.dt)
    kin.update(q, qd)
    engine.stack.update(kin, step)


def _numeric_torques(engine: Any, q: np.ndarray, qd: np.ndarray, step: int, params: np.ndarray) -> np.ndarray:
    """The controller's torques at ``(q, qd)`` in control step ``step``, as a rollout has them."""
    from .controllers.base import as_torques

    prepare_step(engine, q, qd, step)
    return np.array(as_torques(engine.controller.torques(engine.kin, engine.stack, _alpha(engine, step, params))).u)


def _control_graph(problem: Any) -> Any:
    """The controller's symbolic step of ``problem`` with its function, or ``None`` without one."""
    from .compiled.control import ControlGraph, supports

    if supports(problem, rollout=False) is not None:
        return None
    graph = ControlGraph(problem)
    return graph, graph.control_function("check")[0]


def _symbolic_torques(graph: Any, q: np.ndarray, qd: np.ndarray, step: int, params: np.ndarray) -> np.ndarray:
    graph, function = graph
    state = np.concatenate([theta_of(graph.robot, q), qd])
    graph.controller.reset(graph.robot, graph.tasks, graph.scenario.dt)
    carried = [np.zeros(function.size1_in(4))] if function.n_in() == 5 else []  # an observer before its first step
    u = function(state, graph.data[:, step], params, graph.param_values, *carried)[0]
    return np.asarray(u).ravel()
