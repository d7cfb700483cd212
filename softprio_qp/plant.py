"""The plant: the robot and its loop as they really are, where they differ from the controller's model.

A controller computes its torques on the *nominal* model (the URDF's inertias, the declared
armature, no delay). A :class:`Plant` says how the simulated robot differs from it:

- each moving body's mass and rotational inertia scaled by one factor per joint (the spatial
  inertia ``s_j I_j``: the centre of mass stays where it is);
- armature (drive rotor inertia) and viscous joint friction added to the nominal ones;
- a control delay of whole steps: the torque applied at step ``k`` is the one commanded at step
  ``k - delay`` (before the first command, the drives hold the nominal gravity-and-Coriolis
  torque of the initial state, ``f(q0, qd0)``);
- torque noise: a zero-mean Gaussian of standard deviation ``torque_noise`` [N.m] per joint,
  drawn from ``noise_seed``, added to the applied torque.

Every simulator takes one (``Simulator(..., plant=...)``); a scenario holds one
(``Scenario.plant``), so a context may set it. The compiled engine reads every number of a plant
as an input of the generated step: one library serves any plant of the same ``max_delay`` (the
size of its torque buffer, structure). The numeric torque channel (:class:`TorqueChannel`) and
its symbolic form (:func:`symbolic_channel`) sit side by side here.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, cast

import casadi as ca
import numpy as np
import pinocchio as pin

from .errors import ConfigurationError

#: The longest control delay a plant may declare [steps].
MAX_DELAY = 50


def _per_joint(value: Any, n: int, what: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"plant: {what} must be a number or one per joint ({n}), got {value!r}") from None
    if array.ndim > 1 or array.size not in (1, n):
        raise ConfigurationError(f"plant: {what} needs one value or {n} (one per joint), got shape {array.shape}")
    array = np.broadcast_to(array.reshape(-1), (n,)).copy()
    if not np.all(np.isfinite(array)):
        raise ConfigurationError(f"plant: {what} must be finite, got {array}")
    return cast("np.ndarray", array)


@dataclass(frozen=True, kw_only=True, eq=False)
class Plant:
    """How the simulated robot differs from the controller's model (see the module).

    Attributes:
        mass_scale: Per moving joint, the factor on its body's mass and inertia (> 0), (n,).
        armature: Per joint, armature added to the model's [kg m^2] (the sum must stay >= 0).
        friction: Per joint, viscous friction added to the scenario's [N.m.s/rad] (the simulator
            refuses a negative sum).
        delay: Control delay [steps], ``0 <= delay <= max_delay``.
        max_delay: The torque buffer's length [steps]: structure of a compiled library.
        torque_noise: Per joint, the standard deviation of the torque noise [N.m] (>= 0).
        noise_seed: Seed of the noise (the same seed, the same noise).
    """

    mass_scale: np.ndarray
    armature: np.ndarray
    friction: np.ndarray
    delay: int = 0
    max_delay: int = 0
    torque_noise: np.ndarray
    noise_seed: int = 0
    _nominal: bool = field(init=False, repr=False, default=False)

    @classmethod
    def of(
        cls,
        robot: Any,
        *,
        mass_scale: Any = 1.0,
        armature: Any = 0.0,
        friction: Any = 0.0,
        delay: int = 0,
        max_delay: int | None = None,
        torque_noise: Any = 0.0,
        noise_seed: int = 0,
    ) -> Plant:
        """A plant of ``robot`` (scalars broadcast over the joints), checked.

        Raises:
            ConfigurationError: On a non-positive mass scale, a negative total armature, a negative
                noise, a delay outside ``0 .. max_delay`` or ``max_delay`` over :data:`MAX_DELAY`.
        """
        n_bodies, nv = robot.model.njoints - 1, robot.nv
        plant = cls(
            mass_scale=_per_joint(mass_scale, n_bodies, "mass_scale"),
            armature=_per_joint(armature, nv, "armature"),
            friction=_per_joint(friction, nv, "friction"),
            delay=_whole(delay, "delay"),
            max_delay=_whole(delay if max_delay is None else max_delay, "max_delay"),
            torque_noise=_per_joint(torque_noise, nv, "torque_noise"),
            noise_seed=_whole(noise_seed, "noise_seed"),
        )
        plant.check(robot)
        return plant

    def __post_init__(self) -> None:
        nominal = np.all(self.mass_scale == 1.0) and not np.any(self.armature)  # friction: the simulator's
        object.__setattr__(self, "_nominal", bool(nominal))

    def check(self, robot: Any) -> None:
        """Refuse numbers ``robot`` cannot take (naming the joint), or a plant of another robot."""
        names = list(robot.joint_names)
        sizes = {"mass_scale": robot.model.njoints - 1, "armature": robot.nv, "friction": robot.nv}
        sizes["torque_noise"] = robot.nv
        for what, size in sizes.items():
            if np.size(getattr(self, what)) != size:
                raise ConfigurationError(
                    f"plant: {what} has {np.size(getattr(self, what))} entries, {robot.name} needs {size}"
                )
        if np.any(self.mass_scale <= 0.0):
            j = int(np.argmax(self.mass_scale <= 0.0))
            raise ConfigurationError(f"plant: mass_scale of {names[j]} must be > 0, got {self.mass_scale[j]:g}")
        total = np.asarray(robot.model.armature, dtype=float) + self.armature
        if np.any(total < 0.0):
            j = int(np.argmax(total < 0.0))
            raise ConfigurationError(f"plant: the armature of {names[j]} would be negative ({total[j]:g} kg m^2)")
        if np.any(self.torque_noise < 0.0):
            raise ConfigurationError(f"plant: torque_noise must be >= 0 [N.m], got {self.torque_noise}")
        if not 0 <= self.delay <= self.max_delay <= MAX_DELAY:
            raise ConfigurationError(
                f"plant: need 0 <= delay <= max_delay <= {MAX_DELAY} [steps], got delay={self.delay}, "
                f"max_delay={self.max_delay}"
            )

    @property
    def rigid_nominal(self) -> bool:
        """Whether the bodies and drives are the model's (the friction and the loop may differ)."""
        return self._nominal

    def structure(self) -> tuple[str, int]:
        """What a compiled library fixes: the torque buffer's length."""
        return ("plant", int(self.max_delay))

    def model(self, model: pin.Model) -> pin.Model:
        """A copy of the Pinocchio ``model`` with this plant's inertias and armature."""
        plant = model.copy()
        for j in range(1, model.njoints):
            inertia, s = model.inertias[j], float(self.mass_scale[j - 1])
            plant.inertias[j] = pin.Inertia(inertia.mass * s, inertia.lever.copy(), inertia.inertia * s)
        plant.armature[:] = np.asarray(model.armature, dtype=float) + self.armature
        return plant

    def noise(self, n_steps: int) -> np.ndarray:
        """The torque noise of the first ``n_steps`` steps of an episode (n_steps, nv) [N.m]: the
        stream :class:`TorqueChannel` draws step by step."""
        stream = self.noise_stream()
        return np.array([next(stream) for _ in range(int(n_steps))]).reshape(int(n_steps), self.torque_noise.size)

    def noise_stream(self) -> Iterator[np.ndarray]:
        """The torque noise step after step (nv,) [N.m], from ``noise_seed``; zeros without noise."""
        zero = np.zeros(self.torque_noise.size)
        if not np.any(self.torque_noise):
            while True:
                yield zero
        rng = np.random.default_rng(np.random.SeedSequence([int(self.noise_seed), 0x6E6F6973]))
        while True:
            yield rng.standard_normal(self.torque_noise.size) * self.torque_noise

    def parameters(self) -> np.ndarray:
        """What the compiled step reads of the bodies: the mass scales and added armature."""
        return np.concatenate([self.mass_scale, self.armature])

    def as_dict(self) -> dict[str, Any]:
        """A JSON-friendly description."""
        return {
            "mass_scale": self.mass_scale.tolist(),
            "armature": self.armature.tolist(),
            "friction": self.friction.tolist(),
            "delay": int(self.delay),
            "max_delay": int(self.max_delay),
            "torque_noise": self.torque_noise.tolist(),
            "noise_seed": int(self.noise_seed),
        }


