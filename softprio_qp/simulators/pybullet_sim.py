"""pybullet as the validation simulator: same step API as :class:`PinocchioSimulator`.

The robot is loaded from its URDF (``package://`` URIs resolved against the robot's package
folders) with its own inertias and collision meshes, fixed base, DIRECT mode (no display),
torque control (the default velocity motors switched off, pybullet's default link damping
and its joint-limit stops removed: a joint range is a constraint the fitness checks, in both
simulators, not a force). The scenario's obstacles become static bodies (boxes, planes), so contacts are
real: a link that hits the wall is pushed back by the engine. Joint viscous friction
``-D qd`` is added to the commanded torque at every pybullet substep, evaluated at the
*end-of-substep* velocity that implicit Euler predicts from Pinocchio's ``M`` and ``f`` at
pybullet's state: on a light wrist ``M^-1 D`` can reach 1e4 1/s, so friction evaluated at the
current velocity would need substeps under 0.2 ms to stay stable. pybullet has no joint
armature (drive rotor inertia): the model's ``model.armature`` ``I_a`` is added the same way,
as the torque ``-I_a qdd`` at the predicted acceleration, so pybullet moves as if ``M`` had
``I_a`` on its diagonal, as Pinocchio's does.

After every control step the smallest distance between the robot's moving links (their
collision meshes, as pybullet's convex hulls) and each obstacle is recorded in
:attr:`PybulletSimulator.distances`; a negative value is a contact.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..errors import ConfigurationError
from ..kinematics import Kinematics
from ..obstacles import Box, HalfSpace, MovingSphere, Obstacle
from ..plant import Plant
from ..robots import Robot
from ..robots.collada import upright_urdf
from .base import Simulator, check_speed


@contextlib.contextmanager
def _c_output_silenced() -> Iterator[None]:
    """Drop what C code prints to the process's stdout and stderr meanwhile: pybullet prints its
    build time on import and a ``b3Warning`` per odd link on every ``loadURDF``, straight to the
    file descriptors, past Python's streams (and into a user's tables and pipes)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def import_pybullet() -> Any:
    """The ``pybullet`` module, imported without its banner."""
    if "pybullet" not in sys.modules:
        with _c_output_silenced():
            import pybullet  # noqa: F401
    return sys.modules["pybullet"]


def _quaternion(rotation: np.ndarray) -> list[float]:
    """``[x, y, z, w]`` of a rotation matrix."""
    import pinocchio as pin

    quat = pin.Quaternion(np.asarray(rotation, dtype=float))
    return [quat.x, quat.y, quat.z, quat.w]


def resolved_urdf(robot: Robot, folder: str | Path) -> Path:
    """A copy of the robot's URDF in ``folder`` with ``package://`` URIs made absolute paths and
    the joints the model locks made ``fixed`` (at their neutral position, zero, as in the model)."""
    text = _with_fixed_joints(Path(robot.urdf).read_text(), robot.locked_joints)
    if robot.cover_segments is not None:
        text = _with_capsule_collisions(text, robot.cover_segments)

    def resolve(match: re.Match[str]) -> str:
        relative = match.group(1)
        for base in robot.package_dirs:
            candidate = Path(base) / relative
            if candidate.exists():
                return str(candidate)
        return match.group(0)

    text = re.sub(r"package://([^\"'\s]+)", resolve, text)
    if "package://" in text:
        missing = sorted(set(re.findall(r"package://[^\"'\s]+", text)))[:3]
        raise ConfigurationError(
            f"cannot resolve {missing} of {robot.urdf} in the robot's package folders {list(robot.package_dirs)}"
        )
    # relative mesh paths stay relative to the original URDF's folder
    text = re.sub(
        r"filename=\"(?!/)([^\"]+)\"",
        lambda m: f'filename="{Path(robot.urdf).parent / m.group(1)}"',
        text,
    )
    text = upright_urdf(_with_negligible_inertials(text))  # Y_UP COLLADA meshes (robots.collada)
    path = Path(folder) / Path(robot.urdf).name
    path.write_text(text)
    return path


