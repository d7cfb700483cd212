"""The state of a learning run, saved after every generation and loaded to resume it.

A checkpoint is **data**, never code: ``DIR/checkpoint.json`` (the run's configuration by name
and value, its progress, the history, the best so far, and every generation's evaluations)
and ``DIR/checkpoint.npz`` (every generation's candidates), each written to a temporary file
and renamed, the arrays first. Nothing is unpickled. To resume, the configuration is rebuilt
from the registered names (the scenario is checked against the recorded summary), the
optimiser is built afresh from its seed and told the recorded generations again — asking
must give back the recorded candidates bit for bit, else the checkpoint is refused — so the
resumed run ends exactly where the uninterrupted one ends.

A checkpoint may be trusted to describe a run; loading one runs no code of its own. A
checkpoint of a run whose scenario or controller is not registered (built in Python) resumes
only with that scenario and controller passed to :func:`~softprio_qp.learn.learn` again.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .contexts import ContextLearning
from .controllers import Controller, for_scenario
from .errors import ConfigurationError, SoftPrioError
from .optimizers import GradientOptimizer, Method
from .problem import Problem
from .records import Evaluation, jsonable, write_together
from .run_config import RunConfig, check_memory, check_numbers
from .scenarios import Scenario
from .scenarios import make as make_scenario
from .userfiles import field as typed_field
from .userfiles import history_entries, read_arrays, read_json

#: File names of a checkpoint in its folder.
CHECKPOINT = "checkpoint.json"
ARRAYS = "checkpoint.npz"
FORMAT = "softprio_qp checkpoint 1"


@dataclass(kw_only=True)
class RunState:
    """The progress of a run (in memory): what a checkpoint records, and the live optimiser."""

    config: RunConfig
    optimizer: Method
    best_params: np.ndarray
    best_eval: Evaluation
    evaluations: int
    history: list[dict[str, float]]
    done: int
    initial_fitness: float
    manual_fitness: float | None
    elapsed_s: float
    asked: list[np.ndarray] = field(default_factory=list)  # per generation (pop, n_params)
    told: list[list[Evaluation]] = field(default_factory=list)
    out: str | None = None  # where the run writes its result (a resumed run writes there too)


#: How a checkpoint writes a number that is not finite: strict JSON has no NaN or Infinity, and a
#: margin of inf and one of NaN are told differently to constraint-aware optimisers, so both must
#: survive.
NOT_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def _number(value: float) -> float | str:
    value = float(value)
    if math.isfinite(value):
        return value
    return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")


def _evaluation_dict(e: Evaluation) -> dict[str, Any]:
    return {
        "fitness": _number(e.fitness),
        "raw_fitness": _number(e.raw_fitness),
        "feasible": e.feasible,
        "reason": e.reason,
        "margins": {k: _number(v) for k, v in e.margins.items()},
        "steps": e.steps,
        "violations": {k: _number(v) for k, v in e.violations.items()},
    }


def _config_dict(config: RunConfig) -> dict[str, Any]:
    init = config.init if isinstance(config.init, str) else np.asarray(config.init, dtype=float).tolist()
    return {
        "scenario": config.scenario.name,
        "horizon": config.scenario.horizon,
        "scenario_summary": jsonable(config.scenario.summary()),
        "controller": config.controller_name,
        "controller_options": jsonable(config.controller.options()),
        "optimizer": config.optimizer,
        "generations": config.generations,
        "popsize": config.popsize,
        "sigma0": config.sigma0,
        "seed": config.seed,
        "init": init,
        "optimizer_options": jsonable(config.optimizer_options),
        "backend": config.backend,
        "contexts": None if config.contexts is None else config.contexts.as_dict(),
    }


def save_checkpoint(folder: Path, state: RunState) -> None:
    """Write ``state`` to ``folder`` as data: the arrays, then the JSON that refers to them."""
    if isinstance(state.optimizer, GradientOptimizer):
        return  # a gradient run is not resumable: nothing to save
    folder.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    arrays = {f"generation{g}": np.asarray(a, dtype=float) for g, a in enumerate(state.asked)}
    arrays["best_params"] = np.asarray(state.best_params, dtype=float)
    np.savez(buffer, **arrays)  # type: ignore[arg-type]
    content = {
        "format": FORMAT,
        "arrays_sha256": hashlib.sha256(buffer.getvalue()).hexdigest(),  # the pair: this JSON and its arrays
        "config": _config_dict(state.config),
        "best_eval": _evaluation_dict(state.best_eval),
        "evaluations": state.evaluations,
        "history": state.history,
        "done": state.done,
        "initial_fitness": state.initial_fitness,
        "manual_fitness": state.manual_fitness,
        "elapsed_s": state.elapsed_s,
        "out": state.out,
        "told": [[_evaluation_dict(e) for e in generation] for generation in state.told],
    }
    # strict JSON: the evaluations' non-finite numbers as NOT_FINITE's names. Both files are
    # written before either replaces its predecessor (a full disk leaves the previous pair)
    text = json.dumps(content, indent=1, allow_nan=False).encode()
    write_together({folder / ARRAYS: buffer.getvalue(), folder / CHECKPOINT: text})


class _Reader:
    """Typed access to the parsed JSON, every error naming the file and the key."""

    def __init__(self, path: Path, data: Any) -> None:
        self.path = path
        self.data = data

    def get(self, key: str, kind: type | tuple[type, ...], within: Any = None) -> Any:
        return typed_field(self.data if within is None else within, key, kind, str(self.path))

    def number(self, value: Any, key: str) -> float:
        """A number of an evaluation: finite, or one of :data:`NOT_FINITE`'s names."""
        if isinstance(value, str) and value in NOT_FINITE:
            return NOT_FINITE[value]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigurationError(f"{self.path}: {key!r} must be a number or one of {sorted(NOT_FINITE)}")
        try:
            return float(value)
        except OverflowError:
            raise ConfigurationError(f"{self.path}: {key!r} holds too large a number") from None

    def evaluation(self, data: Any) -> Evaluation:
        def numbers(key: str) -> dict[str, float]:
            values = self.get(key, dict, data)
            if not all(isinstance(k, str) for k in values):
                raise ConfigurationError(f"{self.path}: {key!r} must map names to numbers")
            return {k: self.number(v, key) for k, v in values.items()}

        reason = data.get("reason") if isinstance(data, dict) else None
        if reason is not None and not isinstance(reason, str):
            raise ConfigurationError(f"{self.path}: 'reason' must be a string or null")
        return Evaluation(
            self.number(self.get("fitness", (int, float, str), data), "fitness"),
            self.number(self.get("raw_fitness", (int, float, str), data), "raw_fitness"),
            self.get("feasible", bool, data),
            reason,
            numbers("margins"),
            self.get("steps", int, data),
            numbers("violations"),
        )


