"""``jaco-wall``: the paper's Jaco mission (Sec. III-A) — reach a goal behind a wall.

Every constant of the mission is here, with why it was chosen. The paper does not give its
gains, wall geometry, ``eps_max`` or ``u_max``; they are ours, and the learned fitness is to be
compared with this scenario's own hand-tuned profile, not with the paper's absolute numbers.

Joint convention
    The paper gives joint angles in its own convention; the URDF (``j2s6s200`` of
    example-robot-data) uses Kinova's actuator angles, in which joints 2, 3 and 5 read pi
    [rad] when the arm is straight. We map ``q_urdf = PAPER_SIGN * q_paper + PAPER_OFFSET``
    with signs ``[+, -, -, +, +, +]`` and offsets ``[pi/2, pi, pi, 0, pi, 0]``: the paper's zero
    configuration is the arm straight up (inside every joint range, unlike the URDF's zero),
    and of the sign/offset choices that keep the posture ``[120, 116, 90, 0, 0, 0]`` deg inside
    the ranges this one puts the posture's end-effector and 4th link nearest the two Cartesian
    targets (0.33 m and 0.32 m away), i.e. the posture is a resting pose on the goal's side.
    Start: the zero configuration, at rest.

Tasks (paper Sec. III-A)
    1. end-effector position to ``GOAL = [0, -0.63, 0.7]`` m;
    2. 4th link (``j2s6s200_link_4``, the wrist) to ``[-0.31, -0.47, 0.58]`` m;
    3. joint posture ``[120, 116, 90, 0, 0, 0]`` deg (paper convention).
    Every target is approached along a minimum-jerk path over ``DURATION = 8 s``, so the
    references alone never ask for more than 1.875 x distance / 8 s: 0.49 rad/s for joint 1's
    2.1 rad, under the 0.63 rad/s limit. Gains: Kp = 30 (Cartesian) and 50 (posture) [1/s^2],
    Kd = 2 zeta sqrt(Kp) with zeta = 2 (overdamped: the three tasks' torques are summed, and
    their conflicts must not ring).

Controller (``uf``)
    ``N = M^-2`` (resolved acceleration) and ``lambda = 1000``; eq. 8 as the paper writes it
    (``bias="per-task"``: each ``u_i`` cancels the bias forces in its own task's range, scaled by
    ``alpha_i``). Under ``N = M^-1`` the manual profile cuts the wall, under ``N = I`` it leaves a
    joint range. ``lambda`` sets the end-effector task's steady miss: the task alone misses
    ``p*`` by 2.2 cm after 20 s at ``lambda = 100``, 0.4 cm at 1000, 0.2 cm at 1e6
    (``benchmarks/jaco_mission.py``); 1000 keeps the regularisation of eq. 6 and leaves a miss
    under the 2 cm the mission asks for.

Arm
    The model carries the drives' rotor inertia (``robots.JACO_ARMATURE``, an estimate: the URDF
    has none). This is why the arm used to stop short of the goal: with the URDF's bare wrist
    inertias (about 1e-3 kg m^2) the joint friction below is 1e2-1e4 times the inertial
    torques the tasks ask for, and the end-effector task alone, even at ``lambda = 1e6``, was
    still 7.4 cm short at 8 s and 2.9 cm at 20 s; with the armature, 2.2 cm and 0.2 cm. Viscous
    joint friction ``JOINT_DAMPING = [3, 3, 3, 1, 1, 1]`` N.m.s/rad in the simulator (an
    assumption: the URDF has none), unknown to the controller: without it, joints that no
    active task holds drift freely under the null-space torques.

Wall
    A box 1.2 m wide, 4 cm thick, 0.50 m tall, at ``y = -0.38`` m between the robot and the
    goal (the goal is 0.25 m behind it and 0.20 m above its top; the link-4 target is 8 cm above
    its top, so link 4 can lead the forearm over it). The paper gives no wall: this one makes
    the mission possible and hard. The end-effector task alone cuts it by 8.3 cm (with either
    bias rule), the posture's target puts the wrist inside it (a constant posture logit of -1
    or 0 instead of the manual's fading one collides), and of 125 hand-made profiles on a grid
    around the manual one, 38 were feasible. The height is not what stopped the arm short: at
    0.55 m (the previous release) learning from this manual profile also ends within 0.9 cm on
    seeds 0-9, but the manual profile itself clears that wall by 3 mm only. What mattered
    besides the armature is where CMA-ES starts: from the previous manual profile (which
    collides at 4.6 s under the model with armature) 1 of 10 seeds ended within 2 cm at 0.55 m
    and 5 of 10 at 0.50 m, the others keeping link 4 on to the end; its target is 4.6-5.7 cm
    from any configuration that puts the hand at ``p*`` (the two targets are incompatible), so
    a profile that keeps it on cannot reach. The
    ground is a half-space; the base link, fixed to the world, is not checked.

Fitness (paper Sec. III-A)
    ``phi = -1/2 (sum_t |p_t - p*| / eps_max + sum_t |u_t|^2 / (2 u_max))`` over the 2000
    steps with ``eps_max = 2000 x 1 m`` (a 1 m distance held throughout costs 1) and
    ``u_max = 2000 x |tau_max|^2 / 2`` (all joints at their torque limits throughout cost 1),
    -1 on a collision, a joint out of its range or a torque above its limit. Joint speeds are
    reported, not enforced (not among the paper's constraints).

Manual profiles (how they were tuned)
    By hand, in rounds of ``softprio evaluate jaco-wall`` over small grids of profiles. ``uf``:
    link 4 on for the first 5 s (logit 3, alpha 0.95) to lead the forearm over the wall, then
    off (logit -4 from 15 s: its target is incompatible with the goal); the end-effector off at
    first (logit -3), ramped to 0.98 from 10 s; the posture weak and fading (0.12 -> 0.02),
    since it is the only task that holds the null space early on but its target is in the wall.
    Fitness -0.1208, 5.0 cm from the wall, the hand 5.8 cm from ``p*`` at 20 s (the residual
    weights of eq. 8 hold it off): clearly improvable. ``uf-qp`` (a weighted least-squares
    objective, where only the weights' ratios matter): the same end-effector and link-4
    profiles with the posture at logit -6; -0.1112. ``ghc`` (pair priorities): the end-effector
    under link 4 for the first 5 s, then over it; over the posture throughout; link 4 mostly
    over the posture; -0.1323.
"""

