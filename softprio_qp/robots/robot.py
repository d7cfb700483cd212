"""Robot: a Pinocchio model with its joint limits, named frames and collision cover."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast, overload

import casadi as ca
import numpy as np
import pinocchio as pin

from ..errors import ConfigurationError, MissingFileError, ShapeError, UnknownNameError
from ..twins import Matrix
from .collada import upright_geometry
from .cover import CollisionCover, build_cover, build_fitted_cover

#: How far a robot's cover reaches past each link's convex hull, at most, by default [m]: balls
#: fitted to the collision meshes (:func:`~softprio_qp.robots.cover.build_fitted_cover`). The
#: shipped robots' fits ship with the package (``robots/data/covers``).
COVER_TOLERANCE = 0.009


@dataclass(frozen=True, eq=False)
class Robot:
    """A rigid-body model and what a controller and a fitness need to know about it.

    Limits are given per velocity coordinate (one per degree of freedom). Joints without
    a position range (``continuous``) have ``-inf`` / ``inf`` bounds.

    Attributes:
        name: Short name (``"jaco"``).
        model: The Pinocchio model (finger or other locked joints already removed).
        urdf: Path of the URDF it was built from.
        lower: Lower joint position limits, shape (nv,) [rad or m].
        upper: Upper joint position limits, shape (nv,) [rad or m].
        velocity_limit: Joint velocity limits, shape (nv,) [rad/s or m/s].
        effort_limit: Joint torque limits, shape (nv,) [N.m or N].
        cover: Capsules and spheres containing each moving link's collision geometry.
        geometry_model: The collision geometry the cover was built from.
        package_dirs: Folders that resolve ``package://`` URIs of the URDF.
        locked_joints: Joints of the URDF the model holds fixed at their neutral position
            (zero angle or displacement): not degrees of freedom, and fixed in every simulator.
        cover_segments: The capsules ``(joint, a, b, radius)`` the links are covered with instead
            of the URDF's collision geometry (:func:`skeleton_geometry`), or ``None``; a physics
            engine replaying the robot collides with these capsules too.
    """

    name: str
    model: pin.Model
    urdf: str
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    effort_limit: np.ndarray
    cover: CollisionCover
    geometry_model: pin.GeometryModel | None = None
    package_dirs: tuple[str, ...] = ()
    locked_joints: tuple[str, ...] = ()
    cover_segments: tuple[tuple[str, tuple[float, ...], tuple[float, ...], float], ...] | None = None
    _angle_q_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    _angle_kind: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int), repr=False)
    _recipe: tuple[Any, ...] = field(default=(), repr=False)

    @functools.cached_property
    def _neutral(self) -> np.ndarray:
        """The model's neutral configuration (computed once)."""
        return np.asarray(pin.neutral(self.model), dtype=float)

    @functools.cached_property
    def plain_angles(self) -> bool:
        """``q`` is the joint angles themselves (no continuous joint, one coordinate each, in order)."""
        return self.nq == self.nv and bool(np.array_equal(self._angle_q_index, np.arange(self.nv)))

    @property
    def nq(self) -> int:
        """Size of the configuration vector ``q``."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Number of degrees of freedom (size of ``qd``, ``qdd`` and ``u``)."""
        return int(self.model.nv)

    @property
    def floating(self) -> bool:
        """Whether the root is a free flyer: the base pose (position and unit quaternion, the
        first 7 entries of ``q``) and twist (the first 6 of ``qd``) are part of the state, and
        no torque acts on them."""
        return bool(self.model.njoints > 1 and self.model.joints[1].shortname() == "JointModelFreeFlyer")

    @property
    def actuated(self) -> np.ndarray:
        """Mask (nv,) of the degrees of freedom a torque acts on: all of them on a fixed base,
        all but the base's 6 on a floating one."""
        mask = np.ones(self.nv, dtype=bool)
        if self.floating:
            mask[:6] = False
        return mask

    @property
    def n_actuated(self) -> int:
        """Number of actuated degrees of freedom (the size of ``tau`` in ``S^T tau``)."""
        return self.nv - 6 if self.floating else self.nv

    @property
    def bounded(self) -> np.ndarray:
        """Mask (nv,) of the degrees of freedom that have a finite position range."""
        return cast("np.ndarray", np.isfinite(self.lower) & np.isfinite(self.upper))

    @property
    def continuous(self) -> np.ndarray:
        """Mask (nv,) of the continuous joints (stored as ``(cos, sin)`` in ``q``)."""
        return cast("np.ndarray", self._angle_kind == 1)

    @property
    def angle_q_index(self) -> np.ndarray:
        """Index in ``q`` of each degree of freedom's angle (its cosine for continuous joints)."""
        return self._angle_q_index

    @overload
    def angle_difference(self, start: np.ndarray, end: np.ndarray) -> np.ndarray: ...
    @overload
    def angle_difference(self, start: ca.SX, end: ca.SX) -> ca.SX: ...
    def angle_difference(self, start: Matrix, end: Matrix) -> Matrix:
        """``end (-) start`` of joint angles (nv,) [rad], numeric or symbolic, wrapped to
        (-pi, pi] for continuous joints (:func:`wrap_angles`): what ``pin.difference`` gives."""
        return wrap_angles(end - start, self.continuous)

    def configurations(self, angles: np.ndarray) -> np.ndarray:
        """Configurations (k, nq) of joint angles (k, nv): :meth:`configuration` for many."""
        angles = np.atleast_2d(np.asarray(angles, dtype=float))
        if angles.shape[1] != self.nv:
            raise ShapeError(f"joint angles must have {self.nv} entries for {self.name}, got {angles.shape[1]}")
        if self.plain_angles:
            return cast("np.ndarray", angles.copy())
        q = np.tile(self._neutral, (len(angles), 1))
        cont = self.continuous
        idx = self._angle_q_index
        q[:, idx[~cont]] = angles[:, ~cont]
        q[:, idx[cont]] = np.cos(angles[:, cont])
        q[:, idx[cont] + 1] = np.sin(angles[:, cont])
        return q

    @property
    def frame_names(self) -> list[str]:
        """Names of all frames of the model."""
        return [str(f.name) for f in self.model.frames]

    @property
    def joint_names(self) -> list[str]:
        """Names of the degrees of freedom, in velocity order (one per entry of ``qd``): each
        moving joint's own name, and for a free-flyer root its six, ``<root>_x``, ``_y``, ``_z``
        (the base's linear velocity) and ``_rx``, ``_ry``, ``_rz`` (its angular velocity), both
        in the base's frame."""
        return _dof_names(self.model)

    def frame_id(self, name: str) -> int:
        """Index of frame ``name``.

        Raises:
            UnknownNameError: Listing the frames of the model.
        """
        if not self.model.existFrame(name):
            raise UnknownNameError("frame", name, self.frame_names)
        return int(self.model.getFrameId(name))

    def joint_angles(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (nv,) of configuration ``q``: ``atan2(sin, cos)`` for continuous joints."""
        return cast("np.ndarray", self.joint_angles_trajectory(self.check_configuration(q))[0])

    def joint_angles_trajectory(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (k, nv) of configurations ``q`` (k, nq)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        angles = q[:, self._angle_q_index].copy()
        cont = self._angle_kind == 1
        idx = self._angle_q_index[cont]
        angles[:, cont] = np.arctan2(q[:, idx + 1], q[:, idx])
        return cast("np.ndarray", angles)

    def configuration(self, angles: Sequence[float] | np.ndarray) -> np.ndarray:
        """Configuration ``q`` (nq,) of joint angles (nv,) [rad or m].

        Raises:
            ShapeError: If ``angles`` does not have ``nv`` entries.
        """
        angles = np.asarray(angles, dtype=float).reshape(-1)
        if angles.shape != (self.nv,):
            raise ShapeError(f"joint angles must have {self.nv} entries for {self.name}, got {angles.size}")
        q = self._neutral.copy()
        for k in range(self.nv):
            i = self._angle_q_index[k]
            if self._angle_kind[k] == 1:
                q[i], q[i + 1] = np.cos(angles[k]), np.sin(angles[k])
            else:
                q[i] = angles[k]
        return cast("np.ndarray", q)

    def check_configuration(self, q: np.ndarray, what: str = "configuration") -> np.ndarray:
        """``q`` as a float array of size ``nq``, or a :class:`ShapeError` naming ``what``."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.nq,):
            raise ShapeError(f"{what} must have nq = {self.nq} entries for {self.name}, got {q.size}")
        return q


@overload
def wrap_angles(d: np.ndarray, continuous: np.ndarray) -> np.ndarray: ...
@overload
def wrap_angles(d: ca.SX, continuous: np.ndarray) -> ca.SX: ...
def wrap_angles(d: Matrix, continuous: np.ndarray) -> Matrix:
    """Angle differences ``d`` (k,) with the entries of the continuous joints (mask ``continuous``,
    (k,)) wrapped to (-pi, pi] by ``atan2(sin d, cos d)``; numeric or symbolic, one definition."""
    if not continuous.any():
        return d
    if isinstance(d, ca.SX):
        return ca.vertcat(*[ca.atan2(ca.sin(d[i]), ca.cos(d[i])) if c else d[i] for i, c in enumerate(continuous)])
    wrapped = np.array(d, dtype=float)
    wrapped[continuous] = np.arctan2(np.sin(wrapped[continuous]), np.cos(wrapped[continuous]))
    return wrapped


def _dof_names(model: pin.Model) -> list[str]:
    """One name per velocity coordinate of ``model`` (:attr:`Robot.joint_names`)."""
    out: list[str] = []
    for name, joint in zip(model.names[1:], model.joints[1:]):
        if joint.nv == 1:
            out.append(str(name))
        elif joint.shortname() == "JointModelFreeFlyer":
            out += [f"{name}_{axis}" for axis in ("x", "y", "z", "rx", "ry", "rz")]
        else:
            out += [f"{name}[{k}]" for k in range(joint.nv)]
    return out


def _angle_indices(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """Per velocity index: the q index and the kind (0 plain 1-D, 1 cos/sin, -1 other)."""
    q_index = np.zeros(model.nv, dtype=int)
    kind = np.full(model.nv, -1, dtype=int)
    for joint in model.joints[1:]:
        if joint.nv != 1:
            continue
        if joint.nq == 1:
            kind[joint.idx_v] = 0
        elif joint.nq == 2:
            kind[joint.idx_v] = 1
        q_index[joint.idx_v] = joint.idx_q
    return q_index, kind


def build_robot(
    name: str,
    model: pin.Model,
    geometry_model: pin.GeometryModel,
    urdf: str,
    package_dirs: Sequence[str] = (),
    sphere_spacing: float = 0.03,
    locked_joints: Sequence[str] = (),
    cover_tolerance: float | None = COVER_TOLERANCE,
) -> Robot:
    """Assemble a :class:`Robot` from a model and its collision geometry (the cover as
    :func:`from_urdf` says)."""
    q_index, kind = _angle_indices(model)
    lower = np.full(model.nv, -np.inf)
    upper = np.full(model.nv, np.inf)
    for v in range(model.nv):
        if kind[v] == 0:
            lo, hi = float(model.lowerPositionLimit[q_index[v]]), float(model.upperPositionLimit[q_index[v]])
            if np.isfinite(lo) and np.isfinite(hi) and hi > lo and max(abs(lo), abs(hi)) < 1e10:
                lower[v], upper[v] = lo, hi
    velocity = np.asarray(model.velocityLimit, dtype=float).copy()
    effort = np.asarray(model.effortLimit, dtype=float).copy()
    velocity[~((velocity > 0) & (velocity < 1e300))] = np.inf  # a free flyer's twist has no limit
    effort[~((effort > 0) & (effort < 1e300))] = np.inf
    for array in (lower, upper, velocity, effort):
        array.setflags(write=False)
    if cover_tolerance is None:
        cover = build_cover(model, geometry_model, sphere_spacing=sphere_spacing)
    else:
        cover = build_fitted_cover(model, geometry_model, tolerance=cover_tolerance)
    return Robot(
        name=name,
        model=model,
        urdf=str(urdf),
        lower=lower,
        upper=upper,
        velocity_limit=velocity,
        effort_limit=effort,
        cover=cover,
        geometry_model=geometry_model,
        package_dirs=tuple(str(p) for p in package_dirs),
        locked_joints=tuple(str(j) for j in locked_joints),
        _angle_q_index=q_index,
        _angle_kind=kind,
    )


def from_urdf(
    path: str | Path,
    *,
    name: str | None = None,
    package_dirs: Sequence[str | Path] = (),
    locked_joints: Sequence[str] = (),
    sphere_spacing: float = 0.03,
    armature: float | Sequence[float] | None = None,
    cover_segments: Sequence[tuple[str, Sequence[float], Sequence[float], float]] | None = None,
    floating: bool = False,
    cover_tolerance: float | None = COVER_TOLERANCE,
) -> Robot:
    """Load a URDF as a :class:`Robot`, its root fixed to the world or floating.

    Args:
        path: The URDF file.
        name: Short name; the file's stem by default.
        package_dirs: Folders resolving ``package://`` mesh URIs.
        locked_joints: Joints to fix at their neutral position (e.g. fingers).
        sphere_spacing: Spacing of the collision spheres along each link's capsule [m] (the
            capsule cover, :func:`~softprio_qp.robots.cover.build_cover`).
        armature: Reflected rotor inertia of each joint's drive (``N^2 J_rotor`` for a gear
            ratio ``N``), scalar or one per degree of freedom [kg m^2]; URDF has no field for
            it. It is added to the diagonal of ``M`` (Pinocchio's ``model.armature``), so the
            controllers, both simulators and the compiled code all see it.
        cover_segments: Cover the links with these capsules ``(joint, a, b, radius)`` — a segment
            from ``a`` to ``b`` [m] in the joint's frame, swept by ``radius`` [m] — instead of
            the URDF's collision geometry (:func:`skeleton_geometry`; for a URDF whose meshes
            are too coarse or too loose a cover). Links without a segment are not covered.
        floating: Give the root a free-flyer joint (Pinocchio's ``JointModelFreeFlyer``): the
            base's pose, a position and a unit quaternion, is the first 7 entries of ``q``, its
            twist the first 6 of ``qd`` (in the base frame), integrated on the Lie group
            (``pin.integrate``); no torque acts on them (:attr:`Robot.actuated`).
        cover_tolerance: How far the balls fitted to each link's meshes may reach past its convex
            hull [m] (:func:`.cover.build_fitted_cover`); ``None``: a capsule per link, spheres
            along it (``check-robot --capsules``). Unread with ``cover_segments``.

    Raises:
        FileNotFoundError: If the URDF does not exist.
        UnknownNameError: If a locked joint is not in the model (the joints are listed).
    """
    path = Path(path)
    dirs = [str(p) for p in package_dirs]
    model, geometry_model = _read_urdf(path, dirs, locked_joints, floating)
    if cover_segments is not None:
        geometry_model = skeleton_geometry(model, cover_segments)
        cover_tolerance = None  # the hand-written capsules are the cover
    if armature is not None:
        model.armature[:] = _armature(armature, model.nv)
    if cover_tolerance is not None and not cover_tolerance > 0.0:
        raise ConfigurationError(f"cover_tolerance must be a positive distance [m] or None, got {cover_tolerance}")
    robot = build_robot(
        name or path.stem, model, geometry_model, str(path), dirs, sphere_spacing, locked_joints, cover_tolerance
    )
    _remember(robot, path, cover_segments, {
        "name": name, "package_dirs": dirs, "locked_joints": list(locked_joints), "sphere_spacing": sphere_spacing,
        "armature": None if armature is None else np.asarray(armature, dtype=float).tolist(),
        "floating": floating, "cover_tolerance": cover_tolerance,
    })  # fmt: skip
    return robot


def with_fitted_cover(robot: Robot, tolerance: float | None) -> Robot:
    """``robot`` loaded again from its URDF with the same options, its links covered by balls
    fitted to their meshes (``from_urdf(..., cover_tolerance=tolerance)``); ``tolerance=None``:
    by a capsule per link and spheres along it instead (:func:`with_capsule_cover`).

    Raises:
        ConfigurationError: For a robot covered by hand-written capsules (``cover_segments``).
    """
    if robot.cover_segments is not None:
        raise ConfigurationError(
            f"{robot.name}'s cover is its hand-written capsules (cover_segments): --cover-tolerance fits none"
        )
    return from_urdf(
        robot.urdf, name=robot.name, package_dirs=robot.package_dirs, locked_joints=robot.locked_joints,
        floating=robot.floating, armature=np.asarray(robot.model.armature).tolist(), cover_tolerance=tolerance,
    )  # fmt: skip


def with_capsule_cover(robot: Robot) -> Robot:
    """``robot`` loaded again from its URDF with the same options, each link covered by one
    capsule around its collision geometry and spheres along it (the cover before the fitted one:
    cheaper, looser by centimetres); a robot covered by hand-written capsules (``cover_segments``)
    as it is."""
    return robot if robot.cover_segments is not None else with_fitted_cover(robot, None)


def _remember(robot: Robot, path: Path, cover_segments: Any, options: dict[str, Any]) -> None:
    """Keep on ``robot`` its capsules and the recipe that rebuilds it (for pickling)."""
    segments = None
    if cover_segments is not None:
        segments = [(str(j), list(map(float, a)), list(map(float, b)), float(r)) for j, a, b, r in cover_segments]
        object.__setattr__(robot, "cover_segments", tuple((j, tuple(a), tuple(b), r) for j, a, b, r in segments))
    object.__setattr__(robot, "_recipe", ("urdf", str(path), {**options, "cover_segments": segments}))


def _read_urdf(path: Path, dirs: list[str], locked_joints: Sequence[str], floating: bool = False) -> tuple[Any, Any]:
    """The model and collision geometry of the URDF at ``path`` (its root on a free flyer when
    ``floating``), ``locked_joints`` fixed at their neutral position; relative mesh paths resolve
    against the URDF's own folder."""
    if not path.is_file():
        raise MissingFileError(f"URDF not found: {path}")
    search = [*dirs, str(path.resolve().parent)]
    try:
        model = (
            pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
            if floating
            else pin.buildModelFromUrdf(str(path))
        )
        geometry_model = pin.buildGeomFromUrdf(model, str(path), pin.COLLISION, package_dirs=search)
        upright_geometry(geometry_model)  # a Y_UP COLLADA mesh turned as its URDF means it
    except (RuntimeError, ValueError) as exc:  # what Pinocchio raises on a file it cannot parse
        raise ConfigurationError(f"Pinocchio cannot read the URDF {path}: {str(exc).strip()[:300]}") from None
    if locked_joints:
        ids = []
        for joint in locked_joints:
            if not model.existJointName(joint):
                raise UnknownNameError("joint", joint, [str(n) for n in model.names[1:]])
            ids.append(model.getJointId(joint))
        model, geometry_model = pin.buildReducedModel(model, geometry_model, ids, pin.neutral(model))
    if model.nv == 0:
        raise ConfigurationError(f"{path} has no moving joint")
    return model, geometry_model


def _armature(armature: float | Sequence[float], nv: int) -> np.ndarray:
    """The drives' armature as ``nv`` checked values [kg m^2]."""
    values = np.asarray(armature, dtype=float)
    if values.ndim == 0:
        values = np.full(nv, float(values))
    if values.shape != (nv,) or not np.all(np.isfinite(values)) or np.any(values < 0.0):
        raise ConfigurationError(
            f"armature must be one non-negative value or nv = {nv} of them [kg m^2], got {armature}"
        )
    return values


def skeleton_geometry(
    model: pin.Model, segments: Sequence[tuple[str, Sequence[float], Sequence[float], float]]
) -> pin.GeometryModel:
    """A collision geometry of capsules on the kinematic chain: one per ``(joint, a, b, radius)``,
    the segment ``a -> b`` [m] in the joint's frame swept by a ball of ``radius`` [m].

    Raises:
        UnknownNameError: For a joint not in the model (listing the joints).
        ConfigurationError: For a non-positive radius or a non-finite point.
    """
    try:
        import coal as fcl
    except ImportError:  # pinocchio < 3.3 ships it as hppfcl
        import hppfcl as fcl

    geometry = pin.GeometryModel()
    for k, (joint, a, b, radius) in enumerate(segments):
        if not model.existJointName(joint):
            raise UnknownNameError("joint", joint, [str(n) for n in model.names[1:]])
        start, end = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        if start.shape != (3,) or end.shape != (3,) or not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
            raise ConfigurationError(f"cover segment {k} on {joint}: a and b must be finite 3-vectors [m]")
        if not radius > 0.0:
            raise ConfigurationError(f"cover segment {k} on {joint}: radius must be positive, got {radius}")
        axis = end - start
        length = float(np.linalg.norm(axis))
        z = axis / length if length > 0.0 else np.array([0.0, 0.0, 1.0])
        rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), z).matrix()
        placement = pin.SE3(rotation, (start + end) / 2.0)
        joint_id = model.getJointId(joint)
        shape = fcl.Capsule(float(radius), length)
        geometry.addGeometryObject(pin.GeometryObject(f"{joint}_cover_{k}", joint_id, placement, shape))
    return geometry
