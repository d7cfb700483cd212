"""Dynamics randomisation: context spaces whose variants change the robot, not the mission.

:func:`dynamics_space` builds a :class:`~softprio_qp.contexts.ContextSpace` whose context ``c``
sets the scenario's :class:`~softprio_qp.plant.Plant`: one mass-and-inertia factor per moving
body, a factor on the drives' armature and one on the joint friction, a control delay and a
torque noise with its seed. A scenario declares one as ``Scenario(dynamics=...)``; a run learns
over it like over mission contexts (``ContextLearning(k, space="dynamics")``, or ``"both"``
with the mission's), its held-out set being the robots it has never seen.

Features (each only when its spread is not zero):

``mass <joint> [x]``
    The factor ``s_j`` on the mass and inertia of the body moving with ``<joint>``, in
    ``[1 - mass, 1 + mass]``.
``armature [x]``, ``friction [x]``
    Factors on the model's armature and on the scenario's joint friction (one for all joints).
``delay [steps]``
    In ``[0, max_delay + 1)``; the plant's delay is its whole part.
``torque noise [N.m]`` and ``noise seed``
    The noise's standard deviation in ``[0, noise]`` and its seed (the whole part).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from .contexts import ContextSpace
from .errors import ConfigurationError, check_number
from .plant import MAX_DELAY, Plant

#: Seeds of the noise are drawn in [0, NOISE_SEEDS).
NOISE_SEEDS = 2**31


@dataclass(frozen=True)
class SetPlant:
    """``apply`` of a dynamics space: the scenario with the plant context ``c`` stands for.

    Attributes:
        joints: The robot's moving joints, one mass factor each (in the context's first entries).
        armature, friction: Whether the context holds an armature factor, a friction factor.
        max_delay: The plants' buffer; with ``max_delay > 0`` the context holds a delay.
        noise: Whether the context holds a torque noise and its seed.
    """

    joints: tuple[str, ...]
    armature: bool
    friction: bool
    max_delay: int
    noise: bool

    def plant(self, scenario: Any, c: np.ndarray) -> Plant:
        """The plant of context ``c`` for ``scenario``'s robot."""
        robot = scenario.robot
        values = iter(np.asarray(c, dtype=float).tolist())
        mass = [next(values) for _ in self.joints] if self.joints else 1.0
        armature = next(values) if self.armature else 1.0
        friction = next(values) if self.friction else 1.0
        delay = min(int(next(values)), self.max_delay) if self.max_delay else 0
        noise, seed = (next(values), int(next(values))) if self.noise else (0.0, 0)
        damping = np.broadcast_to(np.asarray(scenario.joint_damping, dtype=float), (robot.nv,))
        return Plant.of(
            robot,
            mass_scale=mass,
            armature=(armature - 1.0) * np.asarray(robot.model.armature, dtype=float),
            friction=(friction - 1.0) * damping,
            delay=delay,
            max_delay=self.max_delay,
            torque_noise=noise,
            noise_seed=seed,
        )

    def __call__(self, scenario: Any, c: np.ndarray) -> Any:
        return dataclasses.replace(scenario, plant=self.plant(scenario, c))


def dynamics_space(
    robot: Any,
    *,
    mass: float = 0.2,
    armature: float = 0.3,
    friction: float = 0.3,
    max_delay: int = 2,
    noise: float = 0.0,
    n_held_out: int = 50,
    held_out_seed: int = 2018,
) -> ContextSpace:
    """The plants of ``robot`` within the given spreads (see the module).

    Args:
        robot: The robot (its moving joints name the mass features).
        mass: Relative spread of each body's mass and inertia (0 <= mass < 1).
        armature, friction: Relative spreads of the armature and of the friction (0 <= x < 1).
        max_delay: The longest delay [steps] (0: none).
        noise: The largest torque noise's standard deviation [N.m] (0: none).
        n_held_out, held_out_seed: The held-out robots.

    Raises:
        ConfigurationError: On a spread outside ``[0, 1)``, a negative noise or a delay outside
            ``0 .. MAX_DELAY``, or a space with no feature.
    """
    for what, spread in (("mass", mass), ("armature", armature), ("friction", friction)):
        check_number(f"dynamics_space: the {what} spread", spread, 0.0, 0.999)
    check_number("dynamics_space: noise (a standard deviation [N.m])", noise, 0.0, 1e6)
    if isinstance(max_delay, bool) or not isinstance(max_delay, int) or not 0 <= max_delay <= MAX_DELAY:
        raise ConfigurationError(
            f"dynamics_space: max_delay must be a whole number in 0 .. {MAX_DELAY}, got {max_delay}"
        )
    joints = tuple(robot.model.names[j] for j in range(1, robot.model.njoints)) if mass > 0 else ()
    # (name, low, high, nominal) of each feature, in the order SetPlant reads them
    features = [(f"mass {j} [x]", 1.0 - mass, 1.0 + mass, 1.0) for j in joints]
    spreads = (("armature", armature), ("friction", friction))
    features += [(f"{what} [x]", 1.0 - x, 1.0 + x, 1.0) for what, x in spreads if x]
    if max_delay:
        features.append(("delay [steps]", 0.0, max_delay + 1.0 - 1e-9, 0.0))
    if noise > 0:
        features += [("torque noise [N.m]", 0.0, noise, 0.0), ("noise seed", 0.0, NOISE_SEEDS - 1.0, 0.0)]
    if not features:
        raise ConfigurationError("dynamics_space: every spread is zero, so the space has no feature")
    names, low, high, nominal = (list(column) for column in zip(*features))
    apply = SetPlant(joints, armature > 0, friction > 0, max_delay, noise > 0)
    return ContextSpace(
        tuple(names), np.array(low), np.array(high), apply, nominal=np.array(nominal),
        held_out_seed=held_out_seed, n_held_out=n_held_out,
    )  # fmt: skip