from __future__ import annotations

import dataclasses
from typing import Any, cast

import numpy as np

from .. import robots
from ..contexts import ContextSpace, retarget_tasks, variant
from ..fitness import ReachingFitness
from ..obstacles import Box, HalfSpace
from ..randomisation import dynamics_space
from ..tasks import FramePositionTask, PostureTask
from .base import Scenario
from .registry import register

#: The plants the Jaco may really be (:func:`~softprio_qp.randomisation.dynamics_space`): each
#: body's mass and inertia within 20 % (Kinova publishes them; a payload or a cable changes them),
#: the armature and the friction within 30 % (both are estimates here), a delay of up to two
#: control steps (20 ms) and a torque noise of up to 0.2 N.m (1 % of the wrist's 20 N.m limit).
DYNAMICS: dict[str, Any] = {"mass": 0.2, "armature": 0.3, "friction": 0.3, "max_delay": 2, "noise": 0.2}

#: Paper joint angles -> URDF joint angles: ``q_urdf = PAPER_SIGN * q_paper + PAPER_OFFSET``.
PAPER_SIGN = np.array([1.0, -1.0, -1.0, 1.0, 1.0, 1.0])
PAPER_OFFSET = np.array([np.pi / 2, np.pi, np.pi, 0.0, np.pi, 0.0])

GOAL = np.array([0.0, -0.63, 0.7])  # [m] end-effector goal (task 1)
LINK4_TARGET = np.array([-0.31, -0.47, 0.58])  # [m] 4th link target (task 2)
POSTURE_PAPER_DEG = np.array([120.0, 116.0, 90.0, 0.0, 0.0, 0.0])  # [deg] task 3, paper convention

KP_CARTESIAN = 30.0  # [1/s^2]
KP_POSTURE = 50.0  # [1/s^2]
DAMPING_RATIO = 2.0
DURATION = 8.0  # [s] minimum-jerk transition of every reference
LAM = 1000.0
JOINT_DAMPING = np.array([3.0, 3.0, 3.0, 1.0, 1.0, 1.0])  # [N.m.s/rad]
WALL = Box(center=[0.0, -0.38, 0.25], half_extents=[0.6, 0.02, 0.25], name="wall")
#: RBF logits, 5 per task (centres at 0, 5, 10, 15, 20 s): end-effector, link 4, posture.
MANUAL_PARAMS = np.array([-3.0, 0.0, 3.0, 4.0, 4.0, 3.0, 3.0, -2.0, -4.0, -4.0, -2.0, -3.0, -4.0, -4.0, -4.0])
#: ``uf-qp``: the same end-effector and link-4 profiles, the posture nearly off (logit -6).
MANUAL_UF_QP = np.concatenate([MANUAL_PARAMS[:10], np.full(5, -6.0)])
#: ``ghc``: pair priorities alpha_01 (end-effector in link 4's null space), alpha_02
#: (end-effector in the posture's), alpha_12 (link 4 in the posture's), 5 logits each.
MANUAL_GHC = np.array([3.0, 2.0, 0.0, -3.0, -4.0, -4.0, -4.0, -4.0, -4.0, -4.0, -2.0, -2.0, -2.0, -2.0, -2.0])
#: ``hqp``: its two orders — link 4 above the end effector while the forearm passes the wall,
#: then the end effector first and link 4 last — and the schedule that switches at 4.5 s.
HQP_ORDERS = [["link 4", "end-effector", "posture"], ["end-effector", "posture", "link 4"]]
MANUAL_HQP = np.array([-6.0, 0.0, 6.0, 6.0, 6.0])


