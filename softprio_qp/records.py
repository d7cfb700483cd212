"""The plain records every layer passes up: rollouts, evaluations, learning results.

The ground floor of the package: this module imports nothing of it. Arrays of a
:class:`Rollout` are read-only; :func:`jsonable` is the one conversion of records to JSON.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np


@dataclass(frozen=True)
class Rollout:
    """The result of one episode. Arrays are read-only.

    Attributes:
        t: Times of the recorded states, shape (k + 1,) [s].
        q: Configurations, shape (k + 1, nq).
        qd: Joint velocities, shape (k + 1, nv) [rad/s].
        u: Torques applied, shape (k, nv) [N.m].
        alpha: Priority values used, shape (k, n_profiles).
        task_errors: Norm of each task's error to its final target, shape (k + 1, n_tasks)
            [m or rad]; empty unless the rollout was run with ``detail=True``.
        end_effector: End-effector positions, shape (k + 1, 3) [m].
        fitness: Mission fitness in [-1, 0]; -1 when infeasible.
        raw_fitness: The fitness of the executed trajectory, whatever its feasibility.
        feasible: Whether every enforced constraint held and the loop did not fail.
        reason: ``None`` or the first failure: one of :data:`~softprio_qp.fitness.REASONS`.
        message: Detail on the failure.
        margins: Worst margin of each constraint over the episode (>= 0 satisfied):
            collision [m], joint-limit [rad], torque-limit [N.m], velocity-limit [rad/s].
        steps: Control steps executed (``k``), less than the horizon when stopped early.
        params: The priority parameters.
        failure_step: Step of the first failure, or ``None``.
        clearance: Smallest signed distance of the cover to the obstacles per state,
            shape (k + 1,) [m].
        violations: Per constraint, the sum over states (steps for torques) and over joints or
            cover spheres of the squared violations, ``sum_t sum_i min(margin_ti, 0)^2``: how
            deep, how long *and* how much of the arm crossed the limit (0 when it never was);
            constraint-aware optimisers use it.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    alpha: np.ndarray
    task_errors: np.ndarray
    end_effector: np.ndarray
    fitness: float
    raw_fitness: float
    feasible: bool
    reason: str | None
    message: str
    margins: dict[str, float]
    steps: int
    params: np.ndarray
    failure_step: int | None = None
    clearance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    violations: dict[str, float] = field(default_factory=dict)

    def evaluation(self) -> Evaluation:
        """What the learning loop keeps of this episode."""
        return Evaluation(
            self.fitness, self.raw_fitness, self.feasible, self.reason, self.margins, self.steps, self.violations
        )

    def save(self, path: str | Path) -> None:
        """Write the arrays and scalars to an ``.npz`` file (``.npz`` added when missing),
        atomically (:func:`write_atomically`)."""
        margins = {f"margin_{k}": np.float64(v) for k, v in self.margins.items()}
        buffer = io.BytesIO()
        np.savez_compressed(
            buffer,
            t=self.t,
            q=self.q,
            qd=self.qd,
            u=self.u,
            alpha=self.alpha,
            task_errors=self.task_errors,
            end_effector=self.end_effector,
            params=self.params,
            fitness=self.fitness,
            raw_fitness=self.raw_fitness,
            feasible=self.feasible,
            reason="" if self.reason is None else self.reason,
            steps=self.steps,
            clearance=self.clearance,
            **margins,
        )
        target = Path(path)
        write_atomically(
            target if target.suffix == ".npz" else target.with_name(target.name + ".npz"), buffer.getvalue()
        )


