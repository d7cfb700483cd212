"""``icub-table``: a humanoid with a dozen tasks — the iCub's hands over and under a table.

The paper closes with scaling up to humanoids that "usually require a dozen of tasks"; this is
that mission, ours (the paper has none). Every constant is here, with why it was chosen.

Robot
    ``robots.load("icub")``: the iCub of example-robot-data, root link fixed, legs locked
    straight: torso 3 + left arm 7 + neck 3 + right arm 7 = 20 joints (estimated drive
    inertias; see :data:`softprio_qp.robots.ICUB_ARMATURE`). The robot faces ``-x``; ``+y`` is
    its right. It starts at rest in ``HOME``: upper arms forward and out, elbows bent, both
    hands in front of the chest above the table's front edge.

Table
    A top 2 cm thick, its upper face at ``z = 0.09`` m, from ``x = -0.24`` m (front edge, 9 cm
    in front of the hands' start) to ``-0.64`` m, 0.9 m wide. The right hand goes over it, the
    left under it: the left hand has to come down past the front edge, which the straight line
    to its goal cuts. The first design (the top at ``z = 0.21`` m, the right goal 10 cm above it)
    could not be accomplished: the iCub's forearm points up from the elbow, so a hand 10 cm
    above the top leaves the forearm in it, and raising the elbow runs ``r_shoulder_pitch``
    (which starts 0.2 rad from its lower limit) out of its range; none of the standard
    benchmark's 30 learned runs ended within 2 cm of the goal (median misses 4.5 to 7.9 cm,
    ``uf`` and ``uf-qp``, the 2026-12-17 run of ``softprio bench standard``).

Tasks (12; minimum-jerk references over ``DURATION``)
    1. right hand (``r_hand``) to ``R_GOAL``, 19 cm above the table top;
    2. left hand (``l_hand``) to ``L_GOAL``, 7 cm under the table top's underside;
    3. right elbow out: ``r_elbow_1`` to 7 cm outside its start;
    4. left elbow out, the mirror image;
    5. gaze: the head's forward axis towards the right hand's reference path (:class:`GazeTask`);
    6. torso upright: the three torso joints to zero;
    7. neck level: ``neck_roll`` to zero;
    8. right wrist neutral, 9. left wrist neutral (their three joints to zero);
    10. posture: every joint to ``HOME``;
    11. joint-limit margin: every joint to the middle of its range (weak);
    12. head steady: the head's position held where it starts.
    The per-step cost table (``benchmarks/icub.py``) uses the first 6 to 12.

Self-collision
    The hands against the chest, the torso and the head, and the two hands and forearms against
    each other (cover spheres, as for obstacles; links fixed to the world — the locked legs —
    are not covered). Not the forearms against the chest: the chest's capsule (radius 12.7 cm,
    the cover of a wide, flat mesh) already reaches the forearms in the start posture, where
    the meshes are centimetres apart. The cover is built from the kinematic chain
    (:func:`softprio_qp.robots._icub_segments`), in pybullet too (its collision shapes are those
    capsules). The URDF's COLLADA meshes are ``Y_UP`` and were read raw, up to 30 cm off their
    links; they are now turned upright on loading (:mod:`softprio_qp.robots.collada`) and the
    replays draw them on their links, but the cover stays the skeleton's.

Fitness
    ``phi = -1/2 (sum_t (|p_r - p_r*| + |p_l - p_l*|) / eps_max + sum_t |u_t|^2 / (2 u_max))``
    with ``eps_max = T x 1 m`` and ``u_max = T |tau_max|^2 / 2``: both hands' distances (the right
    hand is the scenario's end effector, the left a fitness frame), -1 on a collision (the
    table, the ground plane under the feet, or self), a joint out of its range or a torque
    above its limit.

Controllers
    ``uf``: ``N = M^-2``, ``lambda = 1000``, as for jaco-wall, but with the bias forces cancelled
    once (``bias="once"``) instead of per task (eq. 8): with a dozen tasks whose weights fade,
    eq. 8 leaves the joints that no active task holds to fall under gravity (the neck pitched
    to 1.9 rad, outside its range, with the gaze task at 0.95 and the others near 0).
    ``uf-qp``: the same metric and lambda. ``ghc``: the ranking parametrisation (``pairs=
    "ranking"``: 12 level profiles instead of 66 pair profiles); compiled, its projector sums
    are hand-written C (:mod:`~softprio_qp.controllers.ghc_kernel`), about 3x ``uf``'s step
    (``docs/speed.md``). ``hqp``: :data:`HQP_ORDERS`, five levels of several tasks each, the
    joint limits above them all (its level 0); the self-collision pairs are not a level (no
    controller here has a self-collision task): the elbows-out level keeps the forearms off
    the body and the table.

Manual profile (``uf``, ``uf-qp`` and ``ghc``, 5 logits per task in ``TASK_NAMES`` order; ``hqp``: its
schedule, the first order until about 1 s, then the second: feasible, the right hand 0.5 mm from
its goal, fitness -0.039, in Pinocchio)
    Tuned by hand with ``softprio evaluate icub-table``: both hands ramped in; the elbows out,
    gaze, torso, neck, wrists, posture, joint-limit margin and head steadiness on for the first
    two centres (the elbows and the margin hold the arms clear of the table and of the limits
    while the hands set off), then all of them at logit -5 from 4 s on, so that the hands are
    not pulled off their goals: the right hand ends 0.8 cm from its goal with ``uf``, 3.2 cm
    with ``uf-qp``. With the late logits at -1 to -2 (this module's first profile) the hands
    stayed about 5 cm short. ``ghc`` reads the same logits as its task levels (the ranking
    parametrisation): feasible, the right hand 0.45 cm from its goal, fitness -0.0523 (with the
    table and goals as redesigned; on the first design they made a forearm touch the table).

Success test
    The right hand (the end effector) within 2 cm of ``R_GOAL`` at the end of a feasible
    episode (:meth:`~softprio_qp.scenarios.Scenario.reached`); the left hand's distance is in
    the fitness, not in the test.
"""

