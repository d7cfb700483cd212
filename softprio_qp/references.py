"""Reference trajectories for tasks: constant targets and minimum-jerk transitions.

Each reference is sampled once per rollout over the whole time grid. A task is given one of the
:class:`Reference` kinds — a held target, a path :class:`Toward` its target from where the task
starts, a :class:`FramePath` (a point leaving a frame), a :class:`Motion` (a moving obstacle) —
and the reference, not the task, decides its rows' ``x*``, ``xd*`` and ``xdd*``.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any, cast

import casadi as ca
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .errors import ConfigurationError, ShapeError, check_choice

if TYPE_CHECKING:
    from .robots import Robot


def minimum_jerk(times: np.ndarray, duration: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk phase ``s(t)`` from 0 to 1 over ``duration`` and its derivatives.

    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` with ``tau = t / duration`` clipped to [0, 1]
    (Flash & Hogan 1985). A ``duration`` of ``None`` or 0 gives a step (``s = 1`` throughout).

    Returns:
        ``(s, sd, sdd)``, each of shape ``times.shape`` [1, 1/s, 1/s^2].
    """
    times = np.asarray(times, dtype=float)
    if duration is None or duration <= 0.0:
        return np.ones_like(times), np.zeros_like(times), np.zeros_like(times)
    tau = np.clip(times / duration, 0.0, 1.0)
    active = (times >= 0.0) & (times <= duration)
    s = _phase(tau)
    sd = np.where(active, 30.0 * tau**2 * (1.0 - tau) ** 2 / duration, 0.0)
    sdd = np.where(active, 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / duration**2, 0.0)
    return s, sd, sdd