def _whole(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ConfigurationError(f"plant: {what} must be a whole number >= 0, got {value!r}")
    return int(value)


def hold_torque(robot: Any, q0: np.ndarray, qd0: np.ndarray) -> np.ndarray:
    """What the drives apply before the first command arrives: the model's ``f(q0, qd0)`` [N.m]."""
    model = robot.model
    bias = pin.nonLinearEffects(model, model.createData(), np.asarray(q0), np.asarray(qd0))
    return np.array(bias, dtype=float)


def plant_structure(plant: Plant | None) -> tuple[str, int] | None:
    """``plant.structure()``, or ``None`` for the nominal robot (no plant)."""
    return None if plant is None else plant.structure()


class TorqueChannel:
    """The applied torques of a plant's loop: the commanded ones delayed, with noise.

    :attr:`applied` logs what it applied since the last :meth:`reset`.
    """

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self._buffer: deque[np.ndarray] = deque()
        self._noise = plant.noise_stream()
        self.applied: list[np.ndarray] = []

    def reset(self, hold: np.ndarray) -> None:
        """Start an episode: the drives hold ``hold`` (nv,) until the first command arrives."""
        hold = np.asarray(hold, dtype=float).copy()
        self._buffer = deque([hold] * self.plant.delay)
        self._noise = self.plant.noise_stream()
        self.applied = []

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """The torque applied at this step for the command ``u``."""
        u = np.asarray(u, dtype=float)
        if self.plant.delay:
            self._buffer.append(u.copy())
            u = self._buffer.popleft()
        u = u + next(self._noise)
        self.applied.append(u)
        return cast("np.ndarray", u)


def symbolic_channel(u: ca.SX, buffer: ca.SX, delay: ca.SX, noise: ca.SX) -> tuple[ca.SX, ca.SX]:
    """The symbolic :class:`TorqueChannel`: ``(applied, buffer+)`` for the command ``u`` (nv,),
    the buffer ``[u_{k-1}, ..., u_{k-K}]`` (K nv,), the delay (a whole number as a float) and
    the step's noise (nv,). The delayed torque is *selected* (no arithmetic on it), so a delay
    reproduces the commanded torques exactly."""
    nv = u.shape[0]
    k_max = buffer.shape[0] // nv
    applied = u
    for j in range(k_max, 0, -1):  # the buffer entry j steps back
        applied = ca.if_else(delay == j, buffer[(j - 1) * nv : j * nv], applied)
    shifted = ca.vertcat(u, buffer[: (k_max - 1) * nv]) if k_max else buffer
    return applied + noise, shifted
