"""The controller's part of a compiled step: from a state, a step's data and the parameters to the
torques. The rollout engine (:mod:`.rollout`) wraps it with the simulator and the accounting; the
C export (:mod:`softprio_qp.export`) generates it alone.

The inputs of the control graph, in order:

* the state ``[theta, qd]`` (2 nv): joint angles [rad or m] and velocities; on a floating
  base ``theta`` is the configuration (the base's position and unit quaternion, then the joint
  angles: nv + 1 entries) and ``qd`` starts with the base's twist in its own frame;
* ``d``, one column of the step data (:meth:`ControlGraph.step_data`): the step index, the
  weight of the state's distance term, the priorities' data at that step, then every task's
  reference at that step (tabulated over the horizon from the initial state, as the numpy
  backend computes them);
* ``pi``, the priority parameters;
* ``p``, the parameter vector (:meth:`ControlGraph.parameter_parts`): every task's gains, the
  controller's numbers, the simulator's, the fitness', the obstacles'.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..contacts import SoleContact
from ..control_law import carried_state
from ..errors import ConfigurationError
from ..kinematics import Kinematics
from ..problem import Problem, require_problem
from ..scenarios import Scenario
from ..simulators import PinocchioSimulator
from ..simulators.contact_sim import ContactSimulator
from ..stack import SymbolicTaskStack
from ..symbolic import SymbolicKinematics, SymbolicRobot
from ..symbolic_qp import SymbolicQP
from ..twins import Compilable
from .parts import Packer
from .qp import split_step


def supports(problem: Problem, rollout: bool = True) -> str | None:
    """Why the casadi backend cannot run this problem (``None`` when it can): the first part of
    the scenario or the controller that has no symbolic form. With ``rollout=False``, whether
    its control step compiles (what the C export and the step benchmark build), whatever the
    compiled simulator takes."""
    scenario, controller = problem.scenario, problem.controller
    if scenario.contacts and rollout and (scenario.substeps != 1 or scenario.plant is not None):
        return "the compiled contact simulator takes one substep and no plant"
    if scenario.contacts and rollout and not all(isinstance(c, SoleContact) for c in scenario.contacts):
        return "the compiled contact simulator takes sole (6-D) contacts only; point contacts are numeric"
    if scenario.contacts and not controller.compiles_on_contacts:
        return f"controller {controller.name!r} has no compiled form on contacts yet (use backend='numpy')"
    parts: list[Compilable] = [controller, *scenario.tasks, scenario.fitness, *scenario.obstacles]
    parts.append(problem.priorities)
    for part in parts:
        why = part.symbolic_form()
        if why is not None:
            return why
    try:
        SymbolicRobot(scenario.robot)
    except ConfigurationError as exc:
        return str(exc)
    return None


def simulator_of(scenario: Scenario, max_speed: float) -> PinocchioSimulator | ContactSimulator:
    """The simulator whose step the compiled rollout holds, set at the scenario's start (a
    contact simulator holds its contacts where they are at ``q0``)."""
    if not scenario.contacts:
        return PinocchioSimulator(
            scenario.robot, scenario.dt, scenario.substeps, damping=scenario.joint_damping, max_speed=max_speed,
            plant=scenario.plant,
        )  # fmt: skip
    simulator = ContactSimulator(
        scenario.robot, scenario.dt, scenario.contacts, scenario.substeps, damping=scenario.joint_damping,
        max_speed=max_speed,
    )  # fmt: skip
    simulator.reset(scenario.q0, np.asarray(scenario.qd0, dtype=float))
    return simulator


class ControlGraph:
    """The symbolic control step of one scenario under one controller.

    Args:
        problem: The :class:`~softprio_qp.problem.Problem`, whose every part has a symbolic form
            (:func:`supports`).
        max_speed: Joint speed that counts as divergence [rad/s] (the simulator's default).

    Raises:
        ConfigurationError: On anything but a Problem, or when a part has no symbolic form.
    """

    #: Whether the graph is a whole rollout (its simulator's step compiled too), or a control step.
    rollout = False

    def __init__(self, problem: Problem, max_speed: float = 50.0) -> None:
        problem = require_problem(problem, type(self).__name__)
        scenario, controller = problem.scenario, problem.controller
        why = supports(problem, self.rollout)
        if why is not None:
            raise ConfigurationError(why)
        self.problem = problem
        self.scenario, self.controller = scenario, controller
        self.robot = scenario.robot
        self.nv = self.robot.nv
        #: Entries of the state's configuration part (nv angles; nq on a floating base).
        self.n_config = SymbolicRobot(self.robot).n_config
        self.n_steps = scenario.n_steps
        self.tasks = list(scenario.tasks)
        self.priorities = problem.priorities
        self.n_params = self.priorities.n_params
        self.simulator = simulator_of(scenario, max_speed)
        self.data, self.task_slices, self.prio_slice = self.step_data(scenario)
        packer = Packer()
        values = iter(self.parameter_parts(scenario))
        self.gain_parts = [(packer.add(next(values)), packer.add(next(values))) for _ in self.tasks]
        self.controller_part = packer.add(next(values))
        self.simulator_part = packer.add(next(values))
        self.fitness_part = packer.add(next(values))
        self.obstacle_parts = [packer.add(next(values)) for _ in scenario.obstacles]
        self.p, self.param_values = packer.finish()
        self.n_p = packer.size
        self.controller.hold_contacts(scenario.contacts)
        self.controller.reset(self.robot, self.tasks, scenario.dt)  # what its symbolic form reads too

    def step_data(self, scenario: Scenario) -> tuple[np.ndarray, list[slice], slice]:
        """Rows: step index, weight of the state's distance term, the priorities' step data,
        each task's reference (with a plant, its torque noise, nv rows, last); one column per step.
        With the rows of the references of each task and of the priorities' data."""
        times = scenario.times
        kin = Kinematics(self.robot)
        kin.update(scenario.q0, np.asarray(scenario.qd0))
        rows = [np.arange(self.n_steps, dtype=float)[:, None], (np.arange(self.n_steps) >= 1).astype(float)[:, None]]
        prio = self.priorities.step_data(times)
        rows.append(prio)
        prio_slice = slice(2, 2 + prio.shape[1])
        start = prio_slice.stop
        task_slices = []
        for task in scenario.tasks:
            ref = task.reference_rows(kin, times)
            rows.append(ref)
            task_slices.append(slice(start, start + ref.shape[1]))
            start += ref.shape[1]
        if scenario.plant is not None:  # the last nv rows: the plant's torque noise
            rows.append(scenario.plant.noise(self.n_steps))
        return np.ascontiguousarray(np.hstack(rows).T), task_slices, prio_slice

    def parameter_parts(self, scenario: Scenario) -> list[np.ndarray | float]:
        """The values of the parameter vector, part by part, in the order they are packed:
        every task's gains, the controller's numbers, the simulator's, the fitness', the obstacles'."""
        simulator = simulator_of(scenario, self.simulator.max_speed)
        parts: list[np.ndarray | float] = []
        for task in scenario.tasks:
            parts += [task.kp, task.kd]
        parts.append(self.controller.parameters(len(scenario.tasks)))
        parts.append(simulator.parameters())
        parts.append(scenario.fitness.parameters())
        parts += [o.parameters() for o in scenario.obstacles]
        return parts

    def part(self, p: ca.SX, bounds: tuple[int, int]) -> ca.SX:
        """The slice ``bounds`` of a parameter vector ``p``."""
        return p[bounds[0] : bounds[1]]

    def symbolic_control(self, skin: SymbolicKinematics, d: ca.SX, pi: ca.SX, p: ca.SX) -> tuple[ca.SX, SymbolicQP]:
        """The torques of one step (the priorities, the tasks' rows, the controller) and the QPs
        they ask for."""
        alpha = self.priorities.symbolic_profile(pi, d[self.prio_slice])
        blocks = [
            task.symbolic_terms(skin, d[sl], self.part(p, kp), self.part(p, kd))
            for task, sl, (kp, kd) in zip(self.tasks, self.task_slices, self.gain_parts)
        ]
        qp = SymbolicQP()
        stack = SymbolicTaskStack(blocks)
        u = self.controller.symbolic_torques(skin, stack, alpha, self.part(p, self.controller_part), qp)
        return u, qp

    def control_function(self, name: str = "softprio_control") -> tuple[ca.Function, bool]:
        """``(state, d, pi, p) -> (u, failed)`` as one function (MX around the QPs when there are
        any; ``failed`` is 1 where a QP failed and ``u`` is the controller's fallback), and
        whether it calls DAQP. A controller that carries a state across steps (a disturbance
        observer, :class:`~softprio_qp.control_law.CarriesState`) takes it as a fifth input and
        gives the next one as a third output: ``(state, d, pi, p, carried) -> (u, failed,
        carried_next)``, its state zeros before the first step."""
        n = self.n_config
        state = ca.SX.sym("state", n + self.nv)
        d = ca.SX.sym("d", self.data.shape[0])
        pi = ca.SX.sym("pi", self.n_params)
        p = ca.SX.sym("p", self.n_p)
        skin = SymbolicKinematics(SymbolicRobot(self.robot), state[:n], state[n:])
        u, qp = self.symbolic_control(skin, d, pi, p)
        head = [state, d, pi, p]
        outputs = [u, ca.SX(qp.failed)]
        carried = carried_state(self.controller)
        if carried is not None:
            before = ca.SX.sym("carried", carried.state_size(self.nv))
            controller_params, gain = self.part(p, self.controller_part), self.problem.symbolic_gain(pi)
            u, after = carried.symbolic_sent(before, u, skin, controller_params, self.scenario.dt, gain)
            head, outputs = [*head, before], [u, outputs[1], after]
        if qp.used:
            return split_step(qp, skin, head, outputs, name), True
        return ca.Function(name, head, skin.substitute(outputs), {"cse": True}), False
