"""``talos-table``: the Talos on both feet, its right hand low and forward past a table's edge.

The first mission on a robot that can fall (issue 34): both soles stay on the floor as
contacts, the whole body balances, and the hand goes where the arm alone cannot reach. Every
constant is here, with why it was chosen.

Robot
    ``robots.load("talos")``: PAL Robotics' Talos of example-robot-data on a free-flyer root,
    36 degrees of freedom, 30 of them actuated (grippers locked), 90.3 kg, starting at rest in
    the SRDF's ``half_sitting`` (the base 1.019 m up, the soles on ``z = 0``). The robot faces
    ``+x``; ``-y`` is its right.

Contacts
    Both soles (``left_sole_link``, ``right_sole_link``), 6-D, 0.21 x 0.13 m from the feet's
    collision boxes, friction coefficient 0.5 (the default: a cautious figure for rubber soles
    on a hard floor), the normal force at least 10 N, the centre of pressure 1 cm inside the
    sole. A wrench outside them ends the episode as a fall (:mod:`softprio_qp.contacts`).

Table and goal
    A top 4 cm thick, its upper face at ``z = 0.72`` m, from ``x = 0.45`` m (front edge) to
    0.85 m, ``y = -0.20`` to 0.20 m. ``GOAL`` is 12 cm right of the table's right edge, 6 cm
    below its underside and level with its front edge: 0.85 m from the right shoulder, which the
    arm (0.62 m from shoulder to gripper, stretched) cannot reach while the body stands as it
    started. Reaching it takes the knees bent, the torso turned and the hips moved back to keep
    the centre of mass over the feet (a kinematic solution with the soles held and the CoM over
    their middle lowers the base by 7 cm and turns ``torso_1_joint`` by 0.55 rad). The table is
    wide enough that a lean with the arms held as they started puts the left hand into it (the
    first design, a table to ``y = 0.40`` m, did: ``arm_left_7_link penetrates the table`` under
    ``uf-qp``'s first profile).

Tasks (4; minimum-jerk references over ``DURATION``)
    1. right hand (``gripper_right_base_link``) to ``GOAL``;
    2. centre of mass to its start over the soles, lowered by ``COM_DROP``;
    3. angular momentum about the CoM damped to zero (``KD_MOMENTUM``, the authors'
       BalanceController's gains are diag(1, 5, 1) on two feet; one value here);
    4. posture: the 30 actuated joints to ``half_sitting``.
    A pelvis-level task (the base's orientation held) was tried and dropped: with it, the goal
    needs the knees at 1.65 rad and the CoM 14 cm lower, and ``uf-qp``'s weighted compromise
    stayed 7 to 16 cm short.

Fitness
    ``phi = -1/2 (sum_t |p - p*| / eps_max + sum_t |u_t|^2 / (2 u_max))`` with ``eps_max = T x
    1 m`` and ``u_max = T |tau_max|^2 / 2`` (the actuated joints' limits), -1 on a fall, a
    collision with the table, a joint out of its range or a torque above its limit.

Controllers
    ``uf-qp``: the contact QP over accelerations and wrenches (:mod:`~softprio_qp.controllers.
    contact_qp`), the torque metric, ``lambda = 1e4`` (1e5 and 1e6 give the same misses to 2 mm),
    DAQP. ``hqp``: :data:`HQP_ORDERS`, the contacts and every bound hard at every level; the CoM
    first (with the angular momentum at that level, the cascade swings the left arm as a reaction
    wheel until ``arm_left_4_joint`` leaves its range), then the hand, then the posture with the
    angular momentum. ``uf`` stands (its closed form on the contact-consistent dynamics,
    ``metric="minimum-torque"``, ``bias="once"``) but has no manual profile: none found keeps
    its torques within their limits and the soles' wrenches inside their conditions (issue 35).
    ``ghc`` stands (its QP over the acceleration and the wrenches), no profile found yet.

Manual profile (3 logits per task, centres at 0, 1 and 2 s)
    ``uf-qp``: the hand ramped up (3, 5, 6), the CoM on (4), the momentum fading (0, -1, -3),
    the posture fading out (-4, -7, -9): feasible, the hand 2.2 cm from the goal in Pinocchio.
    Constant profiles left it 3.6 to 4.2 cm short (the posture pulls the arm back).
    ``hqp``: the first order throughout (logits -6): the hand on the goal (under 1 mm).

Success test
    The hand within 2 cm of ``GOAL`` at the end of a feasible episode (no fall, no contact with
    the table, joints and torques within their limits).
"""

