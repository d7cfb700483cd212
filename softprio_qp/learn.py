"""The learning loop: optimiser ask/tell over rollouts, with progress, Ctrl-C safety and files.

``learn`` maximises the fitness of a scenario over the priority parameters. Optimisers
minimise, so they are told ``-fitness``. The best candidate ever evaluated (the initial mean
included) is the result; it is replayed once in detail with the numpy backend (whatever
backend evaluated the candidates) and written to ``rollout.npz``.

With ``checkpoint=DIR`` the whole state of the run (optimiser with its random state, best so
far, history) is pickled to ``DIR/checkpoint.pkl`` after every generation; ``resume=DIR``
continues it, and ends exactly where the uninterrupted run ends. :func:`learn_restarts` runs
several seeds and summarises them.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .controllers import Controller
from .controllers import make as make_controller
from .errors import ConfigurationError
from .evaluation import CandidateEvaluator, Evaluation, dask_executor
from .optimizers import default_popsize
from .optimizers import resolve as resolve_optimizer
from .rollout import Rollout
from .scenarios import Scenario
from .scenarios import make as make_scenario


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


@dataclass(frozen=True)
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

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly content (non-finite numbers become ``null``)."""
        return _jsonable(
            {
                "scenario": self.scenario,
                "controller": self.controller,
                "controller_options": self.controller_options,
                "optimizer": self.optimizer,
                "seed": self.seed,
                "init": self.init,
                "sigma0": self.sigma0,
                "popsize": self.popsize,
                "generations": self.generations,
                "evaluations": self.evaluations,
                "fitness": self.fitness,
                "feasible": self.feasible,
                "reason": self.reason,
                "initial_fitness": self.initial_fitness,
                "manual_fitness": self.manual_fitness,
                "wall_time_s": self.wall_time_s,
                "interrupted": self.interrupted,
                "margins": self.margins,
                "backend": self.backend,
                "params": self.params.tolist(),
                "history": self.history,
                "softprio_qp_version": __version__,
            }
        )

    def save(self, out: str | Path) -> Path:
        """Write ``result.json`` and ``rollout.npz`` into folder ``out``; returns the folder."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "result.json").write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        self.rollout.save(str(out / "rollout.npz"))
        return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    return value


def initial_mean(
    scenario: Scenario, n_params: int, init: str | np.ndarray, seed: int, controller: str = "uf"
) -> np.ndarray:
    """The optimiser's starting point: the manual profile, a seeded random vector, or given.

    ``"random"`` draws each parameter from ``N(0, 2^2)`` with ``numpy.random.default_rng(seed)``.
    """
    if isinstance(init, str):
        if init == "manual":
            manual = scenario.manual_for(controller, n_params)
            if manual is None:
                raise ConfigurationError(
                    f"scenario {scenario.name!r} has no manual profile for controller {controller!r}; use init='random'"
                )
            return manual.copy()
        if init == "random":
            return np.random.default_rng(seed).normal(0.0, 2.0, n_params)
        raise ConfigurationError(f"init must be 'manual', 'random' or a vector, got {init!r}")
    x0 = np.asarray(init, dtype=float)
    if x0.shape != (n_params,):
        raise ConfigurationError(f"init vector must have {n_params} entries, got shape {x0.shape}")
    return x0


CHECKPOINT = "checkpoint.pkl"


def _accepts(fn: Callable[..., Any], name: str) -> bool:
    """Whether ``fn`` takes a keyword ``name`` (or ``**kwargs``)."""
    import inspect

    try:
        parameters = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return name in parameters or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values())


@dataclass
class _State:
    """Everything a checkpoint holds: the configuration and the progress of a run."""

    config: dict[str, Any]
    optimizer: Any
    best_params: np.ndarray
    best_eval: Evaluation
    evaluations: int
    history: list[dict[str, float]]
    done: int
    initial_fitness: float
    manual_fitness: float | None
    elapsed_s: float


def _save_checkpoint(folder: Path, state: _State) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    partial = folder / f".{CHECKPOINT}.{os.getpid()}"
    partial.write_bytes(pickle.dumps(state))
    os.replace(partial, folder / CHECKPOINT)  # atomic: a crash never leaves half a checkpoint


def load_checkpoint(folder: str | Path) -> _State:
    """The state saved in ``folder`` by a run with ``checkpoint=folder``.

    Raises:
        ConfigurationError: If there is no checkpoint there.
    """
    path = Path(folder) / CHECKPOINT
    if not path.is_file():
        raise ConfigurationError(f"no checkpoint to resume in {folder} (expected {path})")
    state = pickle.loads(path.read_bytes())
    if not isinstance(state, _State):
        raise ConfigurationError(f"{path} is not a softprio_qp checkpoint")
    return state


def _executor_for(executor: Any, workers: int, scheduler: str | None) -> tuple[Any, Any]:
    """``(concurrent.futures executor or None, thing to close or None)``."""
    if executor is None or executor in ("serial", "process"):
        if executor == "serial" and workers > 1:
            raise ConfigurationError("executor 'serial' takes workers=1")
        return None, None
    if executor == "dask":
        return dask_executor(scheduler, workers=max(workers, 1))
    if isinstance(executor, str):
        raise ConfigurationError(f"unknown executor {executor!r}; choose serial, process or dask (or pass an Executor)")
    return executor, None


def learn(
    scenario: Scenario | str | None = None,
    controller: Controller | str = "uf",
    optimizer: str = "cmaes",
    generations: int = 40,
    popsize: int | None = None,
    sigma0: float = 0.5,
    seed: int = 0,
    init: str | np.ndarray = "manual",
    callback: Callable[[GenerationReport], bool | None] | None = None,
    *,
    workers: int = 1,
    out: str | Path | None = None,
    controller_options: dict[str, Any] | None = None,
    optimizer_options: dict[str, Any] | None = None,
    backend: str = "auto",
    executor: Any = None,
    scheduler: str | None = None,
    checkpoint: str | Path | None = None,
    resume: str | Path | None = None,
) -> LearnResult:
    """Learn the priority parameters of ``scenario`` for ``controller``.

    Args:
        scenario: A :class:`Scenario` or a registered name (omit with ``resume``).
        controller: A controller instance or a registered name (built with the scenario's
            tuned options updated by ``controller_options``).
        optimizer: An optimiser name: registered (``cmaes``, ``cmaes-constrained``,
            ``casadi-gradient``, ...) or ``nevergrad:<Name>``.
        generations: Generations to run (iterations for ``casadi-gradient``).
        popsize: Candidates per generation (the optimiser's default when omitted).
        sigma0: Initial exploration (CMA-ES step size).
        seed: Fixes the run: the random initial mean and the optimiser's sampling.
        init: ``"manual"`` (start from the scenario's hand-tuned profile), ``"random"``, or a
            parameter vector.
        callback: Called after every generation; returning ``False`` stops the run.
        workers: Processes (numpy backend) or threads (casadi backend) evaluating candidates.
        out: Folder to write ``result.json`` and ``rollout.npz`` into.
        controller_options: Options overriding the scenario's tuned ones (by-name only).
        optimizer_options: Extra options for the optimiser.
        backend: ``"auto"`` (compiled casadi rollouts when possible), ``"casadi"`` or ``"numpy"``.
        executor: ``None``/``"serial"``/``"process"`` (by ``workers``), ``"dask"``, or any
            ``concurrent.futures.Executor`` (numpy backend).
        scheduler: Dask scheduler address for ``executor="dask"`` (a ``LocalCluster`` of
            ``workers`` processes when omitted).
        checkpoint: Folder to save the run's state to after every generation.
        resume: Folder of a checkpoint to continue (the configuration, and unless given the
            backend, come from it).

    Returns:
        The best parameters found and the run's record. Ctrl-C ends the run early with what
        was found so far (``interrupted`` is then true).
    """
    if resume is not None:
        state: _State | None = load_checkpoint(resume)
        assert state is not None
        config = state.config
        checkpoint = resume if checkpoint is None else checkpoint
        if backend == "auto":  # the backend evaluated the first part; keep it for the rest
            backend = config.get("backend", "auto")
    else:
        state = None
        if scenario is None:
            raise ConfigurationError("learn() needs a scenario (or resume=DIR)")
        if isinstance(scenario, str):
            scenario = make_scenario(scenario)
        if generations < 0:
            raise ConfigurationError(f"generations must be >= 0, got {generations}")
        if isinstance(controller, str):
            options = scenario.controller_options_for(controller)
            options.update(controller_options or {})
            controller_name = controller
            controller = make_controller(controller, **options)
        else:
            controller_name = controller.name
        resolve_optimizer(optimizer)  # fail early, listing the valid names
        config = {
            "scenario": scenario,
            "controller": controller,
            "controller_name": controller_name,
            "optimizer": optimizer,
            "generations": int(generations),
            "popsize": popsize,
            "sigma0": float(sigma0),
            "seed": int(seed),
            "init": init,
            "optimizer_options": dict(optimizer_options or {}),
            "backend": backend,
        }
    scenario_obj: Scenario = config["scenario"]
    controller_obj: Controller = config["controller"]
    n_params = scenario_obj.priorities_for(controller_obj.profiles(len(scenario_obj.tasks))).n_params
    start = time.perf_counter()
    if state is None:
        x0 = initial_mean(scenario_obj, n_params, config["init"], config["seed"], controller_obj.name)
        pop = config["popsize"] if config["popsize"] is not None else default_popsize(n_params)
        factory = resolve_optimizer(config["optimizer"])
        extra = dict(config["optimizer_options"])
        if _accepts(factory, "budget"):  # optional for optimisers defined elsewhere
            extra.setdefault("budget", config["generations"] * pop)
        opt = factory(x0=x0, sigma0=config["sigma0"], seed=config["seed"], popsize=config["popsize"], **extra)
        if getattr(opt, "uses_constraints", False) and hasattr(opt, "constraints"):
            opt.constraints = tuple(scenario_obj.constraints)  # type: ignore[attr-defined]
    else:
        opt = state.optimizer
        x0 = state.best_params
    uses_gradient = bool(getattr(opt, "uses_gradient", False))
    exec_obj, closer = _executor_for(executor, workers, scheduler)
    try:
        evaluator = CandidateEvaluator(
            scenario_obj,
            controller_obj,
            workers=workers,
            backend="casadi" if uses_gradient and backend == "auto" else backend,
            executor=exec_obj,
            full_episodes=bool(getattr(opt, "uses_constraints", False)),
        )
    except BaseException:
        if closer is not None:
            closer.close()
        raise
    engine = evaluator.engine
    if state is None:
        manual_fitness = None
        if scenario_obj.manual_for(controller_obj.name, n_params) is not None:
            manual_fitness = engine.run("manual").fitness
        initial = engine.run(x0)
        state = _State(
            config=config,
            optimizer=opt,
            best_params=np.array(x0, dtype=float),
            best_eval=Evaluation(
                initial.fitness, initial.raw_fitness, initial.feasible, initial.reason, initial.margins, initial.steps
            ),
            evaluations=1,
            history=[],
            done=0,
            initial_fitness=float(initial.fitness),
            manual_fitness=manual_fitness,
            elapsed_s=0.0,
        )
    total = config["generations"]
    folder = Path(checkpoint) if checkpoint is not None else None
    interrupted = False

    def record(candidates: Sequence[np.ndarray], results: Sequence[Evaluation], passes: int = 1) -> bool:
        """Book one generation; ``False`` when the callback asks to stop."""
        assert state is not None
        state.evaluations += passes * len(results)
        fitnesses = np.array([r.fitness for r in results])
        i = int(np.argmax(fitnesses))
        if fitnesses[i] > state.best_eval.fitness:
            state.best_params, state.best_eval = np.array(candidates[i], dtype=float), results[i]
        state.done += 1
        elapsed = state.elapsed_s + time.perf_counter() - start
        entry = {
            "generation": state.done,
            "best": float(fitnesses[i]),
            "mean": float(fitnesses.mean()),
            "best_so_far": float(state.best_eval.fitness),
            "feasible_fraction": float(np.mean([r.feasible for r in results])),
            "evaluations": state.evaluations,
            "elapsed_s": elapsed,
        }
        state.history.append(entry)
        if folder is not None:
            state.elapsed_s, saved = elapsed, state.elapsed_s
            _save_checkpoint(folder, state)
            state.elapsed_s = saved
        if callback is not None:
            report = GenerationReport(
                state.done,
                total,
                entry["best"],
                entry["mean"],
                entry["best_so_far"],
                entry["feasible_fraction"],
                state.evaluations,
                elapsed,
            )
            if callback(report) is False:
                return False
        return True

    try:
        if uses_gradient:
            compiled = evaluator.compiled
            if compiled is None:
                raise ConfigurationError(f"{config['optimizer']} needs the casadi backend (backend='casadi')")
            if state.done > 0:
                raise ConfigurationError("casadi-gradient runs cannot be resumed")
            weights = opt.weights  # type: ignore[attr-defined]

            def problem(x: np.ndarray) -> tuple[float, np.ndarray, Evaluation]:
                return compiled.value_and_gradient(x, weights)

            def on_iteration(points: list[np.ndarray], evaluations: list[Evaluation]) -> bool:
                if not evaluations:
                    return True
                # a gradient evaluation is two rollouts: one forward and one backward pass
                return record(points, evaluations, passes=2) and state.done < total

            opt.run(problem, total, on_iteration)  # type: ignore[attr-defined]
        else:
            tell_evaluations = _accepts(opt.tell, "evaluations")
            while state.done < total:
                candidates = opt.ask()
                results = evaluator.map(candidates)
                losses = [-r.fitness for r in results]
                if tell_evaluations:
                    opt.tell(candidates, losses, results)
                else:
                    opt.tell(candidates, losses)
                if not record(candidates, results):
                    break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        evaluator.close()
        if closer is not None:
            closer.close()

    best_rollout = engine.run(state.best_params, detail=True)
    wall = state.elapsed_s + time.perf_counter() - start
    init_value = config["init"]
    result = LearnResult(
        scenario=scenario_obj.name,
        controller=config["controller_name"],
        controller_options=controller_obj.options(),
        optimizer=config["optimizer"],
        seed=config["seed"],
        init=init_value if isinstance(init_value, str) else "vector",
        sigma0=config["sigma0"],
        popsize=int(opt.popsize),
        generations=state.done,
        evaluations=state.evaluations,
        params=state.best_params,
        fitness=float(best_rollout.fitness),
        feasible=bool(best_rollout.feasible),
        reason=best_rollout.reason,
        initial_fitness=state.initial_fitness,
        manual_fitness=state.manual_fitness,
        wall_time_s=wall,
        history=state.history,
        interrupted=interrupted,
        rollout=best_rollout,
        margins=best_rollout.margins,
        backend=evaluator.backend,
        notice=evaluator.notice,
    )
    if out is not None:
        result.save(out)
    return result


@dataclass(frozen=True)
class RestartsResult:
    """Several seeded runs of one configuration and their summary."""

    runs: list[LearnResult]

    @property
    def fitness(self) -> np.ndarray:
        """Final fitness of every run."""
        return np.array([r.fitness for r in self.runs])

    def summary(self) -> dict[str, float]:
        """Mean and standard deviation of the fitness (all runs and feasible ones) and the
        feasible fraction."""
        fit = self.fitness
        feasible = np.array([r.feasible for r in self.runs])
        ok = fit[feasible]
        return {
            "restarts": len(self.runs),
            "fitness_mean": float(fit.mean()),
            "fitness_std": float(fit.std()),
            "feasible_fitness_mean": float(ok.mean()) if len(ok) else float("nan"),
            "feasible_fitness_std": float(ok.std()) if len(ok) else float("nan"),
            "feasible_fraction": float(feasible.mean()),
            "wall_time_mean_s": float(np.mean([r.wall_time_s for r in self.runs])),
            "evaluations_mean": float(np.mean([r.evaluations for r in self.runs])),
        }


def _learn_one(kwargs: dict[str, Any]) -> LearnResult:
    return learn(**kwargs)


def learn_restarts(
    scenario: Scenario | str,
    controller: Controller | str = "uf",
    restarts: int = 10,
    seed: int = 0,
    *,
    workers: int = 1,
    out: str | Path | None = None,
    callback: Callable[[int, LearnResult], None] | None = None,
    **kwargs: Any,
) -> RestartsResult:
    """Run seeds ``seed .. seed + restarts - 1`` of one configuration.

    With the numpy backend and ``workers > 1`` the runs go in parallel, one per worker
    process (each run serial); otherwise they run one after the other, each with ``workers``.
    Results go to ``out/seedK`` when ``out`` is given. ``kwargs`` are those of :func:`learn`.
    """
    if restarts < 1:
        raise ConfigurationError(f"restarts must be >= 1, got {restarts}")
    if isinstance(scenario, str):
        scenario = make_scenario(scenario)
    jobs = []
    for k in range(restarts):
        job = dict(kwargs, scenario=scenario, controller=controller, seed=seed + k)
        if out is not None:
            job["out"] = Path(out) / f"seed{seed + k}"
        jobs.append(job)
    runs: list[LearnResult] = []
    parallel = workers > 1 and kwargs.get("backend", "auto") == "numpy" and kwargs.get("executor") is None
    if parallel:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            for k, run in enumerate(pool.map(_learn_one, [dict(j, workers=1) for j in jobs])):
                runs.append(run)
                if callback is not None:
                    callback(k, run)
    else:
        for k, job in enumerate(jobs):
            run = learn(**job, workers=workers)
            runs.append(run)
            if callback is not None:
                callback(k, run)
    return RestartsResult(runs)