def _with_fixed_joints(text: str, names: Sequence[str]) -> str:
    """The URDF text with the joints ``names`` declared ``type="fixed"``.

    Raises:
        ConfigurationError: When a name is not a joint of the URDF.
    """
    for name in names:
        pattern = re.compile(r"(<joint\b[^>]*\bname=[\"']" + re.escape(name) + r"[\"'][^>]*>)")
        match = pattern.search(text)
        if match is None:
            raise ConfigurationError(f"the locked joint {name!r} is not a joint of the URDF")
        head = re.sub(r"\btype=([\"'])[a-z]+\1", 'type="fixed"', match.group(1))
        text = text[: match.start()] + head + text[match.end() :]
    return text


def _with_capsule_collisions(text: str, segments: Sequence[tuple[str, Any, Any, float]]) -> str:
    """The URDF text with its ``<collision>`` elements replaced by the cover's capsules: each
    segment ``(joint, a, b, radius)`` [m], in the joint's frame (its child link's frame in URDF),
    becomes a capsule collision of that child link (pybullet's capsules lie along their z axis)."""
    import pinocchio as pin

    text = re.sub(r"<collision\b.*?</collision>", "", text, flags=re.S)
    for joint, a, b, radius in segments:
        match = re.search(r"<joint\b[^>]*\bname=[\"']" + re.escape(joint) + r"[\"'].*?</joint>", text, re.S)
        child = None if match is None else re.search(r"<child\s+link=[\"']([^\"']+)[\"']", match.group(0))
        if child is None:
            raise ConfigurationError(f"the cover segment's joint {joint!r} has no child link in the URDF")
        start, end = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        axis = end - start
        length = float(np.linalg.norm(axis))
        z = axis / length if length > 0.0 else np.array([0.0, 0.0, 1.0])
        rpy = pin.rpy.matrixToRpy(pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), z).matrix())
        xyz, angles = " ".join(repr(float(v)) for v in (start + end) / 2.0), " ".join(repr(float(v)) for v in rpy)
        collision = (
            f'<collision><origin xyz="{xyz}" rpy="{angles}"/>'
            f'<geometry><capsule radius="{float(radius)!r}" length="{length!r}"/></geometry></collision>'
        )
        link = re.compile(r"(<link\b[^>]*\bname=[\"']" + re.escape(child.group(1)) + r"[\"'][^>]*?)(/?)>")
        found = link.search(text)
        if found is None:
            raise ConfigurationError(f"the link {child.group(1)!r} of joint {joint!r} is not in the URDF")
        if found.group(2):  # <link name="..."/>: open it
            text = text[: found.start()] + f"{found.group(1)}>{collision}</link>" + text[found.end() :]
        else:
            text = text[: found.end()] + collision + text[found.end() :]
    return text


#: What a link without ``<inertial>`` gets in pybullet's copy of the URDF. Pinocchio treats such
#: a link as massless; pybullet would give it 1 kg and a unit inertia (the KUKA LWR's flange
#: weighed 1 kg in pybullet and the replayed path left Pinocchio's by 5 cm RMS).
NEGLIGIBLE_INERTIAL = (
    '<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1e-9"/>'
    '<inertia ixx="1e-12" ixy="0" ixz="0" iyy="1e-12" iyz="0" izz="1e-12"/></inertial>'
)


def _with_negligible_inertials(text: str) -> str:
    """The URDF text with :data:`NEGLIGIBLE_INERTIAL` in every ``<link>`` that has no inertial."""

    def fill(match: re.Match[str]) -> str:
        link = match.group(0)
        if "<inertial" in link:
            return link
        if link.endswith("/>"):
            return f"{link[:-2].rstrip()}>{NEGLIGIBLE_INERTIAL}</link>"
        head, rest = link.split(">", 1)
        return f"{head}>{NEGLIGIBLE_INERTIAL}{rest}"

    return re.sub(r"<link\b[^>]*?/>|<link\b[^>]*?[^/]>.*?</link>", fill, text, flags=re.S)


