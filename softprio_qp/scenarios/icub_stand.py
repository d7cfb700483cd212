"""``icub-stand``: the iCub on its own feet, its right hand down and forward, balancing.

The authors' robot in the setting of their follow-ups (Modugno et al., Humanoids 2016;
Charbonneau et al., Humanoids 2018): standing on both feet, the legs free, reaching while the
whole body keeps its balance (issue 35). Every constant is here, with why it was chosen.

Robot
    ``robots.load("icub-standing")``: the iCub of example-robot-data on a free-flyer root, 35
    degrees of freedom, 29 actuated (legs 2 x 6, torso 3, arms 2 x 7; the neck locked), 28.3 kg,
    its COLLADA meshes upright (:mod:`softprio_qp.robots.collada`). It starts at rest with the
    legs straight, the arms at :data:`START` (``icub-table``'s: the right forearm raised in
    front, the left arm out), the base 0.5975 m up so that both soles lie on ``z = 0``. The
    robot faces ``-x``; ``+y`` is its right.

Contacts
    Both soles (``l_sole``, ``r_sole``), 6-D, 15.6 x 6.1 cm read from the feet's meshes,
    friction 0.5, at least 10 N, the centre of pressure 1 cm inside: a wrench outside them is
    a fall.

Goal
    ``GOAL``: 25 cm forward and 35 cm down from where the right hand starts (``r_hand``,
    0.905 m up at the start, 0.555 m at the goal, below the hips): the arm alone cannot get
    there; the hips bend and the centre of mass moves back over the feet.

Tasks (4; minimum-jerk references over ``DURATION``)
    1. right hand (``r_hand``) to ``GOAL``;
    2. centre of mass to its start over the soles, ``COM_DROP`` lower;
    3. angular momentum about the CoM damped;
    4. posture: the 29 actuated joints to the start.
    The gains are :class:`~softprio_qp.scenarios.balancing.BalanceGains`' (the CoM's 40 and the
    momentum's 5 from the authors' BalanceController on two feet).

Fitness
    ``ReachingFitness`` with ``eps_max = T x 1 m`` and ``u_max = T |tau_max|^2 / 2`` (the
    actuated joints), -1 on a fall, a joint out of its range or a torque above its limit. No
    obstacle: the floor is the contacts.

Controllers
    ``uf-qp``: the contact QP, minimum-torque metric, ``lambda = 1e4``, DAQP. ``hqp``: the CoM
    first, then the hand, then the posture with the angular momentum (one order). ``uf`` and
    ``ghc`` stand (their forms on contacts) with no profile found yet: of 2000 random ``uf``
    profiles (logits uniform in [-9, 9], compiled) 1 ends feasible, 1995 drive a joint out of its
    range (the right wrist's yaw, +-0.44 rad, first), 4 fall.

Manual profiles (3 logits per task, centres at 0, 1.25 and 2.5 s)
    ``uf-qp``: talos-table's shape, the hand ramped up (3, 5, 6), the CoM on (4), the momentum
    (0, -1, -3) and the posture (-4, -7, -9) fading: feasible, the hand 1.8 cm from the goal,
    fitness -0.0761. ``hqp``: its order throughout: 0.2 mm, -0.0662.

Success test
    The hand within 2 cm of ``GOAL`` at the end of a feasible episode; in a MuJoCo replay also
    stayed up (the soles within 1 cm, the base within 5 cm of its planned height).
"""

from __future__ import annotations

from typing import cast

import numpy as np
import pinocchio as pin

from .. import robots
from ..contacts import SoleContact
from ..kinematics import Kinematics
from .balancing import REACH_WHILE_BALANCING, balance_tasks, balancing_fitness, balancing_options
from .base import Scenario
from .icub_table import HOME
from .registry import register

HAND = "r_hand"
FEET = ("l_sole", "r_sole")
REACH = np.array([-0.25, 0.0, -0.35])  # [m] from the hand's start: forward (-x) and down
COM_DROP = 0.02  # [m]
DURATION = 1.5  # [s]
HORIZON, DT = 2.5, 0.01  # [s]
N_BASIS = 3
LAM = 1e4
MANUAL_UF_QP = REACH_WHILE_BALANCING
HQP_ORDERS = [[["centre of mass"], ["right hand"], ["posture", "angular momentum"]]]
MANUAL_HQP = np.full(N_BASIS, -6.0)


#: The start posture's arms [rad]: ``icub-table``'s ``HOME`` with the right elbow 0.1 rad off
#: its stop (1.85 there is 5e-5 rad from it: the joint-limit bounds then push it out at once).
START = {**HOME, "r_elbow": 1.75}


def standing_start(robot: robots.Robot) -> np.ndarray:
    """The start configuration (nq,): legs straight, the arms at :data:`START`, the base raised
    so that the lower sole is on ``z = 0``."""
    q0 = pin.neutral(robot.model)
    for name, value in START.items():
        q0[robot.model.joints[robot.model.getJointId(name)].idx_q] = value
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    q0[2] -= min(float(data.oMf[robot.frame_id(f)].translation[2]) for f in FEET)
    return cast("np.ndarray", q0)


def goal(robot: robots.Robot, q0: np.ndarray) -> np.ndarray:
    """``GOAL``: :data:`REACH` from the right hand at ``q0`` [m]."""
    kin = Kinematics(robot)
    kin.update(q0, np.zeros(robot.nv))
    return cast("np.ndarray", kin.frame_position(robot.frame_id(HAND)) + REACH)


@register("icub-stand")
def icub_stand() -> Scenario:
    """The icub-stand scenario (every constant documented in this module)."""
    robot = robots.load("icub-standing")
    q0 = standing_start(robot)
    n_steps = int(round(HORIZON / DT))
    return Scenario(
        name="icub-stand",
        robot=robot,
        tasks=balance_tasks(robot, q0, HAND, goal(robot, q0), com_drop=COM_DROP, duration=DURATION),
        q0=q0,
        fitness=balancing_fitness(robot, goal(robot, q0), n_steps),
        end_effector=HAND,
        horizon=HORIZON,
        dt=DT,
        constraints=("joint-limit", "torque-limit"),
        n_basis=N_BASIS,
        contacts=[SoleContact(foot) for foot in FEET],
        manual_params={"uf-qp": MANUAL_UF_QP, "hqp": MANUAL_HQP},
        controller_options=balancing_options(LAM, HQP_ORDERS),
        description="iCub (38 DoF, on both feet): the right hand down and forward below its hips, balancing.",
    )