def minimum_jerk_path(
    start: np.ndarray, delta: np.ndarray, times: np.ndarray, duration: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The straight minimum-jerk path from ``start`` by ``delta`` over ``duration``: the value,
    rate and acceleration at each of ``times``, shapes ``(T, n)`` (:func:`minimum_jerk`)."""
    s, sd, sdd = minimum_jerk(times, duration)
    return start + s[:, None] * delta, sd[:, None] * delta, sdd[:, None] * delta


def symbolic_minimum_jerk_phase(t: ca.SX, duration: ca.SX) -> ca.SX:
    """The phase ``s(t)`` of :func:`minimum_jerk` as a CasADi expression (``duration > 0``)."""
    return cast("ca.SX", _phase(ca.fmin(ca.fmax(t / duration, 0.0), 1.0)))


def _phase(tau: Any) -> Any:
    """``10 tau^3 - 15 tau^4 + 6 tau^5``, plain arithmetic for both forms."""
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


# -- what a task follows ---------------------------------------------------------------------------
class Space:
    """Where a task's value lives: how a target is read for a robot, and how a value moves by a
    tangent (an error) in it. The error itself is the task's own (``x* (-) x``); a space lets the
    reference start where the error says the task is, ``x0 = x* (+) (-e)``."""

    name = "vector"

    def prepare(self, target: np.ndarray, robot: Robot) -> np.ndarray:
        """The target as the flat value of the reference (ref_size,) for ``robot``."""
        return cast("np.ndarray", np.asarray(target, dtype=float).ravel().copy())

    def retract(self, value: np.ndarray, tangents: np.ndarray) -> np.ndarray:
        """``value (+) v`` for each row ``v`` of ``tangents`` (T, dim): values (T, ref_size)."""
        return cast("np.ndarray", value + tangents)


class RotationSpace(Space):
    """Rotations kept as nine values (row-major): ``R (+) v = exp3(v) R``, the world-frame error
    ``log3(R* R^T)`` of the orientation tasks."""

    name = "rotation"

    def retract(self, value: np.ndarray, tangents: np.ndarray) -> np.ndarray:
        rotation = value.reshape(3, 3)
        return np.stack([(pin.exp3(v) @ rotation).ravel() for v in tangents])


class PoseSpace(Space):
    """A position and a rotation, ``[x (3), R (9, row-major)]``, with the error ``[x* - x, log3(R* R^T)]``."""

    name = "pose"

    def retract(self, value: np.ndarray, tangents: np.ndarray) -> np.ndarray:
        positions = value[:3] + tangents[:, :3]
        return np.hstack([positions, RotationSpace().retract(value[3:], tangents[:, 3:])])


class JointSpace(Space):
    """Joint angles (nv,) [rad]; a target may also be a configuration (nq,), read as its angles."""

    name = "joints"

    def prepare(self, target: np.ndarray, robot: Robot) -> np.ndarray:
        raw = np.asarray(target, dtype=float).ravel()
        if raw.size == robot.nq and raw.size != robot.nv:
            return robot.joint_angles(raw)
        if raw.size == robot.nv:
            return cast("np.ndarray", raw.copy())
        raise ShapeError(
            f"target must have nv = {robot.nv} joint angles or nq = {robot.nq} configuration entries for "
            f"{robot.name}, got {raw.size}"
        )


#: The spaces by name.
SPACES: dict[str, Space] = {s.name: s for s in (Space(), RotationSpace(), PoseSpace(), JointSpace())}


class Reference:
    """What a task follows over the horizon: its reference value ``x*`` and rates ``xd*``, ``xdd*``
    at every step, sampled once at the start of a rollout (:meth:`sample`).

    This base holds a target: ``x* = target``, ``xd* = xdd* = 0`` at every step.

    Args:
        target: The value held, any shape (flattened into the reference row).
        space: Where the value lives (:data:`SPACES`); with one, the task's value at a state is
            known (:meth:`value`), and a reference may start from it.
        duration: Time to reach the target [s] (``None``: at once; unused when held).
    """

    kind = "held"

    def __init__(self, target: ArrayLike, space: str | None = None, duration: float | None = None) -> None:
        if space is not None:
            check_choice("space", space, tuple(SPACES))
        if duration is not None and not (np.isfinite(duration) and duration >= 0.0):
            raise ConfigurationError(f"duration must be a non-negative time [s], got {duration}")
        self.target = np.asarray(target, dtype=float)
        if not np.all(np.isfinite(self.target)):
            raise ShapeError(f"target must be finite, got {self.target}")
        self.space = None if space is None else SPACES[space]
        self.duration = duration
        self.final = self.target.ravel().copy()

    def bind(self, robot: Robot) -> None:
        """Read the target for ``robot`` (a configuration as joint angles, ...)."""
        if self.space is not None:
            self.final = self.space.prepare(self.target, robot)

    @property
    def ref_size(self) -> int:
        """Entries of the reference value per step."""
        return int(self.final.size)

    def structure(self) -> tuple[object, ...]:
        """What of the reference the compiled code holds (its values are data)."""
        return (self.kind, None if self.space is None else self.space.name, self.ref_size)

    def with_target(self, target: ArrayLike) -> Reference:
        """The same reference toward another target (of the same shape)."""
        other = copy.copy(self)
        other.target = np.asarray(target, dtype=float)
        other.final = other.target.ravel().copy()
        return other

    def with_duration(self, duration: float | None) -> Reference:
        """The same reference over another duration."""
        other = copy.copy(self)
        other.duration = duration
        return other

    def value(self, task: Any, kin: Any) -> np.ndarray | None:
        """The task's value at ``kin``'s state, ``x* (+) (-e(x*))`` (``None`` without a space)."""
        if self.space is None:
            return None
        error = np.asarray(task.error_to(kin, self.final), dtype=float)
        return cast("np.ndarray", self.space.retract(self.final, -error[None, :])[0])

    def sample(self, task: Any, kin: Any, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x*, xd*, xdd*)`` over ``times``, shapes (T, ref_size), (T, dim), (T, dim), from the
        state in ``kin`` (``task`` gives its error and its dimension)."""
        zeros = np.zeros((len(times), task.dim))
        return np.tile(self.final, (len(times), 1)), zeros, zeros


class Toward(Reference):
    """From the task's value at the start along the minimum-jerk path to the target.

    The start's error ``e0 = x* (-) x0`` is the way to go; the phase ``s(t)``
    (:func:`minimum_jerk`) takes ``phi(t) = s(t) e0`` from 0 to ``e0``, so
    ``x*(t) = x* (+) (phi(t) - e0)`` (for rotations, a turn about one fixed world axis),
    ``xd* = phi'``, ``xdd* = phi''``.
    """

    kind = "toward"

    def __init__(self, target: ArrayLike, space: str = "vector", duration: float | None = None) -> None:
        super().__init__(target, space, duration)

    def sample(self, task: Any, kin: Any, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        assert self.space is not None
        start_error = np.asarray(task.error_to(kin, self.final), dtype=float)
        phi, rate, acceleration = minimum_jerk_path(np.zeros_like(start_error), start_error, times, self.duration)
        return self.space.retract(self.final, phi - start_error), rate, acceleration


class FramePath(Reference):
    """A point from a frame's position at the start along the minimum-jerk path to the target, its
    rates zero (a point a gaze follows: where a hand is going).

    Args:
        frame: The frame whose start the point leaves.
        target: Where the point ends (3,) [m].
        duration: Time to get there [s].
    """

    kind = "frame-path"

    def __init__(self, frame: str, target: ArrayLike, duration: float | None = None) -> None:
        super().__init__(target, None, duration)
        self.frame = frame
        self.frame_id = -1

    def bind(self, robot: Robot) -> None:
        super().bind(robot)
        self.frame_id = robot.frame_id(self.frame)

    def sample(self, task: Any, kin: Any, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        start = np.array(kin.frame_position(self.frame_id), dtype=float)
        zeros = np.zeros((len(times), task.dim))
        return minimum_jerk_path(start, self.final - start, times, self.duration)[0], zeros, zeros


class Motion(Reference):
    """What moves by itself: ``motion(times)`` gives a thing's centre, velocity and acceleration
    (each (T, 3), e.g. a :class:`~softprio_qp.obstacles.MovingSphere`); the reference value is the
    nine of them, its rates zero. Where the motion ends (``t = inf``) is its final value."""

    kind = "motion"

    def __init__(self, thing: Any) -> None:
        if not callable(getattr(thing, "motion", None)):
            raise ConfigurationError(
                f"a Motion reference needs something with motion(times), got a {type(thing).__name__}"
            )
        self.thing = thing
        super().__init__(self.at(np.inf))

    def at(self, t: float) -> np.ndarray:
        """The centre, velocity and acceleration at time ``t`` (9,)."""
        return np.concatenate([np.asarray(part[0], dtype=float) for part in self.thing.motion(np.array([t]))])

    def sample(self, task: Any, kin: Any, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        zeros = np.zeros((len(times), task.dim))
        return np.hstack([np.asarray(p, dtype=float) for p in self.thing.motion(times)]), zeros, zeros
