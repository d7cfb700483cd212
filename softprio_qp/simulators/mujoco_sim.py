"""MuJoCo as a third simulator: same step API as :class:`PinocchioSimulator`.

The robot is read from its URDF by MuJoCo's own importer (``package://`` URIs resolved and the
joints the model locks made fixed by :func:`~softprio_qp.simulators.pybullet_sim.resolved_urdf`,
the same copy pybullet loads), so its masses, inertias, joint axes and placements are MuJoCo's
reading of the file, not Pinocchio's. Its visual and collision meshes are dropped (MuJoCo does not
read COLLADA ``.dae``, the Jaco's format): the robot collides through the spheres of the
package's collision cover instead, attached to the links they cover, and the scenario's obstacles
are geoms (a box, a plane, a sphere moved along its path as a mocap body). A floating robot
stands on a floor through its soles (:mod:`~softprio_qp.simulators.mujoco_floor`). Joint ranges are not
stops (a range is a constraint the fitness checks, in every simulator). Torques are applied as
generalised forces, held over ``substeps`` Euler steps per control period; MuJoCo's Euler
integrator treats joint damping implicitly, so the joint friction ``D`` is ``dof_damping`` (the
dry friction MuJoCo reads from a URDF's ``<dynamics friction>``, which Pinocchio's dynamics do not
have, is cleared: the Talos' file gives every joint 1 N.m), and
the drives' rotor inertia ``model.armature`` is ``dof_armature``, as Pinocchio adds both.

After every control step the deepest contact of the cover spheres with each obstacle is recorded
in :attr:`MujocoSimulator.distances`: a negative value is a contact's penetration,
``query_distance`` no contact (MuJoCo reports contacts, not the distance of bodies apart; the
distances of the cover on MuJoCo's states are the rollout's own collision margins).
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..contacts import Contact
from ..errors import ConfigurationError
from ..kinematics import Kinematics
from ..obstacles import Box, HalfSpace, MovingSphere, Obstacle
from ..plant import Plant
from ..robots import Robot
from .base import Simulator, check_speed
from .mujoco_floor import add_floor, add_free_root, base_from_mujoco, base_to_mujoco, place_floor
from .pybullet_sim import _quaternion as _xyzw
from .pybullet_sim import resolved_urdf

#: Contact bits: robot spheres touch obstacles, never each other; obstacles never each other.
ROBOT_BITS, OBSTACLE_BITS = 2, 1


def import_mujoco() -> Any:
    """The ``mujoco`` module, or a clear error when it is not installed."""
    try:
        import mujoco
    except ImportError as error:  # pragma: no cover - a dependency of the package
        raise ConfigurationError("the MuJoCo replay needs the 'mujoco' package (pip install mujoco)") from error
    return mujoco


def mujoco_urdf(robot: Robot) -> str:
    """The robot's URDF as MuJoCo reads it here: resolved and locked joints fixed (the copy
    pybullet loads), without its visual and collision geometry, every body's inertia positive
    definite (:func:`solid_inertials`)."""
    with tempfile.TemporaryDirectory() as folder:
        text = resolved_urdf(robot, folder).read_text()
    return solid_inertials(re.sub(r"<visual\b.*?</visual>|<collision\b.*?</collision>", "", text, flags=re.S))


#: The radius of gyration given to a body whose URDF inertia is not positive definite [m].
POINT_MASS_GYRATION = 1e-3


def solid_inertials(text: str) -> str:
    """``text`` with each ``<inertia>`` that is not positive definite (a point mass: the iCub's
    ankles and hips give ``ixx = iyy = izz = 0`` with a quarter kilogram) raised to
    ``mass * POINT_MASS_GYRATION^2`` on each principal axis where it is lower: MuJoCo refuses
    such a body, Pinocchio takes it as a point mass; the two then differ by that inertia
    (2.7e-7 kg m^2 on a 0.27 kg body)."""

    def solid(match: re.Match[str]) -> str:
        block = match.group(0)
        mass = re.search(r"<mass\b[^>]*value=\"([^\"]+)\"", block)
        tensor = re.search(r"<inertia\b[^>]*/>", block)
        if mass is None or tensor is None:
            return block
        values = {k: float(v) for k, v in re.findall(r"\b(i[xyz]{2})=\"([^\"]+)\"", tensor.group(0))}
        inertia = np.array([
            [values.get("ixx", 0.0), values.get("ixy", 0.0), values.get("ixz", 0.0)],
            [values.get("ixy", 0.0), values.get("iyy", 0.0), values.get("iyz", 0.0)],
            [values.get("ixz", 0.0), values.get("iyz", 0.0), values.get("izz", 0.0)],
        ])  # fmt: skip
        least = float(mass.group(1)) * POINT_MASS_GYRATION**2
        moments, axes = np.linalg.eigh(inertia)
        if least <= 0.0 or moments.min() >= least:
            return block
        raised = axes @ np.diag(np.maximum(moments, least)) @ axes.T
        names = (("ixx", 0, 0), ("ixy", 0, 1), ("ixz", 0, 2), ("iyy", 1, 1), ("iyz", 1, 2), ("izz", 2, 2))
        new = "<inertia " + " ".join(f'{n}="{float(raised[i, j])!r}"' for n, i, j in names) + " />"
        return block.replace(tensor.group(0), new, 1)

    return re.sub(r"<inertial\b.*?</inertial>", solid, text, flags=re.S)


class MujocoSimulator(Simulator):
    """The robot in MuJoCo, stepped at the control period.

    Args:
        robot: The robot.
        dt: Control period [s].
        obstacles: Boxes, half-spaces and moving spheres, as geoms.
        substeps: MuJoCo steps per control period (torques held).
        damping: Joint viscous friction ``D`` [N.m.s/rad] (``dof_damping``).
        max_speed: A joint speed above this counts as divergence [rad/s].
        query_distance: What :attr:`distances` holds for an obstacle without contact [m].
        plant: How the simulated robot differs from the model (:mod:`softprio_qp.plant`): every
            body moving with joint ``j`` has its mass and inertia scaled by the plant's factor
            ``j``, the armature and friction are the plant's, the torques go through its channel.
        contacts: Sole contacts: a floor under them and a box under each sole
            (:mod:`~softprio_qp.simulators.mujoco_floor`); a floating robot's root gets a free joint.

    Raises:
        ConfigurationError: On a bad period, substeps or friction, an obstacle of another kind, or a
            model whose movable joints MuJoCo's reading of the URDF does not match.
    """

    def __init__(
        self,
        robot: Robot,
        dt: float,
        *,
        obstacles: Sequence[Obstacle] = (),
        substeps: int = 4,
        damping: float | Sequence[float] | np.ndarray = 0.0,
        max_speed: float = 50.0,
        query_distance: float = 0.1,
        plant: Plant | None = None,
        contacts: Sequence[Contact] = (),
    ) -> None:
        super().__init__(robot, dt, substeps, damping, max_speed, plant)
        mujoco = import_mujoco()
        self.mujoco = mujoco
        self.query_distance = float(query_distance)
        spec = mujoco.MjSpec.from_string(mujoco_urdf(robot))
        spec.option.timestep = self.dt / self.substeps
        spec.option.gravity = np.asarray(robot.model.gravity.linear, dtype=float)
        for joint in spec.joints:
            joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        if robot.floating:
            add_free_root(spec, robot, mujoco)
        self.contacts = tuple(contacts)
        if self.contacts:
            add_floor(spec, robot, self.contacts, mujoco, {j.name: j.parent for j in spec.joints})
        self._add_cover(spec)
        self.obstacles = list(obstacles)
        for k, obstacle in enumerate(self.obstacles):
            self._add_obstacle(spec, obstacle, k)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._map_joints()
        moving = robot.actuated
        self.model.dof_frictionloss[:] = 0.0  # a URDF's <dynamics friction>: no model here has dry friction
        self.model.dof_damping[self._dofs[moving]] = self.damping[moving]
        self.model.dof_armature[self._dofs[moving]] = np.asarray(self.plant_model.armature, dtype=float)[moving]
        if plant is not None and self.plant_model is not robot.model:
            self._scale_bodies(plant.mass_scale)
        self._moving = [
            (o, int(self.model.body(f"obstacle{k}").mocapid[0]))
            for k, o in enumerate(self.obstacles)
            if isinstance(o, MovingSphere)
        ]
        #: obstacle index of each obstacle geom's id
        self._obstacle_of = {self.model.geom(f"obstacle{k}").id: k for k in range(len(self.obstacles))}
        self._time = 0.0
        self._log: list[list[float]] = []
        #: Per recorded state, each sole's floor force [N] and centre of pressure [m], both in
        #: the world frame: shape (soles, 6) (none without contacts).
        self.sole_forces: list[np.ndarray] = []
        self._sole_geoms = {self.model.geom(f"sole{k}").id: k for k in range(len(self.contacts))}
        self.q = np.zeros(robot.nq)
        self.qd = np.zeros(robot.nv)

    def _map_joints(self) -> None:
        """The MuJoCo joint of each of the model's joints, by name (a floating base's root: the
        free joint of its name); nothing else may move."""
        names = [self.model.joint(i).name for i in range(self.model.njnt)]
        own = self.robot.joint_names[6:] if self.robot.floating else self.robot.joint_names
        missing = [name for name in own if name not in names]
        if missing or len(names) != len(own) + self.robot.floating:
            raise ConfigurationError(
                f"MuJoCo's reading of {self.robot.urdf} moves joints {names}; the model's are {self.robot.joint_names}"
            )
        joints = [self.model.joint(name) for name in own]
        self._qpos = np.array([int(j.qposadr[0]) for j in joints])
        self._dofs = np.array([int(j.dofadr[0]) for j in joints])
        if self.robot.floating:  # the base's six velocity coordinates first, as in Pinocchio
            if self.robot.nq != self.robot.nv + 1:
                raise ConfigurationError("the MuJoCo replay of a floating robot takes one coordinate per joint")
            free = self.model.joint(str(self.robot.model.names[1]))
            self._free = (int(free.qposadr[0]), int(free.dofadr[0]))
            self._dofs = np.r_[np.arange(self._free[1], self._free[1] + 6), self._dofs]

    def _scale_bodies(self, mass_scale: np.ndarray) -> None:
        """Scale the mass and inertia of every body by the factor of the joint it moves with (the
        nearest model joint up its chain: Pinocchio merges fixed links into that body)."""
        model = self.model
        index = {int(model.joint(name).id): i for i, name in enumerate(self.robot.joint_names)}
        for body in range(1, model.nbody):
            owner = body
            while owner > 0 and not (model.body_jntnum[owner] and int(model.body_jntadr[owner]) in index):
                owner = int(model.body_parentid[owner])
            if owner > 0:
                s = float(mass_scale[index[int(model.body_jntadr[owner])]])
                model.body_mass[body] *= s
                model.body_inertia[body] *= s

    def _add_cover(self, spec: Any) -> None:
        """The cover's spheres as geoms of the links they move with (a joint's frame is its child
        link's frame in URDF)."""
        cover = self.robot.cover
        model = self.robot.model
        child = {j.name: j.parent for j in spec.joints}  # joint name -> the body it moves (its child link)
        for k, (joint, centre, radius) in enumerate(zip(cover.sphere_joint, cover.sphere_center, cover.sphere_radius)):
            name = str(model.names[int(joint)])
            if name not in child:
                raise ConfigurationError(f"the cover moves with joint {name!r}, which MuJoCo's model does not have")
            body = child[name]
            body.add_geom(
                name=f"cover{k}",
                type=self.mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[float(radius), 0.0, 0.0],
                pos=np.asarray(centre, dtype=float),
                contype=ROBOT_BITS,
                conaffinity=OBSTACLE_BITS,
                mass=0.0,
                density=0.0,
            )

    def _add_obstacle(self, spec: Any, obstacle: Obstacle, k: int) -> None:
        """``obstacle`` as the geom ``obstacleK`` (a moving sphere in a mocap body of that name)."""
        geom = self.mujoco.mjtGeom
        common = {"name": f"obstacle{k}", "contype": OBSTACLE_BITS, "conaffinity": ROBOT_BITS}
        world = spec.worldbody
        if isinstance(obstacle, Box):
            world.add_geom(
                type=geom.mjGEOM_BOX, size=obstacle.half_extents, pos=obstacle.center,
                quat=_quaternion(obstacle.rotation), **common,
            )  # fmt: skip
        elif isinstance(obstacle, HalfSpace):  # a plane's normal is its z axis
            world.add_geom(
                type=geom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0], pos=obstacle.normal * obstacle.offset,
                quat=_quaternion(_frame_with_z(obstacle.normal)), **common,
            )  # fmt: skip
        elif isinstance(obstacle, MovingSphere):
            body = world.add_body(name=f"obstacle{k}", mocap=True, pos=obstacle.start)
            body.add_geom(type=geom.mjGEOM_SPHERE, size=[obstacle.radius, 0.0, 0.0], **common)
        else:
            raise ConfigurationError(
                f"the MuJoCo replay knows boxes, half-spaces and moving spheres, not {type(obstacle).__name__}"
            )

    @property
    def distances(self) -> np.ndarray:
        """Per recorded state, the deepest contact of the cover spheres with each obstacle [m]
        (negative), or ``query_distance`` without contact; shape (states, obstacles)."""
        return np.asarray(self._log, dtype=float).reshape(len(self._log), len(self.obstacles))

    def _record_distances(self) -> None:
        row = [self.query_distance] * len(self.obstacles)
        for contact in self.data.contact[: self.data.ncon]:
            for geom in contact.geom:
                k = self._obstacle_of.get(int(geom))
                if k is not None:
                    row[k] = min(row[k], float(contact.dist))
        self._log.append(row)

    def _record_soles(self) -> None:
        """Each sole's total floor force and centre of pressure now (world frame), from MuJoCo's
        contacts of its box with the floor."""
        if not self.contacts:
            return
        row = np.zeros((len(self.contacts), 6))
        moment = np.zeros((len(self.contacts), 2))
        local = np.zeros(6)
        for i, contact in enumerate(self.data.contact[: self.data.ncon]):
            first, second = (self._sole_geoms.get(int(g)) for g in contact.geom)
            k = first if first is not None else second
            if k is None:
                continue
            self.mujoco.mj_contactForce(self.model, self.data, i, local)
            force = np.asarray(contact.frame).reshape(3, 3).T @ local[:3]  # on geom 2, from geom 1
            force = -force if first is not None else force  # on the sole
            row[k, :3] += force
            moment[k] += force[2] * np.asarray(contact.pos)[:2]
        for k in range(len(self.contacts)):
            row[k, 3:5] = moment[k] / row[k, 2] if row[k, 2] > 1e-9 else np.nan
            row[k, 5] = float(self.model.geom("floor").pos[2])
        self.sole_forces.append(row)

    def _place_moving(self, t: float) -> None:
        """Put every moving obstacle where it is at time ``t`` [s]."""
        for obstacle, mocap in self._moving:
            self.data.mocap_pos[mocap] = obstacle.centre_at(np.array([t]))[0]

    def _read(self) -> tuple[np.ndarray, np.ndarray]:
        """The state in Pinocchio's coordinates: configuration (nq,) and speeds (nv,)."""
        qd = self.data.qvel[self._dofs].copy()
        if not self.robot.floating:
            return self.robot.configuration(self.data.qpos[self._qpos]), qd
        a, b = self._free
        base, twist = base_from_mujoco(self.data.qpos[a : a + 7], self.data.qvel[b : b + 6])
        q = np.r_[base, self.data.qpos[self._qpos]]  # a floating robot's joints are plain angles (checked)
        return q, np.r_[twist, qd[6:]]

    def _write(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set MuJoCo's state from Pinocchio's ``q`` (nq,) and ``qd`` (nv,)."""
        if not self.robot.floating:
            self.data.qpos[self._qpos] = self.robot.joint_angles(q)
            self.data.qvel[self._dofs] = qd
            return
        a, b = self._free
        self.data.qpos[a : a + 7], self.data.qvel[b : b + 6] = base_to_mujoco(q, qd)
        self.data.qpos[self._qpos] = q[7:]
        self.data.qvel[self._dofs[6:]] = qd[6:]

    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Set the state (pinocchio coordinates); returns copies of ``(q, qd)``."""
        mujoco = self.mujoco
        mujoco.mj_resetData(self.model, self.data)
        q0 = self.robot.check_configuration(q0, "q0")
        if self.contacts:
            place_floor(self.model, self.robot, self.contacts, q0)
        self._write(q0, np.asarray(qd0, dtype=float))
        self._time = 0.0
        self._place_moving(0.0)
        mujoco.mj_forward(self.model, self.data)
        self._log, self.sole_forces = [], []
        self._record_distances()
        self._record_soles()
        self.q, self.qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
        self.start_channel(self.q, self.qd)
        return self.q.copy(), self.qd.copy()

    def step(self, u: np.ndarray, kin: Kinematics | None = None, step: int = -1) -> tuple[np.ndarray, np.ndarray]:
        """Advance one control period under torques ``u`` (nv,) [N.m]; ``kin`` is not needed.

        Raises:
            SimulationDiverged: On a non-finite state or a joint speed above ``max_speed``.
        """
        self.data.qfrc_applied[:] = 0.0
        applied = np.where(self.robot.actuated, self.applied(np.asarray(u, dtype=float)), 0.0)
        self.data.qfrc_applied[self._dofs] = applied
        h = self.dt / self.substeps
        for k in range(self.substeps):
            self._place_moving(self._time + k * h)
            self.mujoco.mj_step(self.model, self.data)
        self._record_soles()  # the last substep's contact forces, before the contacts are found again
        q, speeds = self._read()
        check_speed(speeds, self.max_speed, step)
        self._time += self.dt
        self._place_moving(self._time)
        if self.obstacles:  # the contacts of the state reached (the next step recomputes the rest)
            self.mujoco.mj_kinematics(self.model, self.data)
            self.mujoco.mj_collision(self.model, self.data)
        self._record_distances()
        self.q, self.qd = q, speeds
        return self.q, self.qd

    def close(self) -> None:
        """Nothing to release (kept for the simulators' common use)."""


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    """``[w, x, y, z]`` (MuJoCo's order) of a rotation matrix."""
    x, y, z, w = _xyzw(rotation)
    return np.array([w, x, y, z])


def _frame_with_z(normal: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``normal`` (unit)."""
    z = np.asarray(normal, dtype=float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])
