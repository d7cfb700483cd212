"""Contacts a mission declares, and the conditions a contact's wrench must meet to hold.

A :class:`SoleContact` is a rectangular sole held flat (a 6-D contact: force and torque), its
size read from the robot's collision geometry unless given; a :class:`PointContact` is a point
held in place (a 3-D contact: force only), such as a hand on a table. The simulator holds each
contact rigidly (``pin.constraintDynamics``) and reports its wrench every step, expressed in the
contact's frame at its origin, as the environment exerts it on the robot: ``(f, tau)`` with
``f_z`` the normal force (pushing the robot off the surface when positive).

A contact holds while its wrench is one that the surface can exert. For a rectangular sole of
half-size ``X x Y`` with Coulomb friction at its corners, the set of such wrenches (the contact
wrench cone) has a closed form (Caron, Pham and Nakamura, "Stability of surface contacts for
humanoid robots: closed-form formulae of the contact wrench cone for rectangular support areas",
ICRA 2015): friction on the resultant force, the centre of pressure inside the sole, and two
bounds on the yaw torque. :meth:`SoleContact.margins` gives each condition's margin (``>= 0``:
it holds), with the friction cone linearised as the pyramid inscribed in it (``|f_x|, |f_y| <=
mu / sqrt(2) f_z``, so every wrench allowed is inside the true cone), a minimum normal force, and
the centre of pressure kept ``cop_margin`` inside the sole's edges. The tests check the closed
form against its definition: a linear program over the four corners' forces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .errors import ConfigurationError, check_number

#: A contact's conditions, in the order they are checked and reported.
CONDITIONS = ("normal force", "friction", "centre of pressure", "yaw torque")


@dataclass(frozen=True)
class SoleContact:
    """A rectangular sole held flat on the floor: a 6-D contact.

    Attributes:
        frame: The sole's frame: its origin on the sole's surface, ``z`` its outward normal
            (pointing into the robot's foot, away from the floor).
        friction: Coulomb friction coefficient ``mu`` of the floor (the linearised cone is the
            pyramid inscribed in it).
        min_normal: The least normal force the contact holds with [N].
        cop_margin: How far inside the sole's edges the centre of pressure must stay [m].
        half_length: Half the sole's extent along the frame's ``x`` [m] (``None``: from the
            robot's collision geometry, :func:`sole_rectangle`).
        half_width: Half its extent along ``y`` [m] (``None``: from the geometry).
        centre: Where the sole's rectangle is centred in the frame's ``(x, y)`` [m] (``None``:
            from the geometry).
    """

    frame: str
    friction: float = 0.5
    min_normal: float = 10.0
    cop_margin: float = 0.01
    half_length: float | None = None
    half_width: float | None = None
    centre: tuple[float, float] | None = None

    #: Entries of the contact's wrench: force and torque.
    size = 6

    def __post_init__(self) -> None:
        _check_common(self.frame, self.friction, self.min_normal)
        check_number("sole contact cop_margin [m]", self.cop_margin, 0.0, 1.0)
        for what in ("half_length", "half_width"):
            value = getattr(self, what)
            if value is not None:
                check_number(f"sole contact {what} [m]", value, 1e-4, 10.0)
        if self.half_length is not None and self.half_width is not None:
            if self.cop_margin >= min(self.half_length, self.half_width):
                raise ConfigurationError(
                    f"sole contact {self.frame}: cop_margin {self.cop_margin} m leaves no room inside a sole of "
                    f"half-size {self.half_length} x {self.half_width} m"
                )

    @property
    def name(self) -> str:
        """The contact's name: its frame's."""
        return self.frame

    def resolved(self, robot: Any) -> SoleContact:
        """This contact with its sole's size and centre filled in from ``robot``'s collision
        geometry where they were not given (:func:`sole_rectangle`).

        Raises:
            UnknownNameError: For a frame not in the model (listing its frames).
            ConfigurationError: When the sole's size is not given and the frame's body has no
                collision geometry to read it from.
        """
        robot.frame_id(self.frame)
        if self.half_length is not None and self.half_width is not None and self.centre is not None:
            return self
        half_length, half_width, centre = sole_rectangle(robot, self.frame)
        return replace(
            self,
            half_length=half_length if self.half_length is None else self.half_length,
            half_width=half_width if self.half_width is None else self.half_width,
            centre=centre if self.centre is None else self.centre,
        )

    def rectangle(self) -> tuple[float, float, tuple[float, float]]:
        """The sole's half length and half width [m] and its centre in the frame's ``(x, y)`` [m].

        Raises:
            ConfigurationError: When the sole's size is not known yet (call :meth:`resolved`).
        """
        if self.half_length is None or self.half_width is None:
            raise ConfigurationError(f"sole contact {self.frame}: its size is not known; resolve it on the robot first")
        return self.half_length, self.half_width, self.centre if self.centre is not None else (0.0, 0.0)

    def corners(self) -> np.ndarray:
        """The rectangle's four corners in the sole's frame (4, 3) [m], counter-clockwise, ``z = 0``."""
        big_x, big_y, (cx, cy) = self.rectangle()
        signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
        return np.column_stack([cx + signs[:, 0] * big_x, cy + signs[:, 1] * big_y, np.zeros(4)])

    def margins(self, wrench: np.ndarray) -> dict[str, float]:
        """Each condition's margin for ``wrench`` ``(f_x, f_y, f_z, tau_x, tau_y, tau_z)`` in the
        sole's frame at its origin: ``>= 0`` when it holds. Normal force and friction in N, the
        centre of pressure in m (its distance inside the shrunk sole), the yaw torque in N.m.

        Raises:
            ConfigurationError: When the sole's size is not known yet (call :meth:`resolved`).
        """
        big_x, big_y, (cx, cy) = self.rectangle()
        fx, fy, fz, tx, ty, tz = (float(w) for w in wrench)
        # about the rectangle's centre: tau_c = tau - c x f
        tx, ty, tz = tx - cy * fz, ty + cx * fz, tz - (cx * fy - cy * fx)
        mu = self.friction / math.sqrt(2.0)
        if fz > 0.0:
            cop = min(big_x - self.cop_margin - abs(ty / fz), big_y - self.cop_margin - abs(tx / fz))
        else:
            cop = -min(big_x, big_y)  # no pressure, no centre of pressure
        return {
            "normal force": fz - self.min_normal,
            "friction": min(mu * fz - abs(fx), mu * fz - abs(fy)),
            "centre of pressure": cop,
            "yaw torque": yaw_torque_margin(fx, fy, fz, tx, ty, tz, big_x, big_y, mu),
        }

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The same conditions as linear rows ``C w <= d`` on the wrench (17 of them): the
        normal force, the four faces of the friction pyramid, the four edges of the shrunk sole
        for the centre of pressure (``|tau| <= (half-size - margin) f_z``) and the eight faces
        of the two yaw bounds (their absolute values unfolded). A wrench meets every row exactly
        when every margin of :meth:`margins` is ``>= 0``: the form a QP takes them in."""
        big_x, big_y, (cx, cy) = self.rectangle()
        # the wrench about the rectangle's centre, as a matrix on the wrench about the origin
        about = np.eye(6)
        about[3, 2], about[4, 2], about[5, 0], about[5, 1] = -cy, cx, cy, -cx
        mu = self.friction / math.sqrt(2.0)
        rows: list[list[float]] = [[0, 0, -1, 0, 0, 0]]  # -f_z <= -f_min
        for s in (1.0, -1.0):
            rows += [[s, 0, -mu, 0, 0, 0], [0, s, -mu, 0, 0, 0]]
            rows += [[0, 0, -(big_y - self.cop_margin), s, 0, 0], [0, 0, -(big_x - self.cop_margin), 0, s, 0]]
        spread = mu * (big_x + big_y)
        for s1 in (1.0, -1.0):
            for s2 in (1.0, -1.0):
                # tau_z >= -spread f_z + |Y f_x - mu tau_x| + |X f_y - mu tau_y|
                rows.append([s1 * big_y, s2 * big_x, -spread, -s1 * mu, -s2 * mu, -1.0])
                # tau_z <= spread f_z - |Y f_x + mu tau_x| - |X f_y + mu tau_y|
                rows.append([s1 * big_y, s2 * big_x, -spread, s1 * mu, s2 * mu, 1.0])
        bound = np.zeros(len(rows))
        bound[0] = -self.min_normal
        return np.array(rows, dtype=float) @ about, bound


@dataclass(frozen=True)
class PointContact:
    """A point held in place (a hand on a table, a fingertip): a 3-D contact, force only.

    Attributes:
        frame: The point's frame; ``z`` is the surface's outward normal at it.
        friction: Coulomb friction coefficient ``mu`` (inscribed pyramid).
        min_normal: The least normal force the contact holds with [N].
    """

    frame: str
    friction: float = 0.5
    min_normal: float = 1.0

    #: Entries of the contact's wrench: the force.
    size = 3

    def __post_init__(self) -> None:
        _check_common(self.frame, self.friction, self.min_normal)

    @property
    def name(self) -> str:
        """The contact's name: its frame's."""
        return self.frame

    def resolved(self, robot: Any) -> PointContact:
        """This contact, its frame checked on ``robot`` (a point has nothing to read)."""
        robot.frame_id(self.frame)
        return self

    def margins(self, wrench: np.ndarray) -> dict[str, float]:
        """The margins of the force ``(f_x, f_y, f_z)`` in the point's frame [N] (``>= 0``: holds)."""
        fx, fy, fz = (float(w) for w in wrench)
        mu = self.friction / math.sqrt(2.0)
        return {"normal force": fz - self.min_normal, "friction": min(mu * fz - abs(fx), mu * fz - abs(fy))}

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The conditions as linear rows ``C f <= d`` (5): the normal force and the pyramid's faces."""
        mu = self.friction / math.sqrt(2.0)
        rows = [[0.0, 0.0, -1.0], [1.0, 0.0, -mu], [-1.0, 0.0, -mu], [0.0, 1.0, -mu], [0.0, -1.0, -mu]]
        return np.array(rows), np.array([-self.min_normal, 0.0, 0.0, 0.0, 0.0])


Contact = SoleContact | PointContact


def yaw_torque_margin(
    fx: float, fy: float, fz: float, tx: float, ty: float, tz: float, big_x: float, big_y: float, mu: float
) -> float:
    """How far the yaw torque ``tz`` is inside its two bounds [N.m] for a wrench about the centre of
    an ``X x Y`` rectangle whose corners have friction pyramids of coefficient ``mu``
    (Caron, Pham and Nakamura 2015):
    ``tau_min = -mu (X + Y) f_z + |Y f_x - mu tau_x| + |X f_y - mu tau_y|`` and
    ``tau_max = mu (X + Y) f_z - |Y f_x + mu tau_x| - |X f_y + mu tau_y|``."""
    low = -mu * (big_x + big_y) * fz + abs(big_y * fx - mu * tx) + abs(big_x * fy - mu * ty)
    high = mu * (big_x + big_y) * fz - abs(big_y * fx + mu * tx) - abs(big_x * fy + mu * ty)
    return min(tz - low, high - tz)


def sole_rectangle(robot: Any, frame: str) -> tuple[float, float, tuple[float, float]]:
    """The sole under ``frame``: half its length (``x``) and width (``y``) [m] and its centre in the
    frame's ``(x, y)`` [m], read from the collision geometry of the frame's body: of the shapes
    on that body, the one whose lowest face is nearest the frame's ``z = 0`` plane, its bounding
    box in the frame.

    Raises:
        ConfigurationError: When the body has no collision geometry.
    """
    import pinocchio as pin

    model = robot.model
    placement = model.frames[robot.frame_id(frame)].placement  # the frame in its joint's frame
    joint = model.frames[robot.frame_id(frame)].parentJoint
    boxes = []
    for obj in robot.geometry_model.geometryObjects if robot.geometry_model is not None else []:
        if obj.parentJoint != joint:
            continue
        corners = _local_corners(obj.geometry)
        if corners is None:
            continue
        in_frame: pin.SE3 = placement.inverse() * obj.placement
        points = corners @ in_frame.rotation.T + in_frame.translation
        boxes.append((abs(float(points[:, 2].min())), points))
    if not boxes:
        raise ConfigurationError(
            f"sole contact {frame}: its body has no collision shape to read the sole's size from; "
            "give half_length, half_width and centre"
        )
    points = min(boxes, key=lambda b: b[0])[1]
    low, high = points.min(axis=0), points.max(axis=0)
    half = (high - low) / 2.0
    centre = (low + high) / 2.0
    return float(half[0]), float(half[1]), (float(centre[0]), float(centre[1]))


def _local_corners(geometry: Any) -> np.ndarray | None:
    """The 8 corners (8, 3) of a collision shape's bounding box in its own frame, or ``None``."""
    try:
        geometry.computeLocalAABB()
        box = geometry.aabb_local
        low, high = np.asarray(box.min_, dtype=float), np.asarray(box.max_, dtype=float)
    except (AttributeError, RuntimeError):
        return None
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        return None
    return np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])


def _check_common(frame: object, friction: object, min_normal: object) -> None:
    if not isinstance(frame, str) or not frame:
        raise ConfigurationError(f"a contact's frame must be a frame name, got {frame!r}")
    check_number(f"contact {frame} friction coefficient", friction, 1e-3, 10.0)
    check_number(f"contact {frame} min_normal [N]", min_normal, 0.0, 1e6)
