"""What the missions on two feet share: reaching with one hand while the whole body balances.

``talos-table`` and ``icub-stand`` give the same four tasks (the hand to its goal, the centre
of mass held over the soles a little lower, the angular momentum about it damped, a posture)
with the gains below, and start ``uf-qp`` from the same profile shape; each mission module
says why its own numbers (goal, drop, duration, horizon) are what they are.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from ..fitness import ReachingFitness
from ..kinematics import Kinematics
from ..robots import Robot
from ..tasks import AngularMomentumTask, CentreOfMassTask, FramePositionTask, JointTask

#: The tasks' names, in order (the rows of a profile).
TASK_NAMES = ("right hand", "centre of mass", "angular momentum", "posture")

#: ``uf-qp``'s manual profile on two feet (3 logits per task): the hand ramped up, the CoM on
#: throughout, the momentum and the posture fading (constant profiles leave the hand short: the
#: posture pulls the arm back).
REACH_WHILE_BALANCING = np.array(
    [
        [3.0, 5.0, 6.0],  # right hand
        [4.0, 4.0, 4.0],  # centre of mass
        [0.0, -1.0, -3.0],  # angular momentum
        [-4.0, -7.0, -9.0],  # posture
    ]
).ravel()


@dataclass(frozen=True)
class BalanceGains:
    """The tasks' gains [1/s^2; the momentum's 1/s]; every ``Kd`` is ``2 sqrt(Kp)`` (critical).

    The CoM's 40 is the authors' BalanceController's on two feet (diag(40, 45, 40)); the
    momentum's damping 5 its largest angular-momentum gain (diag(1, 5, 1)).
    """

    hand: float = 20.0
    com: float = 40.0
    posture: float = 10.0
    momentum: float = 5.0


def balance_tasks(
    robot: Robot,
    q0: np.ndarray,
    hand: str,
    goal: np.ndarray,
    *,
    com_drop: float,
    duration: float,
    gains: BalanceGains = BalanceGains(),  # noqa: B008 - frozen, shared
) -> list:  # type: ignore[type-arg]
    """The four tasks of :data:`TASK_NAMES` for ``robot`` standing in ``q0``: ``hand`` to
    ``goal`` and the centre of mass ``com_drop`` [m] lower than at ``q0``, by minimum-jerk
    references over ``duration`` [s]; the posture holds every actuated joint at ``q0``."""

    def kd(kp: float) -> float:
        return cast("float", 2.0 * np.sqrt(kp))

    kin = Kinematics(robot)
    kin.update(q0, np.zeros(robot.nv))
    com = kin.com_position().copy() - [0.0, 0.0, com_drop]
    return [
        FramePositionTask(hand, goal, kp=gains.hand, kd=kd(gains.hand), duration=duration, name=TASK_NAMES[0]),
        CentreOfMassTask(com, kp=gains.com, kd=kd(gains.com), duration=duration),
        AngularMomentumTask(kd=gains.momentum),
        JointTask(robot.joint_names[6:], q0[7:], kp=gains.posture, kd=kd(gains.posture), name=TASK_NAMES[3]),
    ]


def balancing_fitness(robot: Robot, goal: np.ndarray, n_steps: int) -> ReachingFitness:
    """The reaching fitness on two feet: ``eps_max = T x 1 m`` and ``u_max = T |tau_max|^2 / 2``
    over the actuated joints (a floating base has no torque)."""
    torque_scale = float(np.sum(np.asarray(robot.effort_limit)[robot.actuated] ** 2))
    return ReachingFitness(goal, eps_max=n_steps * 1.0, u_max=n_steps * torque_scale / 2.0)


def balancing_options(lam: float, orders: list) -> dict[str, dict[str, Any]]:  # type: ignore[type-arg]
    """The controllers' tuned options on two feet: ``uf-qp`` minimum-torque at ``lam`` on DAQP,
    ``hqp`` with ``orders`` on DAQP, ``uf`` minimum-torque at ``lam`` with the bias cancelled
    once (its holding torque)."""
    return {
        "uf-qp": {"metric": "minimum-torque", "lam": lam, "qp_solver": "daqp"},
        "hqp": {"orders": orders, "qp_solver": "daqp"},
        "uf": {"metric": "minimum-torque", "lam": lam, "bias": "once"},
    }