def _rebuild_config(reader: _Reader, scenario: Scenario | None, controller: Controller | None) -> RunConfig:
    raw = reader.get("config", dict)
    name = reader.get("scenario", str, raw)
    if scenario is None:
        try:
            scenario = make_scenario(name)
        except SoftPrioError as exc:
            raise ConfigurationError(f"{exc}; a run of a scenario built in Python resumes with scenario=") from None
        horizon = reader.get("horizon", float, raw)
        if not math.isclose(horizon, scenario.horizon):
            scenario = scenario.with_horizon(horizon)
    if jsonable(scenario.summary()) != reader.get("scenario_summary", dict, raw):
        raise ConfigurationError(f"{reader.path}: the scenario {name!r} is not the one this run learned on")
    controller_name = reader.get("controller", str, raw)
    if controller is None:
        controller = for_scenario(scenario, controller_name, reader.get("controller_options", dict, raw))
    init = raw.get("init")
    if not isinstance(init, str):
        if not isinstance(init, list) or not all(isinstance(v, (int, float)) for v in init):
            raise ConfigurationError(f"{reader.path}: 'init' must be a name or a list of numbers")
        init = np.asarray(init, dtype=float)
    popsize = raw.get("popsize")
    if popsize is not None and (not isinstance(popsize, int) or isinstance(popsize, bool)):
        raise ConfigurationError(f"{reader.path}: 'popsize' must be an integer or null")
    optimizer, generations = reader.get("optimizer", str, raw), reader.get("generations", int, raw)
    sigma0, seed = reader.get("sigma0", float, raw), reader.get("seed", int, raw)
    options = reader.get("optimizer_options", dict, raw)
    problem = Problem.of(scenario, controller)
    n_params = problem.n_params
    try:  # the same checks as a run started from the command line: a checkpoint is data
        check_numbers(generations, popsize, sigma0, seed, optimizer, options)
        check_memory(popsize, n_params)
    except ConfigurationError as exc:
        raise ConfigurationError(f"{reader.path}: {exc}") from None
    return RunConfig(
        problem=problem, optimizer=optimizer, generations=generations, popsize=popsize, sigma0=sigma0, seed=seed,
        init=init, optimizer_options=options, backend=reader.get("backend", str, raw), contexts=_contexts(reader, raw),
    )  # fmt: skip


