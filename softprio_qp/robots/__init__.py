"""Robots: registry of the robots we ship or find in dependencies, and a URDF loader.

>>> from softprio_qp import robots
>>> jaco = robots.load("jaco")
>>> jaco.nv
6
"""

from __future__ import annotations

import copyreg
import functools
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SoftPrioError
from ..registry import Registry
from .cover import Capsule, CollisionCover, build_cover
from .robot import COVER_TOLERANCE, Robot, build_robot, from_urdf, with_capsule_cover, with_fitted_cover, wrap_angles

__all__ = [
    "COVER_TOLERANCE",
    "Capsule",
    "CollisionCover",
    "Robot",
    "REGISTRY",
    "build_cover",
    "build_robot",
    "example_robot_data_dir",
    "from_urdf",
    "load",
    "names",
    "register",
    "talos_half_sitting",
    "with_capsule_cover",
    "with_fitted_cover",
    "wrap_angles",
]

REGISTRY: Registry[Robot] = Registry("robot", "softprio_qp.robots")
register = REGISTRY.register


@functools.lru_cache(maxsize=1)
def example_robot_data_dir() -> Path:
    """The ``share`` folder holding ``example-robot-data/robots`` (the package's install).

    Raises:
        SoftPrioError: If the ``example-robot-data`` package is not installed.
    """
    candidates: list[Path] = []
    try:
        dist = metadata.distribution("example-robot-data")
        candidates.append(Path(str(dist.locate_file("cmeel.prefix/share"))))
    except metadata.PackageNotFoundError:
        pass
    candidates += [Path(p) / "cmeel.prefix" / "share" for p in sys.path if p]
    for share in candidates:
        if (share / "example-robot-data" / "robots").is_dir():
            return share
    raise SoftPrioError("the example-robot-data package is not installed: pip install example-robot-data")


def example_robot_urdf(relative: str) -> Path:
    """Path of ``robots/<relative>`` inside example-robot-data."""
    return example_robot_data_dir() / "example-robot-data" / "robots" / relative


@functools.cache
def _load_cached(name: str) -> Robot:
    robot = REGISTRY.make(name)
    object.__setattr__(robot, "_recipe", ("registry", name))
    return robot


def load(name: str) -> Robot:
    """The robot registered as ``name`` (built once per process, then shared).

    Raises:
        UnknownNameError: Listing the registered robots.
    """
    REGISTRY.get(name)  # raises with the valid names
    return _load_cached(name)


def names() -> list[str]:
    """Names of the registered robots."""
    return REGISTRY.names()


#: Reflected rotor inertia of the Jaco's drives [kg m^2]: joints 1-3 (large actuators), 4-6
#: (small ones). An estimate, not a datasheet value: the URDF has none, and a geared drive's
#: ``N^2 J_rotor`` with gear ratios N of 100-160 and rotor inertias of 1e-6-1e-5 kg m^2 is
#: 0.01-0.25 kg m^2. Without it the URDF's wrist inertias (1e-3 kg m^2 about the axes) make
#: ``M^-1 f`` of the wrist hundreds of rad/s^2, the joint friction dominates the tasks' torques
#: and a Cartesian task alone under the exact UF (lambda = 1e6) still missed its goal by 2.9 cm
#: after 20 s; with it, by 0.0 cm (jaco-wall's module note).
JACO_ARMATURE = (0.1, 0.1, 0.1, 0.03, 0.03, 0.03)


@register("jaco")
def _jaco() -> Robot:
    """Kinova Jaco 2, 6-DOF spherical wrist, 2 fingers (``j2s6s200``), fingers fixed; the drives'
    rotor inertia :data:`JACO_ARMATURE` added to the URDF's links."""
    # The example-robot-data URDF already declares the finger joints ``fixed``.
    urdf = example_robot_urdf("kinova_description/robots/kinova.urdf")
    return from_urdf(urdf, name="jaco", package_dirs=[example_robot_data_dir()], armature=JACO_ARMATURE)


#: Rotor inertia of the Panda's drives [kg m^2], 0.1 per joint: the value MuJoCo Menagerie's
#: Panda model (``franka_emika_panda``) declares for every arm joint.
PANDA_ARMATURE = (0.1,) * 7


@register("panda")
def _panda() -> Robot:
    """Franka Emika Panda, 7-DOF, fingers fixed (from example-robot-data); the drives' rotor
    inertia :data:`PANDA_ARMATURE` added (the URDF has none)."""
    urdf = example_robot_urdf("panda_description/urdf/panda.urdf")
    return from_urdf(
        urdf,
        name="panda",
        package_dirs=[example_robot_data_dir()],
        locked_joints=["panda_finger_joint1", "panda_finger_joint2"],
        armature=PANDA_ARMATURE,
    )