from __future__ import annotations

from typing import cast

import numpy as np

from .. import robots
from ..contacts import SoleContact
from ..fitness import ReachingFitness
from ..kinematics import Kinematics
from ..obstacles import Box
from ..tasks import AngularMomentumTask, CentreOfMassTask, FramePositionTask, JointTask
from .base import Scenario
from .registry import register

HAND = "gripper_right_base_link"
FEET = ("left_sole_link", "right_sole_link")
TABLE = Box(center=[0.65, 0.0, 0.70], half_extents=[0.20, 0.20, 0.02], name="table")
GOAL = np.array([0.45, -0.32, 0.62])  # [m] right of the table's edge, under its top
COM_DROP = 0.07  # [m] how far the centre of mass goes down (the kinematic solution's: 5.6 cm)
KP_HAND, KP_COM, KP_POSTURE = 20.0, 40.0, 10.0  # [1/s^2] (CoM: the BalanceController's kp ~ 40)
KD_MOMENTUM = 5.0  # [1/s]
DURATION = 1.2  # [s]
HORIZON, DT = 2.0, 0.01  # [s]
N_BASIS = 3
LAM = 1e4
TASK_NAMES = ("right hand", "centre of mass", "angular momentum", "posture")
MANUAL_UF_QP = np.array(
    [
        [3.0, 5.0, 6.0],  # right hand
        [4.0, 4.0, 4.0],  # centre of mass
        [0.0, -1.0, -3.0],  # angular momentum
        [-4.0, -7.0, -9.0],  # posture
    ]
).ravel()
#: The strict hierarchy's orders (``hqp``), highest first: the balance first, then the hand;
#: second, the hand above the balance (the CoM still holds in the hand's null space, which
#: leaves it all but three directions).
HQP_ORDERS = [
    [["centre of mass"], ["right hand"], ["posture", "angular momentum"]],
    [["right hand"], ["centre of mass"], ["posture", "angular momentum"]],
]
MANUAL_HQP = np.full(N_BASIS, -6.0)  # the first order throughout


def talos_tasks(robot: robots.Robot, q0: np.ndarray) -> list:  # type: ignore[type-arg]
    """The mission's four tasks for ``robot`` standing in ``q0``."""

    def kd(kp: float) -> float:
        return cast("float", 2.0 * np.sqrt(kp))

    kin = Kinematics(robot)
    kin.update(q0, np.zeros(robot.nv))
    com = kin.com_position().copy() - [0.0, 0.0, COM_DROP]
    return [
        FramePositionTask(HAND, GOAL, kp=KP_HAND, kd=kd(KP_HAND), duration=DURATION, name="right hand"),
        CentreOfMassTask(com, kp=KP_COM, kd=kd(KP_COM), duration=DURATION),
        AngularMomentumTask(kd=KD_MOMENTUM),
        JointTask(robot.joint_names[6:], q0[7:], kp=KP_POSTURE, kd=kd(KP_POSTURE), name="posture"),
    ]


@register("talos-table")
def talos_table() -> Scenario:
    """The talos-table scenario (every constant documented in this module)."""
    robot = robots.load("talos")
    q0 = robots.talos_half_sitting(robot)
    n_steps = int(round(HORIZON / DT))
    torque_scale = float(np.sum(np.asarray(robot.effort_limit)[robot.actuated] ** 2))
    return Scenario(
        name="talos-table",
        robot=robot,
        tasks=talos_tasks(robot, q0),
        q0=q0,
        fitness=ReachingFitness(GOAL, eps_max=n_steps * 1.0, u_max=n_steps * torque_scale / 2.0),
        end_effector=HAND,
        horizon=HORIZON,
        dt=DT,
        obstacles=[TABLE],
        constraints=("collision", "joint-limit", "torque-limit"),
        n_basis=N_BASIS,
        contacts=[SoleContact(foot) for foot in FEET],
        manual_params={"uf-qp": MANUAL_UF_QP, "hqp": MANUAL_HQP},
        controller_options={
            "uf-qp": {"metric": "minimum-torque", "lam": LAM, "qp_solver": "daqp"},
            "hqp": {"orders": HQP_ORDERS, "qp_solver": "daqp"},
            "uf": {"metric": "minimum-torque", "lam": LAM, "bias": "once"},
        },
        description="Talos (36 DoF, on both feet): the right hand low and forward past a table's edge, balancing.",
    )