def _contexts(reader: _Reader, raw: dict[str, Any]) -> ContextLearning | None:
    """The run's context learning, checked (``None`` for a run without contexts)."""
    data = raw.get("contexts")
    if data is None:
        return None
    if not isinstance(data, dict):
        raise ConfigurationError(f"{reader.path}: 'contexts' must be an object or null")
    try:
        return ContextLearning(
            reader.get("k", int, data), reader.get("mode", str, data), reader.get("aggregate", str, data),
            reader.get("level", float, data), _space(reader, data),
        )  # fmt: skip
    except ConfigurationError as exc:
        raise ConfigurationError(f"{reader.path}: {exc}") from None


def _space(reader: _Reader, data: dict[str, Any]) -> str:
    """The context space of a run's record (``"mission"`` for a record written before spaces)."""
    return reader.get("context_space", str, data) if "context_space" in data else "mission"


def _replayed_optimizer(config: Any, asked: list[np.ndarray], told: list[list[Any]], folder: Path) -> Any:
    """The run's optimiser, built anew and told every recorded generation again; each
    generation it asks for must be the one recorded."""
    optimizer = config.build_optimizer()
    for g, (candidates, evaluations) in enumerate(zip(asked, told)):
        again = np.asarray(optimizer.ask(), dtype=float)
        if again.shape != candidates.shape or not np.array_equal(again, candidates):
            raise ConfigurationError(f"{folder}: generation {g + 1} does not replay (another version or seed?)")
        optimizer.tell(list(again), evaluations)
    return optimizer


def load_checkpoint(
    folder: str | Path, scenario: Scenario | None = None, controller: Controller | None = None
) -> RunState:
    """The run saved in ``folder`` by ``checkpoint=folder``, its optimiser rebuilt by replay.

    Args:
        folder: The checkpoint folder.
        scenario: The scenario, for a run of one that is not registered (else by name).
        controller: The controller, for one that is not registered (else by name and options).

    Raises:
        ConfigurationError: If there is no checkpoint there, a file is malformed (naming what),
            or the recorded generations do not replay.
    """
    folder = Path(folder)
    path = folder / CHECKPOINT
    if not path.is_file():
        raise ConfigurationError(f"no checkpoint to resume in {folder} (expected {path})")
    data = read_json(path, "softprio_qp checkpoint")
    arrays = read_arrays(folder / ARRAYS, "softprio_qp checkpoint's arrays")
    reader = _Reader(path, data)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ConfigurationError(f"{path} is not a checkpoint of this softprio_qp version (format {FORMAT!r})")
    if data.get("arrays_sha256") != hashlib.sha256((folder / ARRAYS).read_bytes()).hexdigest():
        raise ConfigurationError(f"{folder}: {ARRAYS} is not the one {CHECKPOINT} was written with (a save cut short)")
    config = _rebuild_config(reader, scenario, controller)
    generations = reader.get("told", list)
    if not all(isinstance(generation, list) for generation in generations):
        raise ConfigurationError(f"{path}: 'told' must be a list of generations, each a list of evaluations")
    told = [[reader.evaluation(e) for e in generation] for generation in generations]
    names = [f"generation{g}" for g in range(len(told))]
    done = reader.get("done", int)
    if any(n not in arrays for n in names) or done != len(told) or "best_params" not in arrays:
        raise ConfigurationError(f"{folder}: the checkpoint's arrays and its record do not match")
    asked = [arrays[n] for n in names]
    optimizer = _replayed_optimizer(config, asked, told, folder)
    manual = data.get("manual_fitness")
    if manual is not None and (
        isinstance(manual, bool) or not isinstance(manual, (int, float)) or not -1e300 < manual < 1e300
    ):
        raise ConfigurationError(f"{path}: 'manual_fitness' must be a number or null")
    out = data.get("out")
    if out is not None and not isinstance(out, str):
        raise ConfigurationError(f"{path}: 'out' must be a folder name or null")
    return RunState(
        config=config,
        optimizer=optimizer,
        best_params=arrays["best_params"],
        best_eval=reader.evaluation(reader.get("best_eval", dict)),
        evaluations=reader.get("evaluations", int),
        history=history_entries(reader.get("history", list), str(path)),
        done=done,
        initial_fitness=reader.get("initial_fitness", float),
        manual_fitness=None if manual is None else float(manual),
        elapsed_s=reader.get("elapsed_s", float),
        asked=[np.asarray(a, dtype=float) for a in asked],
        told=told,
        out=out,
    )
