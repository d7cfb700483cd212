"""``panda-shelf``: a Panda places its hand in a shelf slot, pointing in — an orientation task.

The difficulty is the hand's orientation: the gripper starts pointing down (the Panda's
``ready`` posture) and must end pointing horizontally into a slot between two boards, so the
6-D pose task and the posture task disagree about the wrist (the posture keeps joint 6 at
1.57 rad, the slot needs about 3.1) and the wrist passes the lower board's front edge while it
turns. A posture that still counts at the end pushes the wrist into the upper board; a pose
task that leads too early swings the hand through the lower one.

Robot
    ``robots.load("panda")`` (example-robot-data's Panda, fingers fixed, rotor inertia 0.1
    kg m^2 per joint as in MuJoCo Menagerie's Panda model; without it the URDF's light wrist
    lets the regularised controllers stall). Start: the ``ready`` posture
    :data:`READY` at rest, the hand at ``[0.31, 0, 0.49]`` m pointing down.

Tasks
    1. ``hand pose``: frame ``panda_hand_tcp`` (between the fingertips) to ``GOAL = [0.55, 0,
       0.72]`` m, the gripper's approach axis along +x (:data:`GOAL_ROTATION`), along a
       minimum-jerk path over 3 s; Kp = 20 1/s^2, Kd = 2 sqrt(Kp);
    2. ``posture``: the ``ready`` posture, Kp = 10 1/s^2, Kd = 2 sqrt(Kp).

Shelf
    Two boards 2 cm thick, 0.40 m deep (front at ``x = 0.45`` m) and 0.60 m wide: the lower
    board's top at ``z = 0.575`` m, the upper board's bottom at ``z = 0.88`` m, so the slot is
    30.5 cm high around a goal 14.5 cm above the one and 16 cm below the other; the hand (fingers
    and wrist cover) spans 0.615..0.82 m at the goal, 4 and 6 cm from the boards. Ground at
    ``z = 0``. The slot is tight on purpose: with the lower board 3.5 cm lower, ``uf``, ``ghc`` and
    ``hqp`` learned from random starts all placed the hand (4 of 4 seeds each, 80 generations);
    at this height the straight way in grazes the lower board's edge, and from random starts
    ``uf`` placed it on 0 of 4 seeds, ``ghc`` 1 of 4, ``hqp`` 4 of 4 (measured while choosing it).

Fitness and success
    ``phi = -1/2 (sum_t |p_t - p*| / eps_max + sum_t |u_t|^2 / (2 u_max))`` with ``eps_max = 800 x 1
    m`` and ``u_max = 800 x sum_i tau_max,i^2 / 2``; -1 on a collision, a joint out of range or a
    torque above its limit. Accomplished: feasible and the hand within 1 cm of ``p*`` at the end
    (``reach_tolerance = 0.01`` m: placing, not reaching). 8 s at 10 ms; 4 RBFs per profile
    (centres 0, 2.67, 5.33, 8 s). Viscous joint friction 2 N.m.s/rad (unknown to the controllers).

Controllers
    ``uf`` and ``uf-qp``: resolved acceleration, lambda = 1000, ``uf`` cancelling the bias forces
    once. ``ghc``: ``alpha_01`` is the posture's priority over the pose. ``hqp``: two orders, the
    pose above the posture and the reverse, switched at learned times.

Manual profiles (``softprio evaluate panda-shelf --controller ...``), all feasible, only ``hqp``'s
within the 1 cm tolerance: ``uf`` pose logit 2, posture -2 (1.7 cm short, 5 mm from the lower
board); ``uf-qp`` pose 0, posture -6 (1.1 cm short); ``ghc`` posture priority logit -2
throughout (1.8 cm short, 4 mm from the lower board); ``hqp`` the pose above the posture
throughout (0.1 cm: the strict hierarchy places the hand; learning cannot improve it much).
"""

from __future__ import annotations

import numpy as np

from .. import robots
from ..fitness import ReachingFitness
from ..obstacles import Box, HalfSpace
from ..tasks import FramePoseTask, PostureTask
from .base import Scenario
from .registry import register
from .tuning import controller_options, squared_effort

#: The Panda's ``ready`` posture (franka_ros) [rad].
READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
GOAL = np.array([0.55, 0.0, 0.72])  # [m]
#: The gripper's approach axis (its z) along +x, its fingers' axis (y) along -y.
GOAL_ROTATION = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
FRONT, DEPTH, HALF_WIDTH, THICKNESS = 0.45, 0.40, 0.30, 0.02  # [m]
LOWER_TOP, UPPER_BOTTOM = 0.575, 0.88  # [m]
KP_POSE, KP_POSTURE = 20.0, 10.0  # [1/s^2]
HORIZON, DT, N_BASIS = 8.0, 0.01, 4
LAM = 1000.0
JOINT_DAMPING = 2.0  # [N.m.s/rad]
#: RBF logits, pose then posture (4 each).
MANUAL_UF = np.r_[np.full(N_BASIS, 2.0), np.full(N_BASIS, -2.0)]
MANUAL_UF_QP = np.r_[np.zeros(N_BASIS), np.full(N_BASIS, -6.0)]
MANUAL_GHC = np.full(N_BASIS, -2.0)
MANUAL_HQP = np.full(N_BASIS, -6.0)  # the first order (pose > posture) throughout


def shelf_boards() -> list[Box]:
    """The lower and the upper board."""
    centre_x, half = FRONT + DEPTH / 2.0, [DEPTH / 2.0, HALF_WIDTH, THICKNESS / 2.0]
    return [
        Box([centre_x, 0.0, LOWER_TOP - THICKNESS / 2.0], half, name="lower board"),
        Box([centre_x, 0.0, UPPER_BOTTOM + THICKNESS / 2.0], half, name="upper board"),
    ]


@register("panda-shelf")
def panda_shelf() -> Scenario:
    """The panda-shelf scenario (constants documented in this module)."""
    robot = robots.load("panda")
    n_steps = int(round(HORIZON / DT))
    tasks = [
        FramePoseTask(
            "panda_hand_tcp", GOAL, GOAL_ROTATION, kp=KP_POSE, kd=2.0 * np.sqrt(KP_POSE), duration=3.0, name="hand pose"
        ),
        PostureTask(READY, kp=KP_POSTURE, kd=2.0 * np.sqrt(KP_POSTURE), name="posture"),
    ]
    effort = squared_effort(robot)
    return Scenario(
        name="panda-shelf",
        robot=robot,
        tasks=tasks,
        q0=READY,
        fitness=ReachingFitness(GOAL, eps_max=n_steps * 1.0, u_max=n_steps * effort / 2.0),
        end_effector="panda_hand_tcp",
        horizon=HORIZON,
        dt=DT,
        obstacles=[*shelf_boards(), HalfSpace([0.0, 0.0, 1.0], 0.0, "ground")],
        n_basis=N_BASIS,
        manual_params={"uf": MANUAL_UF, "uf-qp": MANUAL_UF_QP, "ghc": MANUAL_GHC, "hqp": MANUAL_HQP},
        joint_damping=JOINT_DAMPING,
        reach_tolerance=0.01,
        controller_options=controller_options(LAM, [["hand pose", "posture"], ["posture", "hand pose"]]),
        description="Franka Panda turns its hand from pointing down to pointing into a shelf slot, between two "
        "boards (a 6-D pose task against the posture).",
    )
