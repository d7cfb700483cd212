"""The exported C against the Python controller at random states, not only the run's own.

The harness of an export (:func:`~softprio_qp.export.run_harness`) replays the states the run
logged: a controller that is right along its own path may still be wrong away from it (a branch
the path never takes, a bound that never binds). :func:`check_random_states` draws states over
the whole joint range instead (:func:`~softprio_qp.testing.random_state`, at a time drawn over
the horizon), asks the built library (:class:`~softprio_qp.export.ExportedController`, through
``ctypes``) and the Python controller (:class:`~softprio_qp.policy.Policy`) for their torques,
and reports the largest difference. Both are memoryless at a state: the Policy resets its
controller before each call, and the C controller's QP warm start does not change its optimum.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigurationError
from .policy import Policy
from .symbolic import theta_of

#: Standard deviation of the random joint speeds [rad/s].
SPEED = 0.5


@dataclass(frozen=True)
class RandomCheck:
    """The exported controller against the Python one at random states.

    Attributes:
        states: States compared.
        seed: Seed of the draw.
        max_abs_error_Nm: Largest torque difference over every state and joint [N.m].
        tolerance_Nm: The agreement asked for [N.m].
        statuses: How many calls returned each status (``"0"`` the controller's torques, ``"1"``
            its QP failed and it gave its fallback, negative: refused).
        worst_state: ``(t, q, qd)`` of the largest difference.
    """

    states: int
    seed: int
    max_abs_error_Nm: float
    tolerance_Nm: float
    statuses: dict[str, int]
    worst_state: tuple[float, list[float], list[float]]

    @property
    def passed(self) -> bool:
        """Every torque within the tolerance, and no state refused."""
        refused = sum(n for s, n in self.statuses.items() if int(s) < 0)
        return self.max_abs_error_Nm <= self.tolerance_Nm and refused == 0


def check_random_states(
    export: str | Path, run: str | Path, states: int, tolerance: float, seed: int = 0
) -> RandomCheck:
    """Compare the built export in ``export`` with the learned run ``run`` it came from at
    ``states`` random states drawn with ``seed``.

    Raises:
        ConfigurationError: On a count that is not a whole number >= 1, an export that is not
            built, or an export of another robot than the run's.
    """
    from .export import ExportedController
    from .testing import random_state

    if isinstance(states, bool) or not isinstance(states, int) or states < 1:
        raise ConfigurationError(f"the random states to compare must be a whole number >= 1, got {states!r}")
    exported, policy = ExportedController(export), Policy.from_run(run)
    robot = policy.robot
    if exported.joint_names != list(robot.joint_names):
        raise ConfigurationError(
            f"{export} is an export of joints {exported.joint_names}, not of the run's {list(robot.joint_names)}"
        )
    rng = np.random.default_rng(seed)
    horizon = policy.n_steps * policy.dt
    worst, where, statuses = 0.0, (0.0, [], []), {}  # type: ignore[var-annotated]
    for _ in range(states):
        t = float(rng.uniform(0.0, horizon))
        q, qd = random_state(robot, rng, speed=SPEED)
        theta = theta_of(robot, q)  # the exported controller's configuration
        exported.reset()  # the policy is memoryless: each state is a first step
        u, status = exported.torques(t, theta, qd)
        statuses[str(status)] = statuses.get(str(status), 0) + 1
        if status < 0:
            continue
        error = float(np.abs(u - policy(t, q, qd)).max())
        if error > worst or not where[1]:
            worst, where = error, (t, theta.tolist(), qd.tolist())
    return RandomCheck(states, int(seed), worst, float(tolerance), dict(sorted(statuses.items())), where)
