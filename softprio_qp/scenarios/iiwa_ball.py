"""``iiwa-ball``: a KUKA iiwa holds its hand still while a ball flies through its elbow's place.

A time-varying obstacle and a repeller task. The arm holds its hand where it starts; a ball
crosses the workspace on a straight line that runs through the elbow. The hand's task and the
posture keep the elbow where it is; the repeller on the elbow pushes it away from the ball,
which the iiwa's seventh joint lets it do without moving the hand (the elbow turns about the
shoulder-wrist line). When, and how much, the repeller counts against the posture is what the
priorities decide: too early or too weak and the ball hits the arm, too strong and the hand
leaves its place.

Robot
    ``robots.load("iiwa")`` (pybullet_data's ``kuka_iiwa/model.urdf``). Start :data:`Q0`, the
    elbow (``lbr_iiwa_link_4``) at ``[0.237, 0, 0.707]`` m, the hand (``lbr_iiwa_link_7``) at
    ``[0.654, 0, 0.539]`` m.

Tasks
    1. ``hand``: ``lbr_iiwa_link_7`` held at its start position (regulation), Kp = 20 1/s^2,
       Kd = 2 sqrt(Kp);
    2. ``posture``: the start posture, Kp = 10 1/s^2;
    3. ``repel``: :class:`~softprio_qp.tasks.RepellerTask` on the elbow, safe distance
       :data:`SAFE` (centre to elbow), Kp = 50 1/s^2, Kd = 2 sqrt(Kp).

Ball
    :class:`~softprio_qp.obstacles.MovingSphere` of radius :data:`RADIUS`, from :data:`BALL_START`
    to :data:`BALL_END` between :data:`T_START` and :data:`T_END` (minimum jerk, 1 m/s at its
    fastest): it passes 10 cm above the elbow's start position at mid-time (2.75 s). Every link
    of the arm is checked against it, with a clearance of 1 cm (:data:`CLEARANCE`), and against
    the ground.

Fitness and success
    :class:`~softprio_qp.fitness.ReachingFitness` to the hand's start position:
    ``phi = -1/2 (sum_t |p_t - p*| / eps_max + sum_t |u_t|^2 / (2 u_max))``, ``eps_max = 600 x
    0.25 m`` (the hand's drift is the cost), ``u_max = 600 x sum_i tau_max,i^2 / 2``; -1 on a
    collision with the ball or the ground, a joint out of range or a torque above its limit.
    Accomplished: feasible and the hand within 2 cm of its place at the end. 6 s at 10 ms;
    5 RBFs per profile. Viscous joint friction 0.2 N.m.s/rad (unknown to the controllers).

Controllers
    ``uf`` and ``uf-qp``: resolved acceleration, lambda = 1000 (``uf`` cancelling the bias
    forces once). ``ghc``: its three pair priorities. ``hqp``: two orders, ``hand > repel >
    posture`` and ``hand > posture > repel``, switched at learned times.

Without the repeller the ball hits the upper arm at 2.5 s; with it too early, or against the hand,
a joint runs out of range. Manual profiles (``softprio evaluate iiwa-ball --controller ...``), each
accomplishing the mission: the repeller counts from about 1.5 s (``uf``, ``uf-qp``) or 3 s
(``ghc``) to 4.5 s; ``hqp`` ranks it above the posture around 3 s. ``uf`` ends 0.3 cm from the
hand's place, ``uf-qp`` 1.1 cm, ``ghc`` 0.9 cm, ``hqp`` 1.4 cm.
"""

from __future__ import annotations

import numpy as np

from .. import robots
from ..fitness import ReachingFitness
from ..obstacles import HalfSpace, MovingSphere
from ..tasks import FramePositionTask, PostureTask, RepellerTask
from .base import Scenario
from .registry import register
from .tuning import controller_options, squared_effort

