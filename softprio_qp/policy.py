"""A learned controller as a function of the state: the torque it commands at ``(t, q, qd)``.

:class:`Policy` holds a :class:`~softprio_qp.problem.Problem` and its priority parameters; a call
gives the torques the controller commands at control step ``round(t / dt)`` (held at the last step
after the horizon, as the exported C does), the tasks' references sampled from the scenario's
start as a rollout has them. It is memoryless: the controller is reset before each call, so the
same state gives the same torques whatever was asked before (a QP controller's warm start does
not carry over; a disturbance observer's estimate, ``observer_gain``, is zero: the torques of a
rollout's first step at that state). It is what the exported C is compared with::

    policy = Policy.from_run("runs/j")
    u = policy(1.23, q, qd)              # joint angles (nv,) or a configuration (nq,)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .controllers import Torques, as_torques
from .errors import ConfigurationError, ShapeError
from .problem import Problem, require_problem
from .rollout import RolloutEngine


class Policy:
    """The torques of ``problem``'s controller under priority parameters ``params``.

    Args:
        problem: The mission and the controller.
        params: The priority parameters, or ``"manual"`` (the scenario's hand-tuned profile).

    Raises:
        ConfigurationError: On anything but a Problem, or parameters of the wrong length.
    """

    def __init__(self, problem: Problem, params: np.ndarray | str = "manual") -> None:
        self.problem = require_problem(problem, "Policy")
        self._engine = RolloutEngine(self.problem)
        self.params = self._engine.resolve_params(params)
        engine = self._engine
        self._alpha = engine.priorities.profile(self.params, engine.times)
        scenario = self.problem.scenario
        self.robot, self.dt, self.n_steps = scenario.robot, scenario.dt, scenario.n_steps

    @classmethod
    def from_run(cls, folder: str | Path) -> Policy:
        """The policy a ``softprio learn`` folder holds (its ``result.json``, read as data).

        Raises:
            ConfigurationError: When ``folder`` holds no run or a malformed one.
        """
        from .replay import learned_run

        run = learned_run(folder)
        return cls(Problem.of(run.scenario, run.controller, controller_options=run.options), run.params)

    def step(self, t: float) -> int:
        """The control step of time ``t`` [s]: ``round(t / dt)``, within the horizon.

        Raises:
            ConfigurationError: On a time that is not finite.
        """
        if not np.isfinite(t):
            raise ConfigurationError(f"t must be a finite time [s], got {t!r}")
        t = min(max(float(t), 0.0), self.n_steps * self.dt)  # held at the ends (no overflow)
        return int(min(np.floor(t / self.dt + 0.5), self.n_steps - 1))

    def configuration(self, q: np.ndarray) -> np.ndarray:
        """``q`` as a configuration (nq,): joint angles (nv,) are converted.

        Raises:
            ShapeError: On another size, or values that are not finite.
        """
        q = np.asarray(q, dtype=float).reshape(-1)
        robot = self.robot
        if q.size not in (robot.nq, robot.nv) or not np.all(np.isfinite(q)):
            raise ShapeError(f"q must be {robot.nv} finite joint angles or a configuration of {robot.nq}, got {q}")
        return robot.check_configuration(q) if q.size == robot.nq else robot.configuration(q)

    def torques(self, t: float, q: np.ndarray, qd: np.ndarray) -> Torques:
        """The controller's torques (nv,) [N.m] at time ``t`` [s], joint angles or configuration
        ``q`` and velocities ``qd`` [rad/s], with the reason when its step failed (its fallback)."""
        engine, scenario = self._engine, self.problem.scenario
        step, config = self.step(t), self.configuration(q)
        qd = np.asarray(qd, dtype=float).reshape(-1)
        if qd.shape != (self.robot.nv,) or not np.all(np.isfinite(qd)):
            raise ShapeError(f"qd must be {self.robot.nv} finite joint velocities, got {qd}")
        kin = engine.kin
        kin.update(scenario.q0, np.asarray(scenario.qd0, dtype=float))
        for task in engine.tasks:
            task.reset(kin, engine.times)
        self.problem.apply(self.params)  # a learned observer gain
        engine.controller.reset(scenario.robot, engine.tasks, scenario.dt)
        kin.update(config, qd)
        engine.stack.update(kin, step)
        return as_torques(engine.controller.torques(kin, engine.stack, self._alpha[step]))

    def __call__(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """:meth:`torques`' ``u``."""
        return np.array(self.torques(t, q, qd).u)