@register("ur5")
def _ur5() -> Robot:
    """Universal Robots UR5, 6-DOF (from example-robot-data)."""
    urdf = example_robot_urdf("ur_description/urdf/ur5_robot.urdf")
    return from_urdf(urdf, name="ur5", package_dirs=[example_robot_data_dir()])


@register("iiwa")
def _iiwa() -> Robot:
    """KUKA LBR iiwa, 7-DOF, the model shipped in ``pybullet_data`` (``kuka_iiwa/model.urdf``).

    Its limits are the URDF's own: 10 rad/s and 300 N.m on every joint, placeholders of that
    model rather than the real arm's datasheet values.
    """
    import pybullet_data

    urdf = Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"
    return from_urdf(urdf, name="iiwa")


#: The 12 leg joints of the iCub, locked at zero (legs straight) by :func:`_icub`.
ICUB_LEG_JOINTS = tuple(
    f"{side}_{joint}"
    for side in ("l", "r")
    for joint in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
)
#: Reflected rotor inertia of the iCub's drives [kg m^2], in the reduced model's joint order
#: (torso 3, left arm 7, neck 3, right arm 7): an estimate of the same kind as
#: :data:`JACO_ARMATURE` (harmonic drives of 100:1 on brushless motors, or tendon-driven wrists),
#: not a datasheet value; the URDF has none.
ICUB_ARMATURE = (
    (0.05, 0.05, 0.05)
    + (0.03, 0.03, 0.02, 0.02, 0.005, 0.005, 0.005)
    + (0.01, 0.01, 0.01)
    + (0.03, 0.03, 0.02, 0.02, 0.005, 0.005, 0.005)
)


_ICUB_ARM = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_prosup", "wrist_pitch", "wrist_yaw")
#: The joints :data:`ICUB_ARMATURE` is given for, in its order.
_ICUB_UPPER_BODY = (
    ("torso_pitch", "torso_roll", "torso_yaw")
    + tuple(f"l_{j}" for j in _ICUB_ARM)
    + ("neck_pitch", "neck_roll", "neck_yaw")
    + tuple(f"r_{j}" for j in _ICUB_ARM)
)


@register("icub")
def _icub() -> Robot:
    """iCub (``icub_description`` of example-robot-data; upstream robotology/icub-models,
    CC-BY-SA-4.0), its root link fixed to the world as the URDF declares, the 12 leg joints
    locked straight (Pinocchio's ``buildReducedModel``): torso 3 + arms 2 x 7 + neck 3 = 20
    joints, with the estimated drive inertia :data:`ICUB_ARMATURE`. The locked legs are part of
    the fixed base (not covered, like any link fixed to the world). Its COLLADA meshes are
    ``Y_UP`` and placed upright on loading (:mod:`softprio_qp.robots.collada`; read raw they sat
    up to 30 cm off their links), and its cover is fitted to them like every shipped robot's
    (until 2026-12-25 it was hand-written capsules on the kinematic chain, 2-12 cm past the
    meshes); icub-table's self-collision pairs are grouped (:mod:`softprio_qp.sphere_groups`)."""
    urdf = example_robot_urdf("icub_description/robots/icub.urdf")
    return from_urdf(
        urdf, name="icub", package_dirs=[example_robot_data_dir()], locked_joints=ICUB_LEG_JOINTS,
        sphere_spacing=0.03, armature=ICUB_ARMATURE,
    )  # fmt: skip


#: The iCub's leg drives' reflected rotor inertia [kg m^2], each: the torso's estimate (the legs
#: carry the same class of motor and gear).
ICUB_LEG_ARMATURE = 0.05


#: The iCub's neck joints, locked on its feet (:func:`_icub_standing`).
ICUB_NECK_JOINTS = ("neck_pitch", "neck_roll", "neck_yaw")


