"""A robot the package does not ship, end to end: a UR10 on the floor reaching past a crate.

Run it as the ``softprio`` command with this mission registered (the docs' page "Your own
robot, end to end" runs each of these)::

    python examples/own_robot.py check-robot                 # its cover, against coal
    python examples/own_robot.py learn ur10-crate --generations 40 --out runs/ur10
    python examples/own_robot.py replay runs/ur10
    python examples/own_robot.py export runs/ur10 --c runs/ur10/c --check-random 200
    python examples/own_robot.py bench examples/own_robot_suite.json --out runs/ur10-bench

``check-robot`` without a robot checks this module's UR10. The module registers the robot and
the mission when imported, so the worker processes of ``--workers 2`` find them too.
"""

from __future__ import annotations

import sys

import numpy as np

import softprio_qp as sp
from softprio_qp.cli import main
from softprio_qp.robots import example_robot_data_dir, example_robot_urdf

#: The UR10 of example-robot-data (Universal Robots' published kinematics, masses and limits).
URDF = example_robot_urdf("ur_description/urdf/ur10_robot.urdf")
#: [m] each link covered by balls fitted to its meshes, none reaching more than this past the
#: link's hull: the default capsule cover reaches 4-9 cm past a UR's links, which near a floor is
#: a false contact (`softprio check-robot` prints both).
COVER_TOLERANCE = 0.009
Q0 = np.array([0.0, -2.0, 2.0, -1.57, -1.57, 0.0])  # [rad] tool 0.59 m up, pointing down
GOAL = np.array([0.80, -0.30, 0.12])  # [m] low, beyond the crate
CRATE = sp.Box(center=[0.80, 0.08, 0.15], half_extents=[0.12, 0.05, 0.15], name="crate")  # beside the way down
FLOOR = sp.HalfSpace([0.0, 0.0, 1.0], 0.0, "floor")
HORIZON, DT, N_BASIS = 4.0, 0.01, 3
#: RBF logits: the tool's weight high throughout, the posture's low (it ends 9 cm short).
MANUAL = np.r_[[3.0, 3.0, 3.0], [-3.0, -3.0, -3.0]]


@sp.robots.register("my-ur10")
def my_ur10() -> sp.Robot:
    """The UR10 with a fitted cover and an estimated drive inertia of 0.1 kg m^2 per joint."""
    return sp.from_urdf(
        URDF, name="my-ur10", package_dirs=[example_robot_data_dir()], armature=0.1, cover_tolerance=COVER_TOLERANCE
    )


@sp.scenarios.register("ur10-crate")
def ur10_crate() -> sp.Scenario:
    """The UR10's tool from above its base to a goal 12 cm over the floor, past a crate."""
    robot = sp.robots.load("my-ur10")
    n_steps = int(round(HORIZON / DT))
    effort = float(np.sum(np.asarray(robot.effort_limit) ** 2))
    return sp.Scenario(
        name="ur10-crate",
        robot=robot,
        tasks=[
            sp.FramePositionTask("tool0", GOAL, kp=16.0, kd=8.0, name="tool"),
            sp.PostureTask(Q0, kp=16.0, kd=8.0, name="posture"),
        ],
        q0=Q0,
        fitness=sp.ReachingFitness(GOAL, eps_max=n_steps * 1.0, u_max=n_steps * effort / 2.0),
        end_effector="tool0",
        horizon=HORIZON,
        dt=DT,
        obstacles=[CRATE, FLOOR],
        n_basis=N_BASIS,
        manual_params=MANUAL,
        controller_options={"uf-qp": {"lam": 1000.0}},
        joint_damping=2.0,
        reach_tolerance=0.02,
        description="A UR10 on the floor reaches 12 cm over it, past a crate (examples/own_robot.py).",
    )


if __name__ == "__main__":
    arguments = sys.argv[1:]
    if arguments[:1] == ["check-robot"] and (len(arguments) == 1 or arguments[1].startswith("-")):
        arguments.insert(1, "my-ur10")
    sys.exit(main(arguments))
