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
    3. angular momentum about the CoM damped to zero;
    4. posture: the 30 actuated joints to ``half_sitting``.
    Built by :func:`~softprio_qp.scenarios.balancing.balance_tasks` with its gains (hand 20,
    CoM 40 as the authors' BalanceController on two feet, posture 10 /s^2, the momentum's
    damping 5 /s: the BalanceController's diag(1, 5, 1) as one value).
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
    ``metric="minimum-torque"``, ``bias="once"``) but has no manual profile: of 2000 random
    profiles (logits uniform in [-9, 9]) 17 stand through the episode, all with the hand's weight
    low, and CMA-ES from the best of them (80 generations) moves the hand 4 of its 39 cm (fitness
    -0.192); the rest fall (791: a sole's centre of pressure leaves its margin, the eq. 8 sum
    moving the CoM), leave a joint's range (737) or exceed a torque limit (455).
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

import numpy as np

from .. import robots
from ..contacts import SoleContact
from ..obstacles import Box
from .balancing import REACH_WHILE_BALANCING, balance_tasks, balancing_fitness, balancing_options
from .base import Scenario
from .registry import register

HAND = "gripper_right_base_link"
FEET = ("left_sole_link", "right_sole_link")
TABLE = Box(center=[0.65, 0.0, 0.70], half_extents=[0.20, 0.20, 0.02], name="table")
GOAL = np.array([0.45, -0.32, 0.62])  # [m] right of the table's edge, under its top
COM_DROP = 0.07  # [m] how far the centre of mass goes down (the kinematic solution's: 5.6 cm)
DURATION = 1.2  # [s]
HORIZON, DT = 2.0, 0.01  # [s]
N_BASIS = 3
LAM = 1e4
MANUAL_UF_QP = REACH_WHILE_BALANCING
#: The strict hierarchy's orders (``hqp``), highest first: the balance first, then the hand;
#: second, the hand above the balance (the CoM still holds in the hand's null space, which
#: leaves it all but three directions).
HQP_ORDERS = [
    [["centre of mass"], ["right hand"], ["posture", "angular momentum"]],
    [["right hand"], ["centre of mass"], ["posture", "angular momentum"]],
]
MANUAL_HQP = np.full(N_BASIS, -6.0)  # the first order throughout


@register("talos-table")
def talos_table() -> Scenario:
    """The talos-table scenario (every constant documented in this module)."""
    robot = robots.load("talos")
    q0 = robots.talos_half_sitting(robot)
    n_steps = int(round(HORIZON / DT))
    return Scenario(
        name="talos-table",
        robot=robot,
        tasks=balance_tasks(robot, q0, HAND, GOAL, com_drop=COM_DROP, duration=DURATION),
        q0=q0,
        fitness=balancing_fitness(robot, GOAL, n_steps),
        end_effector=HAND,
        horizon=HORIZON,
        dt=DT,
        obstacles=[TABLE],
        constraints=("collision", "joint-limit", "torque-limit"),
        n_basis=N_BASIS,
        contacts=[SoleContact(foot) for foot in FEET],
        manual_params={"uf-qp": MANUAL_UF_QP, "hqp": MANUAL_HQP},
        controller_options=balancing_options(LAM, HQP_ORDERS),
        description="Talos (36 DoF, on both feet): the right hand low and forward past a table's edge, balancing.",
    )