from __future__ import annotations

from typing import cast

import numpy as np

from .. import robots
from ..fitness import ReachingFitness
from ..obstacles import Box, HalfSpace
from ..tasks import FramePositionTask, GazeTask, JointTask, PostureTask
from .base import Scenario
from .registry import register

#: Start posture [rad] (joints not named are zero).
HOME = {
    "l_shoulder_pitch": -0.1, "l_shoulder_roll": 0.5, "l_elbow": 0.6,
    "r_shoulder_pitch": -1.45, "r_shoulder_roll": 0.4, "r_elbow": 1.85,
}  # fmt: skip
TABLE = Box(center=[-0.44, 0.0, 0.08], half_extents=[0.20, 0.45, 0.01], name="table")
GROUND = HalfSpace([0.0, 0.0, 1.0], -0.6, "ground")  # [m] under the locked feet
R_GOAL = np.array([-0.26, 0.16, 0.28])  # [m] over the table
L_GOAL = np.array([-0.27, -0.16, 0.0])  # [m] under the table
ELBOW_OUT = 0.07  # [m] how far out each elbow is asked to go
KP_HAND, KP_ELBOW, KP_GAZE, KP_JOINT = 30.0, 20.0, 20.0, 20.0  # [1/s^2]
DAMPING_RATIO = 2.0
DURATION = 4.0  # [s]
HORIZON, DT = 8.0, 0.01  # [s]
LAM = 1000.0
JOINT_DAMPING = 0.5  # [N.m.s/rad] viscous friction of the simulated joints, unknown to the controller
#: The order of the tasks (and of the manual profile's blocks).
TASK_NAMES = (
    "right hand", "left hand", "right elbow out", "left elbow out", "gaze", "torso upright", "neck level",
    "right wrist", "left wrist", "posture", "joint-limit margin", "head steady",
)  # fmt: skip
SELF_COLLISION = [
    (f"{side}_{part}", body) for side in ("l", "r") for part in ("hand", "forearm") for body in ("chest", "head")
] + [("l_hand", "r_hand"), ("l_forearm", "r_forearm"), ("l_hand", "r_forearm"), ("r_hand", "l_forearm")]
#: RBF logits, 5 per task (centres 0, 2, 4, 6, 8 s), in ``TASK_NAMES`` order.
MANUAL_UF = np.array(
    [
        [0.0, 2.0, 3.0, 3.0, 3.0],  # right hand
        [-2.0, 0.0, 2.0, 3.0, 3.0],  # left hand
        [0.0, 0.0, -5.0, -5.0, -5.0],  # right elbow out
        [1.0, 1.0, -5.0, -5.0, -5.0],  # left elbow out
        [-1.0, -1.0, -5.0, -5.0, -5.0],  # gaze
        [1.0, 0.0, -5.0, -5.0, -5.0],  # torso upright
        [-1.0, -1.0, -5.0, -5.0, -5.0],  # neck level
        [-1.0, -1.0, -5.0, -5.0, -5.0],  # right wrist
        [-1.0, -1.0, -5.0, -5.0, -5.0],  # left wrist
        [-2.0, -2.0, -5.0, -5.0, -5.0],  # posture
        [0.0, 0.0, -5.0, -5.0, -5.0],  # joint-limit margin
        [-2.0, -2.0, -5.0, -5.0, -5.0],  # head steady
    ]
).ravel()