class PybulletSimulator(Simulator):
    """Forward simulation in pybullet under the controller's torques.

    Args:
        robot: The robot (its URDF is loaded into pybullet).
        dt: Control period [s].
        substeps: pybullet steps per control period (torques held, friction updated).
        damping: Joint viscous friction ``D``, scalar or (nv,) [N.m.s/rad].
        obstacles: The scenario's obstacles, added as static bodies.
        max_speed: A joint speed above this counts as divergence [rad/s].
        query_distance: Distances are computed up to this range [m] (farther is reported as
            this value): the smaller, the cheaper.
        plant: How the simulated robot differs from the model (:mod:`softprio_qp.plant`): every
            link moving with joint ``j`` has its mass and inertia scaled by the plant's factor
            ``j``, the armature and friction are the plant's, the torques go through its channel.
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
    ) -> None:
        pb = import_pybullet()
        super().__init__(robot, dt, substeps, damping, max_speed, plant)
        self.pb = pb
        self.query_distance = float(query_distance)
        self._h_damping = np.diag(self.damping * self.dt / self.substeps)
        self.armature = np.asarray(self.plant_model.armature, dtype=float).copy()
        self._implicit = bool(np.any(self.damping > 0.0) or np.any(self.armature > 0.0))
        self._data = self.plant_model.createData()
        self.client = pb.connect(pb.DIRECT)
        cid = self.client
        pb.setGravity(*robot.model.gravity.linear, physicsClientId=cid)
        pb.setTimeStep(self.dt / self.substeps, physicsClientId=cid)
        with tempfile.TemporaryDirectory() as folder:
            urdf = resolved_urdf(robot, folder)
            with _c_output_silenced():  # its warnings about the URDF's inertias would clutter the output
                self.body = pb.loadURDF(
                    str(urdf), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid
                )
        self.joints, self.moving_links = self._map_joints(robot)
        for link in [-1, *range(pb.getNumJoints(self.body, physicsClientId=cid))]:
            # pybullet's default link damping is not in the model
            pb.changeDynamics(
                self.body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=cid
            )
        for joint in self.joints:  # no joint-limit stops either: a range is a checked constraint, as in Pinocchio
            pb.changeDynamics(self.body, joint, jointLowerLimit=-1e10, jointUpperLimit=1e10, physicsClientId=cid)
        pb.setJointMotorControlArray(
            self.body, self.joints, pb.VELOCITY_CONTROL, forces=[0.0] * len(self.joints), physicsClientId=cid
        )
        if plant is not None and self.plant_model is not robot.model:
            self._scale_links(plant.mass_scale)
        self.obstacles = list(obstacles)
        self.obstacle_bodies = [self._add(o) for o in self.obstacles]
        self._moving = [(o, b) for o, b in zip(self.obstacles, self.obstacle_bodies) if isinstance(o, MovingSphere)]
        self._time = 0.0  # [s], what places the moving obstacles
        self._log: list[list[float]] = []
        self.q = np.zeros(robot.nq)
        self.qd = np.zeros(robot.nv)

    def _map_joints(self, robot: Robot) -> tuple[list[int], list[int]]:
        """pybullet's index of each of the model's joints, in the model's order, and the links
        that move with them.

        Raises:
            ConfigurationError: For a joint of the model pybullet did not load, or a movable
                joint of the file that the model locks.
        """
        pb, cid = self.pb, self.client
        by_name = {}
        parent = {}
        for j in range(pb.getNumJoints(self.body, physicsClientId=cid)):
            info = pb.getJointInfo(self.body, j, physicsClientId=cid)
            by_name[info[1].decode()] = (j, info[2])
            parent[j] = info[16]
        missing = [name for name in robot.joint_names if name not in by_name]
        if missing:
            raise ConfigurationError(f"joints {missing} of the model are not in pybullet's load of {robot.urdf}")
        joints = [by_name[name][0] for name in robot.joint_names]
        arm = set(joints)
        others = [j for j, kind in by_name.values() if kind != pb.JOINT_FIXED and j not in arm]
        if others:
            raise ConfigurationError(
                f"{robot.urdf} has movable joints the model locks ({others}); pybullet replay supports "
                "models whose every movable joint is controlled"
            )

        def moves(link: int) -> bool:
            while link >= 0:
                if link in arm:
                    return True
                link = parent[link]
            return False

        self._parents = parent
        return joints, [j for j in parent if moves(j)]

    def _scale_links(self, mass_scale: np.ndarray) -> None:
        """Scale the mass and inertia of every link by the factor of the joint it moves with
        (the nearest model joint up its chain: Pinocchio merges fixed links into that body)."""
        pb, cid = self.pb, self.client
        index = {joint: i for i, joint in enumerate(self.joints)}
        for link in self.moving_links:
            owner = link
            while owner not in index:
                owner = self._parents[owner]
            s = float(mass_scale[index[owner]])
            info = pb.getDynamicsInfo(self.body, link, physicsClientId=cid)
            inertia = [s * float(v) for v in info[2]]
            pb.changeDynamics(self.body, link, mass=s * info[0], localInertiaDiagonal=inertia, physicsClientId=cid)

    def _add(self, obstacle: Obstacle) -> int:
        pb, cid = self.pb, self.client
        if isinstance(obstacle, Box):
            shape = pb.createCollisionShape(
                pb.GEOM_BOX, halfExtents=obstacle.half_extents.tolist(), physicsClientId=cid
            )
            visual = pb.createVisualShape(
                pb.GEOM_BOX,
                halfExtents=obstacle.half_extents.tolist(),
                rgbaColor=[0.6, 0.6, 0.6, 1],
                physicsClientId=cid,
            )
            return int(
                pb.createMultiBody(
                    0.0,
                    shape,
                    visual,
                    basePosition=obstacle.center.tolist(),
                    baseOrientation=_quaternion(obstacle.rotation),
                    physicsClientId=cid,
                )
            )
        if isinstance(obstacle, HalfSpace):
            shape = pb.createCollisionShape(pb.GEOM_PLANE, planeNormal=obstacle.normal.tolist(), physicsClientId=cid)
            return int(
                pb.createMultiBody(
                    0.0, shape, basePosition=(obstacle.normal * obstacle.offset).tolist(), physicsClientId=cid
                )
            )
        if isinstance(obstacle, MovingSphere):  # a kinematic body, moved along its path every substep
            shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=obstacle.radius, physicsClientId=cid)
            visual = pb.createVisualShape(
                pb.GEOM_SPHERE, radius=obstacle.radius, rgbaColor=[0.8, 0.3, 0.2, 1], physicsClientId=cid
            )
            start = obstacle.start.tolist()
            return int(pb.createMultiBody(0.0, shape, visual, basePosition=start, physicsClientId=cid))
        raise ConfigurationError(
            f"pybullet replay knows boxes, half-spaces and moving spheres, not {type(obstacle).__name__}"
        )

    def _place_moving(self, t: float) -> None:
        """Put every moving obstacle where it is at time ``t`` [s], with its velocity."""
        for obstacle, body in self._moving:  # found once, at construction: nothing to do without any
            centre, velocity, _ = obstacle.motion(np.array([t]))
            self.pb.resetBasePositionAndOrientation(body, centre[0].tolist(), [0, 0, 0, 1], physicsClientId=self.client)
            self.pb.resetBaseVelocity(body, velocity[0].tolist(), [0, 0, 0], physicsClientId=self.client)

    def close(self) -> None:
        """Disconnect from pybullet."""
        if self.client is not None and self.pb.isConnected(self.client):
            self.pb.disconnect(self.client)

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    def _read(self) -> tuple[np.ndarray, np.ndarray]:
        states = self.pb.getJointStates(self.body, self.joints, physicsClientId=self.client)
        angles, speeds = np.array([s[:2] for s in states]).T
        return angles, speeds

    def _record_distances(self) -> None:
        row = []
        for body in self.obstacle_bodies:
            points = self.pb.getClosestPoints(self.body, body, self.query_distance, physicsClientId=self.client)
            own = [p[8] for p in points if p[3] in self.moving_links]
            row.append(min(own) if own else self.query_distance)
        self._log.append(row)

    @property
    def distances(self) -> np.ndarray:
        """Per recorded state, the smallest distance of the moving links to each obstacle [m],
        shape (states, obstacles)."""
        return np.asarray(self._log, dtype=float).reshape(-1, len(self.obstacle_bodies))

    def _implicit_velocity(self, angles: np.ndarray, speeds: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
        """``qd+`` of ``(M + h D) qd+ = M qd + h (u - f)`` at pybullet's state (Pinocchio's M with
        the armature, f)."""
        import pinocchio as pin
        from scipy.linalg import blas, lapack

        q = self.robot.configurations(angles[None])[0]
        upper = pin.crba(self.plant_model, self._data, q)  # the upper triangle of M is filled
        bias = pin.nonLinearEffects(self.plant_model, self._data, q, speeds)
        rhs = blas.dsymv(1.0, upper, speeds, lower=0) + h * (u - bias)  # M qd + h (u - f)
        return cast("np.ndarray", lapack.dposv(upper + self._h_damping, rhs, lower=0)[1])  # (M + h D)^-1 rhs

    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Set the state (pinocchio coordinates); returns copies of ``(q, qd)``."""
        angles = self.robot.joint_angles(np.asarray(q0, dtype=float))
        for joint, angle, speed in zip(self.joints, angles, np.asarray(qd0, dtype=float)):
            self.pb.resetJointState(self.body, joint, float(angle), float(speed), physicsClientId=self.client)
        self._time = 0.0
        self._place_moving(0.0)
        self._log = []
        self._record_distances()
        self.q, self.qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
        self.start_channel(self.q, self.qd)
        return self.q.copy(), self.qd.copy()

    def step(self, u: np.ndarray, kin: Kinematics | None = None, step: int = -1) -> tuple[np.ndarray, np.ndarray]:
        """Advance one control period under torques ``u`` (nv,) [N.m]; ``kin`` is not needed.

        Raises:
            SimulationDiverged: On a non-finite state or a joint speed above ``max_speed``.
        """
        pb, cid = self.pb, self.client
        u = self.applied(np.asarray(u, dtype=float))
        h = self.dt / self.substeps
        for k in range(self.substeps):
            self._place_moving(self._time + k * h)
            torque = u
            if self._implicit:
                angles, speeds = self._read()
                ahead = self._implicit_velocity(angles, speeds, u, h)
                torque = u - self.damping * ahead - self.armature * (ahead - speeds) / h
            pb.setJointMotorControlArray(
                self.body, self.joints, pb.TORQUE_CONTROL, forces=torque.tolist(), physicsClientId=cid
            )
            pb.stepSimulation(physicsClientId=cid)
        angles, speeds = self._read()
        check_speed(speeds, self.max_speed, step)
        self._time += self.dt
        self._place_moving(self._time)
        self._record_distances()
        self.q, self.qd = self.robot.configuration(angles), speeds
        return self.q, self.qd

    def add_marker(
        self, position: Sequence[float], radius: float = 0.025, rgba: Sequence[float] = (1, 0, 0, 1)
    ) -> None:
        """A small visual sphere (no collision, not in any distance) at ``position`` [m]."""
        pb, cid = self.pb, self.client
        shape = pb.createVisualShape(pb.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba), physicsClientId=cid)
        pb.createMultiBody(0.0, -1, shape, list(position), physicsClientId=cid)

    def render(
        self,
        width: int = 480,
        height: int = 360,
        target: Sequence[float] | None = None,
        yaw: float = 50.0,
        pitch: float = -15.0,
        distance: float = 1.5,
    ) -> np.ndarray:
        """An RGB frame (height, width, 3) of the current state, drawn offscreen by TinyRenderer;
        the camera looks at ``target`` from ``yaw``/``pitch`` [deg] at ``distance`` [m]."""
        pb, cid = self.pb, self.client
        look_at = list(target) if target is not None else [0.0, 0.0, 0.4]
        view = pb.computeViewMatrixFromYawPitchRoll(look_at, distance, yaw, pitch, 0.0, 2, physicsClientId=cid)
        projection = pb.computeProjectionMatrixFOV(55.0, width / height, 0.05, 10.0, physicsClientId=cid)
        image: Any = pb.getCameraImage(
            width, height, view, projection, renderer=pb.ER_TINY_RENDERER, physicsClientId=cid
        )[2]
        return np.asarray(image, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
