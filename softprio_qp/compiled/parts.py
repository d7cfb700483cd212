"""The compiled engine's bookkeeping: the state layout and the parameter vector.

No formula lives here: the layout names the accumulators the engine folds the parts' margins
and the fitness into; :func:`first_index` keeps the first step at which something happened.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..constraints import BIG, CONSTRAINTS
from ..plant import plant_structure


class Layout:
    """Names and slices of the flat state ``[theta, qd, accumulators]`` and parameter vector; a
    plant's torque buffer (``buffer`` entries, :func:`~softprio_qp.plant.symbolic_channel`) and a
    disturbance observer's state (``observer`` entries, :mod:`softprio_qp.compensation`) end the
    accumulators."""

    def __init__(
        self,
        nv: int,
        fitness_accumulators: Sequence[str],
        buffer: int = 0,
        n_config: int | None = None,
        observer: int = 0,
    ) -> None:
        names = [f"fitness-{a}" for a in fitness_accumulators]
        for c in CONSTRAINTS:
            names += [f"margin-{c}", f"first-{c}", f"penalty-{c}"]
        names += ["first-qp-failed", "first-diverged", "first-fell"]
        names += [f"delayed-{i}" for i in range(buffer)]
        self.buffer = slice(len(names) - buffer, len(names))  # of the accumulators
        names += [f"observer-{i}" for i in range(observer)]
        self.observer = slice(len(names) - observer, len(names))  # of the accumulators
        self.names = names
        self.nv = nv
        #: Entries of the state ``[theta, qd]``: ``2 nv``, or ``nq + nv`` on a floating base.
        self.n_state = (nv if n_config is None else n_config) + nv
        self.index = {name: self.n_state + i for i, name in enumerate(names)}
        self.n_x = self.n_state + len(names)
        self.n_fitness = len(fitness_accumulators)

    def slot(self, name: str) -> int:
        """Position of accumulator ``name`` in the list of accumulators (after the state)."""
        return self.index[name] - self.n_state

    def initial(self, fitness_initial: np.ndarray) -> np.ndarray:
        acc = np.zeros(len(self.names))
        acc[: self.n_fitness] = fitness_initial
        for c in CONSTRAINTS:
            acc[self.slot(f"margin-{c}")] = BIG
        for name in self.names:
            if name.startswith("first-"):
                acc[self.slot(name)] = -1.0
        return acc


class Packer:
    """Slices of one flat parameter symbol, with their values."""

    def __init__(self) -> None:
        self.values: list[np.ndarray] = []
        self.size = 0
        self.symbol = ca.SX.sym("p", 0)
        self._parts: list[tuple[int, int]] = []

    def add(self, value: np.ndarray | float) -> tuple[int, int]:
        value = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
        part = (self.size, self.size + value.size)
        self.size += value.size
        self.values.append(value)
        return part

    def finish(self) -> tuple[ca.SX, np.ndarray]:
        self.symbol = ca.SX.sym("p", self.size)
        return self.symbol, (np.concatenate(self.values) if self.values else np.zeros(0))


def call(fn: ca.Function, *args: Any) -> np.ndarray:
    """``fn(*args)`` as a float array."""
    return np.asarray(fn(*args), dtype=float)


def first_index(previous: ca.SX, happened: ca.SX, index: ca.SX) -> ca.SX:
    return ca.if_else(previous < 0, ca.if_else(happened, index, -1), previous)


class EpisodeInputs(NamedTuple):
    """The numbers one episode feeds the compiled library (:meth:`CasadiRollout.inputs_for`):
    the per-step data (references, priorities' step data), the parameter vector (gains,
    controller, friction, goal, obstacles) and the initial state with its accumulators."""

    data: np.ndarray
    params: np.ndarray
    x0: np.ndarray


def structure_differs(scenario: Any, variant: Any) -> str | None:
    """What makes ``variant`` need another compilation than ``scenario`` (``None``: nothing)."""
    checks = [
        ("robot", scenario.robot.name, variant.robot.name),
        ("nv", scenario.robot.nv, variant.robot.nv),
        ("tasks", [t.structure() for t in scenario.tasks], [t.structure() for t in variant.tasks]),
        ("obstacles", [o.structure() for o in scenario.obstacles], [o.structure() for o in variant.obstacles]),
        ("steps", scenario.n_steps, variant.n_steps),
        ("dt", scenario.dt, variant.dt),
        ("substeps", scenario.substeps, variant.substeps),
        ("constraints", tuple(scenario.constraints), tuple(variant.constraints)),
        ("end effector", scenario.end_effector, variant.end_effector),
        ("fitness frames", list(scenario.fitness_frames), list(variant.fitness_frames)),
        ("fitness", type(scenario.fitness).__name__, type(variant.fitness).__name__),
        ("basis", scenario.n_basis, variant.n_basis),
        ("self-collision pairs", list(scenario.self_collision), list(variant.self_collision)),
        ("plant", plant_structure(scenario.plant), plant_structure(variant.plant)),
    ]  # fmt: skip
    for what, a, b in checks:
        if a != b:
            return f"its {what} differ ({a} vs {b})"
    return None