#: The strict hierarchy's orders (``hqp``), five levels each, highest first; the joint limits
#: are above every task (its level 0). First the arms clear of the table and of the body (the
#: elbows out) on an upright torso, then the hands, then the head (gaze, neck, steadiness), the
#: wrists, and the posture with the joint-limit margin (both span the joint space, so they end
#: the stack); second, the hands first. The levels hold 9, 6, 7, 6 and 40 rows for 20 joints:
#: the head's level gets what the arms leave, the wrists' and the posture's only what is left
#: after it (at most the regularisation's least-norm choice).
HQP_ORDERS = [
    [
        ["right elbow out", "left elbow out", "torso upright"], ["right hand", "left hand"],
        ["gaze", "neck level", "head steady"], ["right wrist", "left wrist"], ["posture", "joint-limit margin"],
    ],
    [
        ["right hand", "left hand"], ["right elbow out", "left elbow out", "torso upright"],
        ["gaze", "neck level", "head steady"], ["right wrist", "left wrist"], ["joint-limit margin", "posture"],
    ],
]  # fmt: skip
#: Its schedule (5 logits): the first order until about 1 s, the second after it.
MANUAL_HQP = np.array([-6.0, 0.0, 6.0, 6.0, 6.0])


def home(robot: robots.Robot) -> np.ndarray:
    """The start posture as joint angles (nv,) [rad]."""
    return np.array([HOME.get(name, 0.0) for name in robot.joint_names])


