"""``kuka-table``: the paper's UF-vs-GHC comparison (Sec. III-D) — reach beneath a plate.

The scene is the authors' own (their MATLAB toolbox ``serena-ivaldi/learnOptimWBC``: the setup
files ``matlab/TestResults/scenarios/lbr_scenario5.1.txt``, ``matlab/TestResults/back_data/
LBR4p9.0.m`` and ``matlab/Exe/AllRuntimeParameters.m``; facts read from them, no code): the
7-DOF KUKA LWR 4+ (``robots.load("kuka_lwr")``, our URDF from KUKA's specification) starts at
rest in its zero configuration, the arm straight up, and must bring its flange to
``p* = [0.6, 0, 0.15]`` m, 0.20 m beyond the far edge of a horizontal plate at ``z = 0.25`` m
(``x = 0.15..0.40`` m, ``y = -0.20..0.20`` m) and 0.10 m below it, touching neither the plate
nor the ground. Two tasks, both set-point *regulation* (PD attractors, no tracked path): the
flange to ``p*`` and the posture ``[0, 90, 0, -90, 0, 90, 0]`` deg. 10 s; 5 RBFs per profile.

The authors test collisions of the end effector (and penalise the elbow) only; we test every
link's cover, which is stricter and changes the mission: the posture target lays the upper arm
horizontal at the shoulder's height, 6 cm above the plate, so that link 2 and link 3 (6.5 cm in
radius) rest *in* the plate. A posture that wins at the end collides; learning must find when
to let it go.

Constants the paper and the files leave open, and why:

* plate: 1 cm thick, centred on ``z = 0.25`` m (the files' plate has no thickness; a solid is
  what the cover's signed distance needs, and 5 mm either side keeps the surface where the
  files put it);
* gains: Kp = 20 (flange) and 3 (posture) 1/s^2, Kd = 2 sqrt(Kp) (critical damping, as in the
  files). The files' posture gain is twice the flange's; with every link checked, a posture as
  strong as the flange task pulls the upper arm into the plate from every random start (0 of 40
  random profiles feasible at a posture Kp of 10 to 50, 36 of 40 at 3), a weak one leaves it the
  redundancy to shape;
* horizon 10 s at 10 ms (1000 steps; the files integrate at 1 ms); viscous joint friction
  2 N.m.s/rad (an assumption, unknown to the controllers);
* fitness ``phi = -1/2 (sum_t |p_t - p*| / eps_max + max_t |u_t|_inf / u_max)`` with
  ``eps_max = 1000 x 1 m`` (the mean distance [m]) and ``u_max = 176 N.m`` (the largest joint
  torque limit); -1 on a collision, a joint out of range or a torque above its limit in
  ``kuka-table``, on a collision only in ``kuka-table-paper`` (the paper's rule for this
  experiment: "-1 on collision");
* ``uf``: resolved acceleration (``N = M^-2``), lambda = 1000, and the bias forces cancelled
  once (``bias="once"``). Under eq. 8's per-task cancellation (``--option bias=per-task``) the
  weighted sum compensates gravity by ``sum_i alpha_i`` of it, and with the weak posture the arm
  sags: from random starts at exploration 0.1, 4 of 10 runs reached ``p*`` within 2 cm against
  9 of 10 with ``once`` (measured while choosing these constants);
* ``ghc``: identity metric; its pair priority ``alpha_01`` is the posture's priority over the
  flange task (``alpha_10 = 1 - alpha_01``), no activation profiles.

Manual profiles (tuned by hand with ``softprio evaluate kuka-table --controller ...``), each
feasible and each leaving the hand short, so that learning has work to do: ``uf``, the flange
task ramped in over the first 2.5 s with the posture at half weight (logit 0) throughout (the
hand 10 cm short); ``uf-qp``, the flange at logit 0 and the posture at -4 (only the weights'
ratio matters in its least-squares objective; 7.7 cm short); ``ghc``, equal priority
(``alpha_01 = 0.5``) throughout (9.9 cm short).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import robots
from ..fitness import ReachingFitness
from ..obstacles import Box, HalfSpace
from ..randomisation import dynamics_space
from ..tasks import FramePositionTask, PostureTask
from .base import Scenario
from .registry import register

#: The plants the LWR may really be (:func:`~softprio_qp.randomisation.dynamics_space`): the link
#: inertias within 20 % (KUKA does not publish them; ours are an estimate), the armature and the
#: friction within 30 %, a delay of up to two control steps (20 ms), a torque noise of up to 0.5 N.m
#: (1.3 % of the wrist's 38 N.m limit).
DYNAMICS: dict[str, Any] = {"mass": 0.2, "armature": 0.3, "friction": 0.3, "max_delay": 2, "noise": 0.5}

GOAL = np.array([0.6, 0.0, 0.15])  # [m]
POSTURE_DEG = np.array([0.0, 90.0, 0.0, -90.0, 0.0, 90.0, 0.0])  # [deg]
#: The authors' plate (x 0.15..0.40, y -0.2..0.2 m at z = 0.25 m), 1 cm thick.
PLATE = Box(center=[0.275, 0.0, 0.25], half_extents=[0.125, 0.20, 0.005], name="plate")
KP_FLANGE, KP_POSTURE = 20.0, 3.0  # [1/s^2]
JOINT_DAMPING = 2.0  # [N.m.s/rad]
LAM = 1000.0  # uf / uf-qp regularisation
#: RBF logits, 5 per profile over 10 s (centres 0, 2.5, 5, 7.5, 10 s): flange, then posture.
MANUAL_UF = np.array([-2.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
MANUAL_UF_QP = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -4.0, -4.0, -4.0, -4.0, -4.0])
MANUAL_GHC = np.zeros(5)


@register("kuka-table")
def kuka_table() -> Scenario:
    """The kuka-table scenario (constants documented in this module): -1 on a collision, a
    joint out of its range or a torque above its limit, as for the Jaco."""
    return _kuka_table("kuka-table", ("collision", "joint-limit", "torque-limit"))


@register("kuka-table-paper")
def kuka_table_paper() -> Scenario:
    """kuka-table under the paper's own rule for this experiment: -1 on a collision only (joint
    ranges and torques reported as margins, not enforced)."""
    return _kuka_table("kuka-table-paper", ("collision",))


def _kuka_table(name: str, constraints: tuple[str, ...]) -> Scenario:
    robot = robots.load("kuka_lwr")
    horizon, dt = 10.0, 0.01
    n_steps = int(round(horizon / dt))
    tasks = [
        FramePositionTask("lwr_flange", GOAL, kp=KP_FLANGE, kd=2.0 * np.sqrt(KP_FLANGE), name="flange"),
        PostureTask(np.deg2rad(POSTURE_DEG), kp=KP_POSTURE, kd=2.0 * np.sqrt(KP_POSTURE), name="posture"),
    ]
    fitness = ReachingFitness(GOAL, eps_max=n_steps * 1.0, u_max=float(np.max(robot.effort_limit)), effort="max-inf")
    return Scenario(
        name=name,
        robot=robot,
        tasks=tasks,
        q0=np.zeros(robot.nv),
        fitness=fitness,
        end_effector="lwr_flange",
        horizon=horizon,
        dt=dt,
        obstacles=[PLATE, HalfSpace([0.0, 0.0, 1.0], 0.0, "ground")],
        constraints=constraints,
        n_basis=5,
        manual_params={"uf": MANUAL_UF, "uf-qp": MANUAL_UF_QP, "ghc": MANUAL_GHC, "hqp": np.zeros(5)},
        joint_damping=JOINT_DAMPING,
        controller_options={
            "uf": {"metric": "resolved-acceleration", "lam": LAM, "bias": "once"},
            "uf-qp": {"metric": "resolved-acceleration", "lam": LAM},
            "ghc": {"metric": "identity"},
            "hqp": {"orders": [["flange", "posture"]]},
        },
        dynamics=dynamics_space(robot, **DYNAMICS),
        description="KUKA LWR 4+ from straight up to a goal beneath a plate (Modugno et al. 2016, Sec. III-D; "
        "the authors' scene), "
        + ("-1 on a collision only (the paper's rule)." if constraints == ("collision",) else "every limit enforced."),
    )
