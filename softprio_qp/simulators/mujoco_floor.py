"""A floating-base robot standing on MuJoCo's floor: the free root, the soles, the state's two forms.

MuJoCo's URDF importer fixes the root link to the world; :func:`add_free_root` gives it a free
joint under the model's root-joint name. :func:`add_floor` adds the floor, a plane, and each
sole contact's rectangle as a box on the foot's body, 1 cm thick, its lower face on the sole's
plane: MuJoCo's soft contacts hold the robot up (its own contact model, not the rigid contacts
of :class:`~softprio_qp.simulators.ContactSimulator`), with the contact's friction coefficient.
The floor is put through the soles at :meth:`MujocoSimulator.reset
<softprio_qp.simulators.mujoco_sim.MujocoSimulator.reset>`, where the contacts hold. The floor
and the soles collide with each other only (bit :data:`FLOOR_BITS`): the cover spheres of the
legs do not touch the floor, and the soles do not touch the obstacles.

The two forms of the base's state:

========================  ==============================  ==============================
entry                     Pinocchio (``q``, ``qd``)       MuJoCo (``qpos``, ``qvel``)
========================  ==============================  ==============================
position                  ``q[0:3]``, world               ``qpos[0:3]``, world
orientation               ``q[3:7]``, ``(x, y, z, w)``    ``qpos[3:7]``, ``(w, x, y, z)``
linear velocity           ``qd[0:3]``, in the base frame  ``qvel[0:3]``, in the world frame
angular velocity          ``qd[3:6]``, in the base frame  ``qvel[3:6]``, in the base frame
========================  ==============================  ==============================
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from ..contacts import Contact, SoleContact
from ..errors import ConfigurationError
from ..robots import Robot

#: Contact bits of the floor and the soles (they touch each other only).
FLOOR_BITS = 4
#: How thick a sole's box is [m].
SOLE_THICKNESS = 0.01


def add_free_root(spec: Any, robot: Robot, mujoco: Any) -> None:
    """Give the model's root body a free joint named as the robot's root joint."""
    root = spec.worldbody.first_body()
    if root is None:
        raise ConfigurationError(f"MuJoCo's reading of {robot.urdf} has no body to float")
    root.add_freejoint(name=str(robot.model.names[1]))


def add_floor(spec: Any, robot: Robot, contacts: Sequence[Contact], mujoco: Any, bodies: dict[str, Any]) -> None:
    """The floor plane (geom ``floor``) and a box under each sole (geoms ``sole0``, ...).

    ``bodies`` maps a joint's name to the MuJoCo body it moves.

    Raises:
        ConfigurationError: For a point contact (a hand on a table is not modelled on MuJoCo's
            floor yet) or a sole on a joint MuJoCo's model does not have.
    """
    geom = mujoco.mjtGeom
    friction = [float(c.friction) for c in contacts]
    common = {"contype": FLOOR_BITS, "conaffinity": FLOOR_BITS, "condim": 3}
    spec.worldbody.add_geom(
        name="floor", type=geom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0], friction=[max(friction), 0.005, 0.0001], **common
    )
    model = robot.model
    for k, contact in enumerate(contacts):
        if not isinstance(contact, SoleContact):
            raise ConfigurationError(
                f"the MuJoCo replay stands on soles; contact {contact.name!r} is a {type(contact).__name__}"
            )
        sole = contact.resolved(robot)
        frame = model.frames[robot.frame_id(sole.frame)]
        joint = str(model.names[frame.parentJoint])
        if joint not in bodies:
            raise ConfigurationError(f"sole {sole.frame!r} moves with joint {joint!r}, which MuJoCo's model lacks")
        half_length, half_width, (cx, cy) = sole.rectangle()
        centre = np.array([cx, cy, SOLE_THICKNESS / 2.0])  # in the sole's frame: the box above its plane
        placement = frame.placement
        bodies[joint].add_geom(
            name=f"sole{k}", type=geom.mjGEOM_BOX,
            size=[half_length, half_width, SOLE_THICKNESS / 2.0],
            pos=placement.act(centre), quat=pin.Quaternion(placement.rotation).coeffs()[[3, 0, 1, 2]],
            friction=[float(sole.friction), 0.005, 0.0001], mass=0.0, density=0.0, **common,
        )  # fmt: skip


def place_floor(mj_model: Any, robot: Robot, contacts: Sequence[Contact], q0: np.ndarray) -> None:
    """Put the floor at the height of the lowest sole in configuration ``q0``."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    height = min(float(data.oMf[robot.frame_id(c.frame)].translation[2]) for c in contacts)
    mj_model.geom("floor").pos[:] = [0.0, 0.0, height]


def base_to_mujoco(q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The free joint's ``qpos`` (7,) and ``qvel`` (6,) of the base's Pinocchio ``q[:7]``, ``qd[:6]``."""
    x, y, z, w = q[3:7]
    rotation = pin.Quaternion(w, x, y, z).normalized().matrix()
    return np.r_[q[:3], w, x, y, z], np.r_[rotation @ qd[:3], qd[3:6]]


def base_from_mujoco(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The base's Pinocchio ``q[:7]`` and ``qd[:6]`` of the free joint's ``qpos`` and ``qvel``."""
    w, x, y, z = qpos[3:7]
    quaternion = pin.Quaternion(w, x, y, z).normalized()
    return np.r_[qpos[:3], quaternion.coeffs()], np.r_[quaternion.matrix().T @ qvel[:3], qvel[3:6]]
