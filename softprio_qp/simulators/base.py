"""What every simulator is: a robot stepped at a control period, joint friction, divergence."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, cast

import numpy as np

from ..errors import ConfigurationError, SimulationDiverged, check_number
from ..plant import Plant, TorqueChannel, hold_torque
from ..robots import Robot

#: The most integration steps per control period a simulator takes (1e4 at 10 ms is a 1 us step).
MAX_SUBSTEPS = 10_000


def check_substeps(substeps: object) -> int:
    """``substeps`` as a whole number of steps per control period in ``1 .. MAX_SUBSTEPS``.

    Raises:
        ConfigurationError: Naming the value and the range.
    """
    return int(check_number("substeps", substeps, 1, MAX_SUBSTEPS, whole=True))


def check_settings(robot: Robot, dt: float, substeps: int, damping: object) -> np.ndarray:
    """Validate a simulator's period, substeps and friction; the friction as an (nv,) array.

    Raises:
        ConfigurationError: On a non-positive period, fewer than one substep, or a negative or
            non-finite friction.
    """
    if not (dt > 0.0 and np.isfinite(dt)):
        raise ConfigurationError(f"dt must be a positive time [s], got {dt}")
    check_substeps(substeps)
    damping_array = np.broadcast_to(np.asarray(damping, dtype=float), (robot.nv,)).copy()
    if not np.all(np.isfinite(damping_array)) or np.any(damping_array < 0.0):
        raise ConfigurationError(f"damping must be finite and non-negative, got {damping}")
    return cast("np.ndarray", damping_array)


def check_speed(qd: np.ndarray, max_speed: float, step: int) -> None:
    """Raise :class:`SimulationDiverged` on a non-finite state or a joint speed over ``max_speed``."""
    speed = float(np.abs(qd).max()) if len(qd) else 0.0
    if not speed <= max_speed:  # also catches NaN; q is finite when qd is
        if not np.isfinite(speed):
            raise SimulationDiverged("state became non-finite", step)
        raise SimulationDiverged(f"joint speed {speed:.3g} rad/s exceeds {max_speed:g} rad/s", step)


class Simulator(ABC):
    """The interface the rollout engine steps: ``reset`` then ``step`` per control period.

    Args:
        robot: The robot.
        dt: Control period [s].
        substeps: Integration steps per control period (torques held).
        damping: Joint viscous friction ``D``, scalar or (nv,) [N.m.s/rad]; the controller does
            not know it.
        max_speed: A joint speed above this counts as divergence [rad/s].
        plant: How the simulated robot differs from ``robot``'s model (:mod:`softprio_qp.plant`):
            its bodies and drives (:attr:`plant_model`), its friction (added to ``damping``) and
            its loop (the torques a step applies go through :attr:`channel`); ``None``: the model.

    Raises:
        ConfigurationError: On a bad period, substep count or friction (:func:`check_settings`),
            or a plant ``robot`` cannot take.
    """

    def __init__(
        self,
        robot: Robot,
        dt: float,
        substeps: int = 1,
        damping: float | Sequence[float] | np.ndarray = 0.0,
        max_speed: float = 50.0,
        plant: Plant | None = None,
    ) -> None:
        if plant is not None:
            plant.check(robot)
            damping = np.broadcast_to(np.asarray(damping, dtype=float), (robot.nv,)) + plant.friction
        self.damping = check_settings(robot, dt, substeps, damping)
        self.robot = robot
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.max_speed = float(max_speed)
        self.plant = plant
        #: The simulated bodies and drives: the robot's model, or the plant's copy of it.
        self.plant_model = robot.model if plant is None or plant.rigid_nominal else plant.model(robot.model)
        #: The plant's torque channel (delay, noise), or ``None``.
        self.channel = None if plant is None else TorqueChannel(plant)

    def start_channel(self, q0: np.ndarray, qd0: np.ndarray) -> None:
        """Reset the torque channel, its drives holding :func:`~softprio_qp.plant.hold_torque`
        (call in ``reset``)."""
        if self.channel is not None:
            self.channel.reset(hold_torque(self.robot, q0, qd0))

    def applied(self, u: np.ndarray) -> np.ndarray:
        """The torque a step applies for the command ``u`` (call first in ``step``)."""
        return u if self.channel is None else self.channel(u)

    @abstractmethod
    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Set the state; returns ``(q, qd)``."""

    @abstractmethod
    def step(self, u: np.ndarray, kin: Any = None, step: int = -1) -> tuple[np.ndarray, np.ndarray]:
        """Advance one control period under torques ``u`` (nv,) [N.m]; the new ``(q, qd)``.

        Raises:
            SimulationDiverged: On a non-finite state or a joint speed above ``max_speed``.
        """