Q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 1.0, 0.0])  # [rad]
HAND = np.array([0.654, 0.0, 0.539])  # where the hand starts and stays [m]
RADIUS = 0.08  # [m]
#: The robot's cover keeps 1 cm from the ball besides (a safety margin): learned motions end on
#: the boundary of what the check allows, and the pybullet replay follows them within 2-5 mm
#: RMS, so its states can cross that boundary by a fraction of a millimetre — with the
#: clearance, still about 1 cm from the ball itself.
CLEARANCE = 0.01  # [m]
#: The ball flies along y, 10 cm above the elbow's start: its cover and the ball's overlap by 6.7 cm.
BALL_START = np.array([0.24, 0.8, 0.81])  # [m]
BALL_END = np.array([0.24, -0.8, 0.81])  # [m]
T_START, T_END = 1.0, 4.5  # [s]
SAFE = 0.45  # ball centre to elbow [m]: the push begins about 0.4 s before the ball arrives
KP_HAND, KP_POSTURE, KP_REPEL = 20.0, 10.0, 50.0  # [1/s^2]
HORIZON, DT, N_BASIS = 6.0, 0.01, 5
LAM = 1000.0
#: Viscous joint friction [N.m.s/rad], a tenth of the other missions': the iiwa's wrist links
#: are light (pybullet_data's masses), and 2 N.m.s/rad stalls its sixth joint, whose inertia
#: it damps within one 10 ms step.
JOINT_DAMPING = 0.2
#: RBF logits (5 per profile over 6 s): hand, posture, repel.
MANUAL_UF = np.r_[np.full(N_BASIS, 4.0), np.full(N_BASIS, -2.0), [-8.0, 0.0, 0.0, 0.0, -8.0]]
MANUAL_UF_QP = np.r_[np.full(N_BASIS, 4.0), np.full(N_BASIS, -6.0), [-8.0, -2.0, -2.0, -2.0, -8.0]]
#: ghc pair priorities: posture under the hand, the repeller under the hand, and the repeller
#: over the posture from about 3 to 4.5 s.
MANUAL_GHC = np.r_[np.full(N_BASIS, -4.0), np.full(N_BASIS, -4.0), [-4.0, -4.0, 4.0, 4.0, -4.0]]
MANUAL_HQP = np.array([6.0, 2.0, -6.0, 2.0, 6.0])  # hand > repel > posture around 3 s


def ball() -> MovingSphere:
    """The ball and its flight."""
    return MovingSphere(BALL_START, BALL_END, RADIUS, T_START, T_END, name="ball", clearance=CLEARANCE)


@register("iiwa-ball")
def iiwa_ball() -> Scenario:
    """The iiwa-ball scenario (constants documented in this module)."""
    robot = robots.load("iiwa")
    n_steps = int(round(HORIZON / DT))
    flying = ball()
    tasks = [
        FramePositionTask("lbr_iiwa_link_7", HAND, kp=KP_HAND, kd=2.0 * np.sqrt(KP_HAND), name="hand"),
        PostureTask(Q0, kp=KP_POSTURE, kd=2.0 * np.sqrt(KP_POSTURE), name="posture"),
        RepellerTask("lbr_iiwa_link_4", flying, SAFE, kp=KP_REPEL, kd=2.0 * np.sqrt(KP_REPEL), name="repel"),
    ]
    effort = squared_effort(robot)
    return Scenario(
        name="iiwa-ball",
        robot=robot,
        tasks=tasks,
        q0=Q0,
        fitness=ReachingFitness(HAND, eps_max=n_steps * 0.25, u_max=n_steps * effort / 2.0),
        end_effector="lbr_iiwa_link_7",
        horizon=HORIZON,
        dt=DT,
        obstacles=[flying, HalfSpace([0.0, 0.0, 1.0], 0.0, "ground")],
        n_basis=N_BASIS,
        manual_params={"uf": MANUAL_UF, "uf-qp": MANUAL_UF_QP, "ghc": MANUAL_GHC, "hqp": MANUAL_HQP},
        joint_damping=JOINT_DAMPING,
        reach_tolerance=0.02,
        controller_options=controller_options(LAM, [["hand", "repel", "posture"], ["hand", "posture", "repel"]]),
        description="KUKA iiwa holds its hand still while a ball flies through its elbow's place (a moving "
        "obstacle, a repeller task).",
    )