def icub_tasks(robot: robots.Robot, n_tasks: int = 12) -> list:  # type: ignore[type-arg]
    """The first ``n_tasks`` tasks of the mission (6 to 12), bound later by the scenario."""
    import pinocchio as pin

    if not 1 <= n_tasks <= len(TASK_NAMES):
        raise ValueError(f"n_tasks must be in 1..{len(TASK_NAMES)}, got {n_tasks}")

    def kd(kp: float) -> float:
        return cast("float", 2.0 * DAMPING_RATIO * np.sqrt(kp))

    q0 = home(robot)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)

    def start(frame: str) -> np.ndarray:
        return cast("np.ndarray", data.oMf[robot.frame_id(frame)].translation.copy())

    out = np.array([0.0, ELBOW_OUT, 0.0])
    mid = (np.asarray(robot.lower) + np.asarray(robot.upper)) / 2.0
    wrist = ("wrist_prosup", "wrist_pitch", "wrist_yaw")
    gains = {"duration": DURATION}
    r_elbow, l_elbow, head = start("r_elbow_1") + out, start("l_elbow_1") - out, start("head")
    torso = ["torso_pitch", "torso_roll", "torso_yaw"]
    tasks = [
        FramePositionTask("r_hand", R_GOAL, kp=KP_HAND, kd=kd(KP_HAND), name="right hand", **gains),
        FramePositionTask("l_hand", L_GOAL, kp=KP_HAND, kd=kd(KP_HAND), name="left hand", **gains),
        FramePositionTask("r_elbow_1", r_elbow, kp=KP_ELBOW, kd=kd(KP_ELBOW), name="right elbow out", **gains),
        FramePositionTask("l_elbow_1", l_elbow, kp=KP_ELBOW, kd=kd(KP_ELBOW), name="left elbow out", **gains),
        GazeTask(
            "head",
            np.array([-1.0, 0.0, 0.0]),
            R_GOAL,
            follow="r_hand",
            kp=KP_GAZE,
            kd=kd(KP_GAZE),
            name="gaze",
            **gains,
        ),
        JointTask(torso, np.zeros(3), kp=KP_JOINT, kd=kd(KP_JOINT), name="torso upright", **gains),
        JointTask(["neck_roll"], np.zeros(1), kp=KP_JOINT, kd=kd(KP_JOINT), name="neck level", **gains),
        JointTask([f"r_{w}" for w in wrist], np.zeros(3), kp=KP_JOINT, kd=kd(KP_JOINT), name="right wrist", **gains),
        JointTask([f"l_{w}" for w in wrist], np.zeros(3), kp=KP_JOINT, kd=kd(KP_JOINT), name="left wrist", **gains),
        PostureTask(q0, kp=KP_JOINT, kd=kd(KP_JOINT), name="posture", **gains),
        PostureTask(mid, kp=5.0, kd=kd(5.0), name="joint-limit margin", **gains),
        FramePositionTask("head", head, kp=KP_ELBOW, kd=kd(KP_ELBOW), name="head steady", **gains),
    ]
    return tasks[:n_tasks]


def icub_table_scenario(n_tasks: int = 12, horizon: float = HORIZON) -> Scenario:
    """The mission with its first ``n_tasks`` tasks (the registered one has all 12)."""
    robot = robots.load("icub")
    n_steps = int(round(horizon / DT))
    torque_scale = float(np.sum(np.asarray(robot.effort_limit) ** 2))
    fitness = ReachingFitness(
        np.concatenate([R_GOAL, L_GOAL]), eps_max=n_steps * 1.0, u_max=n_steps * torque_scale / 2.0
    )
    manual = MANUAL_UF[: 5 * n_tasks]
    return Scenario(
        name="icub-table" if n_tasks == len(TASK_NAMES) else f"icub-table-{n_tasks}",
        robot=robot,
        tasks=icub_tasks(robot, n_tasks),
        q0=home(robot),
        fitness=fitness,
        end_effector="r_hand",
        fitness_frames=("l_hand",),
        horizon=horizon,
        dt=DT,
        obstacles=[TABLE, GROUND],
        self_collision=SELF_COLLISION,
        constraints=("collision", "joint-limit", "torque-limit"),
        n_basis=5,
        manual_params={
            "uf": manual,
            "uf-qp": manual,
            "ghc": manual,
            **({"hqp": MANUAL_HQP} if n_tasks == len(TASK_NAMES) else {}),
        },
        joint_damping=JOINT_DAMPING,
        controller_options={
            "uf": {"metric": "resolved-acceleration", "lam": LAM, "bias": "once"},
            "uf-qp": {"metric": "resolved-acceleration", "lam": LAM},
            "ghc": {"pairs": "ranking"},
            **({"hqp": {"orders": HQP_ORDERS}} if n_tasks == len(TASK_NAMES) else {}),
        },
        description="iCub (20 joints, legs locked): right hand over a table, left hand under it, 12 tasks.",
    )


@register("icub-table")
def icub_table() -> Scenario:
    """The icub-table scenario (every constant documented in this module)."""
    return icub_table_scenario()
