"""``ur5-via``: a UR5 passes a via point beside a pole, then reaches a goal behind it — task sequencing.

The paper's motivating case: two tasks that must come one after the other. The UR5's hand
starts on one side of a pole and must end on the other side; the straight way runs through the
pole, so the hand is to pass a via point in front of it first. Each target is its own task, a
set-point regulation (PD attractor) with no time in it: which one acts, and when, is all the
priorities' doing. Both at once pull the hand toward the pole's corner; the goal alone cuts
straight through the pole; the via point alone never ends at the goal.

Robot
    ``robots.load("ur5")`` (example-robot-data). Start :data:`Q0` at rest, the hand
    (``tool0``) at ``[0.600, -0.300, 0.230]`` m.

Tasks
    1. ``via``: ``tool0`` to ``VIA = [0.42, -0.05, 0.23]`` m; Kp = 20 1/s^2, Kd = 2 sqrt(Kp);
    2. ``goal``: ``tool0`` to ``GOAL = [0.60, 0.22, 0.23]`` m; same gains;
    3. ``posture``: the start posture, Kp = 3 1/s^2 (it holds the redundancy: the wrist's
       roll and the elbow).

Pole
    A square post 8 cm wide from the ground to 1 m, centred at ``x = 0.62``, ``y = -0.05`` m.
    The straight way from the start to the goal (``x = 0.60``) runs through it; the via point
    is 16 cm in front of its face. The UR5's cover is not checked against a floor: its upper
    arm's capsule (around the link's mesh, a conservative bound) reaches 2.6 cm below the base
    plane in every posture, and the shoulder's clearance to a floor does not depend on the
    posture.

Fitness and success
    :class:`~softprio_qp.fitness.ViaPointFitness`: ``phi = -1/2 (sum_t |p_t - g_t| / eps_max + sum_t
    |u_t|^2 / (2 u_max))``, ``g_t`` the via point until the hand passes within 3 cm of it, then
    the goal; ``eps_max = 600 x 1 m``, ``u_max = 600 x sum_i tau_max,i^2 / 2``; -1 on a collision, a
    joint out of range or a torque above its limit. Accomplished: feasible, the via point
    passed, and the hand within 2 cm of the goal at the end. 6 s at 10 ms; 5 RBFs per profile
    (centres 0, 1.5, 3, 4.5, 6 s). Viscous joint friction 2 N.m.s/rad (unknown to the controllers).

Controllers
    ``uf`` and ``uf-qp``: resolved acceleration, lambda = 1000, ``uf`` cancelling the bias forces
    once. ``ghc``: its three pair priorities (via over goal, via over posture, goal over
    posture). ``hqp``: two orders, ``via > goal > posture`` and ``goal > via > posture``, switched
    at a learned time — the strict hierarchy's own way of sequencing.

Manual profiles (``softprio evaluate ur5-via --controller ...``): the via task first, the goal
from about 3 s on. ``uf`` (1.6 cm from the goal), ``uf-qp`` (1.1 cm) and ``hqp`` (0.0 cm, the
order switching at about 2 s) accomplish the mission. No hand-made ``ghc`` profile we tried
does: those that let the goal take over early cut the pole's corner with the forearm, and the
best feasible one (posture over via) ends 2.4 cm from the goal, outside the 2 cm tolerance.
"""

from __future__ import annotations

import numpy as np

from .. import robots
from ..fitness import ViaPointFitness
from ..obstacles import Box
from ..tasks import FramePositionTask, PostureTask
from .base import Scenario
from .registry import register
from .tuning import controller_options, squared_effort

Q0 = np.array([-0.629, -1.079, 1.516, -2.155, -1.555, 0.0])  # [rad]
VIA = np.array([0.42, -0.05, 0.23])  # [m]
GOAL = np.array([0.60, 0.22, 0.23])  # [m]
POLE = Box(center=[0.62, -0.05, 0.5], half_extents=[0.04, 0.04, 0.5], name="pole")
KP_HAND, KP_POSTURE = 20.0, 3.0  # [1/s^2]
PASS_RADIUS = 0.03  # [m]
HORIZON, DT, N_BASIS = 6.0, 0.01, 5
LAM = 1000.0
JOINT_DAMPING = 2.0  # [N.m.s/rad]
#: RBF logits (5 per profile over 6 s): via, goal, posture.
MANUAL_UF = np.r_[[4.0, 2.0, -4.0, -4.0, -4.0], [-4.0, -4.0, 0.0, 3.0, 3.0], np.full(N_BASIS, -2.0)]
MANUAL_UF_QP = np.r_[[4.0, 4.0, 2.0, -4.0, -6.0], [-4.0, -4.0, -4.0, 4.0, 4.0], np.full(N_BASIS, -5.0)]
#: ghc pair priorities: via over goal (high early, low late), via over posture, goal over posture.
MANUAL_GHC = np.r_[[-6.0, -6.0, -6.0, 4.0, 6.0], np.full(N_BASIS, 6.0), np.full(N_BASIS, -6.0)]
MANUAL_HQP = np.array([-6.0, -6.0, 6.0, 6.0, 6.0])  # via > goal, then goal > via from about 2 s


@register("ur5-via")
def ur5_via() -> Scenario:
    """The ur5-via scenario (constants documented in this module)."""
    robot = robots.load("ur5")
    n_steps = int(round(HORIZON / DT))
    kd = 2.0 * np.sqrt(KP_HAND)
    tasks = [
        FramePositionTask("tool0", VIA, kp=KP_HAND, kd=kd, name="via"),
        FramePositionTask("tool0", GOAL, kp=KP_HAND, kd=kd, name="goal"),
        PostureTask(Q0, kp=KP_POSTURE, kd=2.0 * np.sqrt(KP_POSTURE), name="posture"),
    ]
    effort = squared_effort(robot)
    fitness = ViaPointFitness(
        GOAL, eps_max=n_steps * 1.0, u_max=n_steps * effort / 2.0, via=VIA[None, :], pass_radius=PASS_RADIUS
    )
    return Scenario(
        name="ur5-via",
        robot=robot,
        tasks=tasks,
        q0=Q0,
        fitness=fitness,
        end_effector="tool0",
        horizon=HORIZON,
        dt=DT,
        obstacles=[POLE],
        n_basis=N_BASIS,
        manual_params={"uf": MANUAL_UF, "uf-qp": MANUAL_UF_QP, "ghc": MANUAL_GHC, "hqp": MANUAL_HQP},
        joint_damping=JOINT_DAMPING,
        reach_tolerance=0.02,
        controller_options=controller_options(LAM, [["via", "goal", "posture"], ["goal", "via", "posture"]]),
        description="UR5 passes a via point in front of a pole, then reaches a goal behind it (task sequencing).",
    )