def read_only(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


class Evaluation(NamedTuple):
    """What the learning loop keeps of a rollout.

    Attributes:
        fitness: Fitness in [-1, 0], -1 when infeasible.
        raw_fitness: Fitness of the executed part whatever its feasibility.
        feasible: Whether the rollout met every enforced constraint.
        reason: Why not, or ``None``.
        margins: Worst margin of each constraint (>= 0 satisfied).
        steps: Control steps executed.
        violations: Per constraint, ``sum_t sum_i min(margin_ti, 0)^2`` over the episode (see
            :attr:`~softprio_qp.rollout.Rollout.violations`).
    """

    fitness: float
    raw_fitness: float
    feasible: bool
    reason: str | None
    margins: dict[str, float]
    steps: int
    violations: dict[str, float] = {}


@dataclass(frozen=True)
class GenerationReport:
    """Progress after one generation, passed to the ``callback`` of :func:`learn`.

    Attributes:
        generation: Generations done (1-based).
        generations: Generations asked for.
        best: Best fitness of this generation.
        mean: Mean fitness of this generation.
        best_so_far: Best fitness of the run so far.
        feasible_fraction: Fraction of this generation's candidates that were feasible.
        evaluations: Rollouts run so far.
        elapsed_s: Wall time so far [s].
    """

    generation: int
    generations: int
    best: float
    mean: float
    best_so_far: float
    feasible_fraction: float
    evaluations: int
    elapsed_s: float

    @property
    def rollouts_per_s(self) -> float:
        """Rollouts per second of wall time so far."""
        return self.evaluations / self.elapsed_s if self.elapsed_s > 0 else 0.0


@dataclass(frozen=True, kw_only=True)
class LearnResult:
    """What a learning run found. ``to_dict`` gives the content of ``result.json``."""

    scenario: str
    controller: str
    controller_options: dict[str, Any]
    optimizer: str
    seed: int
    init: str
    sigma0: float
    popsize: int
    generations: int
    evaluations: int
    params: np.ndarray
    fitness: float
    feasible: bool
    reason: str | None
    initial_fitness: float
    manual_fitness: float | None
    wall_time_s: float
    history: list[dict[str, float]]
    interrupted: bool
    rollout: Rollout
    margins: dict[str, float] = field(default_factory=dict)
    backend: str = "numpy"
    notice: str | None = None
    version: str = ""
    #: What evaluated the candidates: "threads" (compiled, in this process), "serial",
    #: "process pool", "dask", or an executor's type name.
    executor: str = "serial"
    #: For a run over contexts: the mode, the aggregate, the training contexts and the best
    #: candidate's fitness on each (``fitness`` is then the aggregate; ``rollout`` is the nominal
    #: context's); ``None`` otherwise.
    contexts: dict[str, Any] | None = None
    #: The folder of the run's checkpoint (absolute), ``None`` for a run without one: a resumed
    #: run may replace only a result that names its checkpoint (:func:`softprio_qp.outputs.owned_by`).
    checkpoint: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly content (non-finite numbers become ``null``): every field but the
        rollout (saved beside it) and the notice, and the version that wrote it."""
        data = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("rollout", "notice", "version")}
        data["softprio_qp_version"] = self.version
        return cast("dict[str, Any]", jsonable(data))

    def save(self, out: str | Path) -> Path:
        """Write ``result.json`` and ``rollout.npz`` into folder ``out``; returns the folder."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        self.rollout.save(out / "rollout.npz")  # the rollout first: result.json refers to it
        write_atomically(out / "result.json", json_text(self.to_dict()).encode())
        return out


def json_text(value: Any) -> str:
    """``value`` as the strict JSON every file the project writes holds (indented, a newline at the
    end): NumPy values as Python ones, a non-finite number as ``null`` (:func:`jsonable`), never
    ``NaN`` or ``Infinity``."""
    return json.dumps(jsonable(value), indent=2, allow_nan=False) + "\n"


def write_together(files: dict[Path, bytes]) -> None:
    """Write several files as one: every payload to a temporary file beside its path, fsync'ed,
    and only once all are written, each renamed in place (in the given order). A full disk or a
    signal while writing leaves every previous file as it was.

    Raises:
        OSError: When a file cannot be written (the temporary files are removed).
    """
    partials = {path: path.with_name(f".{path.name}.{os.getpid()}.partial") for path in files}
    try:
        for path, payload in files.items():
            with open(partials[path], "wb") as handle:
                handle.write(payload)
                handle.flush()
                os.fsync(handle.fileno())
        for path, partial in partials.items():
            os.replace(partial, path)
    except BaseException:
        for partial in partials.values():
            with contextlib.suppress(OSError):
                partial.unlink()
        raise


def write_atomically(path: Path, payload: bytes) -> None:
    """Write ``payload`` to ``path`` through a temporary file beside it, fsync'ed and renamed:
    a crash, a signal or a full disk leaves the previous file (or none), never a truncated one.

    Raises:
        OSError: When the file cannot be written (the temporary file is removed).
    """
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        with open(partial, "wb") as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(partial, path)
    except BaseException:
        with contextlib.suppress(OSError):
            partial.unlink()
        raise


def jsonable(value: Any) -> Any:
    """``value`` with NumPy numbers and arrays as Python ones, non-finite floats as ``None``."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    return value


@dataclass(frozen=True)
class RestartsResult:
    """Several seeded runs of one configuration and their summary."""

    runs: list[LearnResult]
    interrupted: bool = False  # Ctrl-C cut the restarts: the summary counts the complete runs

    @property
    def complete(self) -> list[LearnResult]:
        """The runs that were not cut by Ctrl-C (the only ones the summary counts)."""
        return [r for r in self.runs if not r.interrupted]

    @property
    def fitness(self) -> np.ndarray:
        """Final fitness of every complete run."""
        return np.array([r.fitness for r in self.complete])

    def summary(self) -> dict[str, float]:
        """Mean and standard deviation of the fitness (all complete runs and feasible ones), the
        feasible fraction, and how many runs were cut by Ctrl-C (listed, not counted)."""
        runs = self.complete
        fit = self.fitness
        feasible = np.array([r.feasible for r in runs], dtype=bool)
        ok = fit[feasible] if len(runs) else fit

        def mean(values: Any) -> float:
            return float(np.mean(values)) if len(values) else float("nan")

        def std(values: Any) -> float:
            return float(np.std(values)) if len(values) else float("nan")

        return {
            "restarts": len(runs),
            "interrupted_runs": len(self.runs) - len(runs),
            "fitness_mean": mean(fit),
            "fitness_std": std(fit),
            "feasible_fitness_mean": mean(ok),
            "feasible_fitness_std": std(ok),
            "feasible_fraction": mean(feasible),
            "wall_time_mean_s": mean([r.wall_time_s for r in runs]),
            "evaluations_mean": mean([r.evaluations for r in runs]),
        }