#: Contexts (``softprio learn jaco-wall --contexts K``): the goal anywhere in a 20 x 20 x 10 cm
#: box around ``GOAL`` and the wall shifted by up to 5 cm towards or away from the robot.
CONTEXT_NAMES = ("goal dx [m]", "goal dy [m]", "goal dz [m]", "wall dy [m]")
CONTEXT_LOW = np.array([-0.10, -0.10, -0.05, -0.05])
CONTEXT_HIGH = np.array([0.10, 0.10, 0.05, 0.05])


def with_context(scenario: Scenario, c: np.ndarray) -> Scenario:
    """The mission for context ``c = [goal dx, dy, dz, wall dy]`` [m]: the end-effector task's
    target and the fitness' goal move by ``(dx, dy, dz)``; the wall moves by ``dy_wall`` along
    ``y``, and the link-4 target with it (it is placed relative to the wall: 8 cm above its top,
    9 cm behind its centre plane)."""
    goal = GOAL + c[:3]
    shift = np.array([0.0, c[3], 0.0])
    tasks = retarget_tasks(scenario, {"end-effector": goal, "link 4": LINK4_TARGET + shift})
    wall = Box(center=WALL.center + shift, half_extents=WALL.half_extents, name="wall")
    obstacles = [wall, *[o for o in scenario.obstacles if o.name != "wall"]]
    fitness = dataclasses.replace(scenario.fitness, goal=goal)  # type: ignore[type-var]
    return cast("Scenario", variant(scenario, tasks=tasks, obstacles=obstacles, fitness=fitness))


def paper_to_urdf(angles_paper: np.ndarray) -> np.ndarray:
    """Map joint angles of the paper's convention [rad] to the URDF's [rad]."""
    return cast("np.ndarray", PAPER_SIGN * np.asarray(angles_paper, dtype=float) + PAPER_OFFSET)


@register("jaco-wall")
def jaco_wall() -> Scenario:
    """The jaco-wall scenario (every constant documented in this module)."""
    robot = robots.load("jaco")
    horizon, dt = 20.0, 0.01
    n_steps = int(round(horizon / dt))
    kd_cartesian = 2.0 * DAMPING_RATIO * np.sqrt(KP_CARTESIAN)
    kd_posture = 2.0 * DAMPING_RATIO * np.sqrt(KP_POSTURE)
    tasks = [
        FramePositionTask(
            "j2s6s200_end_effector", GOAL, kp=KP_CARTESIAN, kd=kd_cartesian, duration=DURATION, name="end-effector"
        ),
        FramePositionTask(
            "j2s6s200_link_4", LINK4_TARGET, kp=KP_CARTESIAN, kd=kd_cartesian, duration=DURATION, name="link 4"
        ),
        PostureTask(
            paper_to_urdf(np.deg2rad(POSTURE_PAPER_DEG)),
            kp=KP_POSTURE,
            kd=kd_posture,
            duration=DURATION,
            name="posture",
        ),
    ]
    torque_scale = float(np.sum(np.asarray(robot.effort_limit) ** 2))  # |tau_max|^2 [N^2 m^2]
    fitness = ReachingFitness(GOAL, eps_max=n_steps * 1.0, u_max=n_steps * torque_scale / 2.0)
    return Scenario(
        name="jaco-wall",
        robot=robot,
        tasks=tasks,
        q0=paper_to_urdf(np.zeros(6)),
        fitness=fitness,
        end_effector="j2s6s200_end_effector",
        horizon=horizon,
        dt=dt,
        obstacles=[WALL, HalfSpace([0.0, 0.0, 1.0], 0.0, "ground")],
        constraints=("collision", "joint-limit", "torque-limit"),
        n_basis=5,
        manual_params={"uf": MANUAL_PARAMS, "uf-qp": MANUAL_UF_QP, "ghc": MANUAL_GHC, "hqp": MANUAL_HQP},
        joint_damping=JOINT_DAMPING,
        controller_options={
            "uf": {"metric": "resolved-acceleration", "lam": LAM},
            "uf-qp": {"metric": "resolved-acceleration", "lam": LAM},
            "hqp": {"orders": HQP_ORDERS},
        },
        description="Kinova Jaco reaching a goal behind a wall (Modugno et al. 2016, Sec. III-A).",
        contexts=ContextSpace(CONTEXT_NAMES, CONTEXT_LOW, CONTEXT_HIGH, with_context, n_held_out=20),
        dynamics=dynamics_space(robot, **DYNAMICS),
    )