@register("icub-standing")
def _icub_standing() -> Robot:
    """The iCub of example-robot-data on its own feet: its root on a free flyer, the 12 leg
    joints free, the neck locked (29 actuated joints: legs 2 x 6, torso 3, arms 2 x 7), the drive
    inertia :data:`ICUB_LEG_ARMATURE` on the legs and :data:`ICUB_ARMATURE` on the rest. The
    neck is locked because the head is only carried here: free, a profile that lets the posture
    fade lets the light head sag onto its pitch stop (0.524 rad), which the joint-limit bounds
    hold in Pinocchio and MuJoCo's replay then overshoots by up to 2 mrad. Its cover is built from
    the URDF's collision meshes, placed upright (:mod:`softprio_qp.robots.collada`): the soles'
    size is read from the feet's meshes (15.6 x 6.1 cm)."""
    urdf = example_robot_urdf("icub_description/robots/icub.urdf")
    upper = [a for a, n in zip(ICUB_ARMATURE, _ICUB_UPPER_BODY) if n not in ICUB_NECK_JOINTS]
    armature = (ICUB_LEG_ARMATURE,) * len(ICUB_LEG_JOINTS) + tuple(upper)
    return from_urdf(
        urdf, name="icub-standing", package_dirs=[example_robot_data_dir()], floating=True,
        locked_joints=ICUB_NECK_JOINTS, sphere_spacing=0.03, armature=(0.0,) * 6 + armature,
    )  # fmt: skip


#: The Talos' gripper joints, locked (their links weigh grams about the axis: 1.2e-3 kg m^2 on
#: ``M``'s diagonal, the stiffest mode of the whole model) by :func:`_talos`.
TALOS_LOCKED_JOINTS = ("gripper_left_joint", "gripper_right_joint")


@register("talos")
def _talos() -> Robot:
    """PAL Robotics' Talos (``talos_data`` of example-robot-data, ``talos_reduced_box.urdf``:
    TSID's reference humanoid, with box soles of 0.21 x 0.13 m), standing on a free-flyer root
    (:attr:`Robot.floating`): 6 base + legs 2 x 6 + torso 2 + arms 2 x 7 + head 2 = 36 degrees of
    freedom, 30 of them actuated, the grippers locked (:data:`TALOS_LOCKED_JOINTS`), 90.3 kg. Its
    standing posture is the SRDF's ``half_sitting`` (:func:`talos_half_sitting`); the soles are
    the frames ``left_sole_link`` and ``right_sole_link``."""
    urdf = example_robot_urdf("talos_data/robots/talos_reduced_box.urdf")
    return from_urdf(
        urdf, name="talos", package_dirs=[example_robot_data_dir()], locked_joints=TALOS_LOCKED_JOINTS, floating=True
    )


def talos_half_sitting(robot: Robot) -> np.ndarray:
    """The Talos' ``half_sitting`` configuration (nq,) from its SRDF (``talos_data/srdf/talos.srdf``):
    the base 1.019 m above the floor, the soles on it (``z = 0``), the knees bent."""
    import pinocchio as pin

    model = robot.model.copy()
    pin.loadReferenceConfigurations(model, str(example_robot_urdf("talos_data/srdf/talos.srdf")), False)
    return np.array(model.referenceConfigurations["half_sitting"], dtype=float)


DATA = Path(__file__).resolve().parent / "data"


#: Reflected rotor inertia of the LWR 4+'s drives [kg m^2], shoulder to wrist: an estimate
#: of the same kind as :data:`JACO_ARMATURE` (harmonic drives; no published value). Without it
#: the wrist's inertias (joint 7: under 1e-3 kg m^2) let the flange task alone miss its goal
#: by 8 cm under ``uf``; with it, by 0.8 cm (lambda = 1000).
KUKA_LWR_ARMATURE = (0.2, 0.2, 0.1, 0.1, 0.05, 0.05, 0.05)


@register("kuka_lwr")
def _kuka_lwr() -> Robot:
    """KUKA LWR 4+, 7-DOF, from the URDF we ship (``robots/data/kuka_lwr4plus.urdf``), with
    the drives' rotor inertia :data:`KUKA_LWR_ARMATURE`.

    Kinematics and limits from KUKA's specification; link inertias are our cylinder
    approximation adding up to the published 16 kg (sources in the file).
    """
    return from_urdf(DATA / "kuka_lwr4plus.urdf", name="kuka_lwr", armature=KUKA_LWR_ARMATURE)


def _reduce(robot: Robot) -> tuple[Any, ...]:
    """Pickle a robot as the recipe that rebuilds it (meshes are not shipped to workers)."""
    if not robot._recipe:
        raise TypeError(f"robot {robot.name!r} was built by hand and cannot be pickled; use from_urdf")
    return (_rebuild, robot._recipe)


def _rebuild(kind: str, *args: Any) -> Robot:
    if kind == "registry":
        return load(str(args[0]))
    path, options = args
    return from_urdf(str(path), **dict(options))


copyreg.pickle(Robot, _reduce)
