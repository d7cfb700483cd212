"""Controller-vs-controller benchmarks: suites of learning runs, their table, and regression checks.

A :class:`Suite` is a list of :class:`Entry` (scenario x controller x optimiser x initialisation);
:func:`run` learns every entry ``restarts`` times (seeds ``seed .. seed + restarts - 1``), times
one control step of each entry's controller in the same process, runs the two-sample
Kolmogorov-Smirnov test between the entries of each scenario, and returns a
:class:`BenchResult` that writes ``table.md``, ``table.csv`` and ``results.json``.

:func:`check` compares a result with a committed baseline (a ``results.json``, optionally with a
``tolerances`` block): every baseline row must be there, its mean fitness within
``fitness_abs``, its feasible fraction not lower, and its per-step cost *relative to the
scenario's reference entry measured in the same run* within a factor ``timing_factor`` — raw
microseconds differ between machines, ratios much less. Cost ratios are compared only between
different controllers (an entry of the reference's own controller has a ratio of 1 up to noise).
"""

from __future__ import annotations

import csv
import io
import json
import math
import multiprocessing
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigurationError

#: Tolerances of :func:`check` when the baseline does not state its own.
DEFAULT_TOLERANCES = {
    "fitness_abs": 0.01,  # |mean fitness now - baseline| over all restarts
    "feasible_drop": 0.0,  # the feasible fraction may not fall by more than this
    "timing_factor": 2.0,  # per-step cost ratio to the reference entry, now / baseline in [1/f, f]
}

#: Exploration rate per scenario for suites that do not fix one (the paper's values).
_SIGMA = {"jaco-wall": 0.5, "kuka-table": 0.1}


@dataclass(frozen=True)
class Entry:
    """One row of a suite.

    Attributes:
        scenario: Registered scenario name.
        controller: Registered controller name.
        optimizer: Optimiser name, or ``"none"`` to evaluate the manual profile as it is.
        init: ``"manual"`` or ``"random"`` initial mean.
        sigma0: Initial exploration rate.
        controller_options: Options over the scenario's tuned ones.
    """

    scenario: str
    controller: str = "uf"
    optimizer: str = "cmaes"
    init: str = "random"
    sigma0: float = 0.5
    controller_options: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> str:
        """``scenario/controller/optimizer/init``: how rows are matched against a baseline."""
        init = "manual" if self.optimizer == "none" else self.init
        return f"{self.scenario}/{self.controller}/{self.optimizer}/{init}"


@dataclass(frozen=True)
class Suite:
    """A named list of entries with its default restarts and generations."""

    name: str
    description: str
    entries: tuple[Entry, ...]
    restarts: int
    generations: int


def _controllers_suite() -> Suite:
    from . import controllers, scenarios

    entries = []
    for scenario_name in scenarios.names():
        scenario = scenarios.make(scenario_name)
        for name in controllers.names():
            controller = controllers.make(name, **scenario.controller_options_for(name))
            n_params = scenario.priorities_for(controller.profiles(len(scenario.tasks))).n_params
            init = "manual" if scenario.manual_for(name, n_params) is not None else "random"
            entries.append(Entry(scenario_name, name, "cmaes", init, _SIGMA.get(scenario_name, 0.3)))
    return Suite(
        "controllers",
        "every registered controller on every registered scenario (CMA-ES)",
        tuple(entries),
        restarts=3,
        generations=20,
    )


def _paper_suites() -> dict[str, Suite]:
    jaco = Suite(
        "paper-jaco",
        "paper Sec. III-A: jaco-wall, the manual profile vs uf learned from random and from manual "
        "initialisation (CMA-ES, exploration 0.5, 100 generations)",
        (
            Entry("jaco-wall", "uf", "none", "manual", 0.5),
            Entry("jaco-wall", "uf", "cmaes", "random", 0.5),
            Entry("jaco-wall", "uf", "cmaes", "manual", 0.5),
        ),
        restarts=20,
        generations=100,
    )
    kuka = Suite(
        "paper-kuka",
        "paper Sec. III-B: kuka-table, uf vs ghc, both learned from random initialisation "
        "(CMA-ES, exploration 0.1, 80 generations)",
        (
            Entry("kuka-table", "uf", "cmaes", "random", 0.1),
            Entry("kuka-table", "ghc", "cmaes", "random", 0.1),
        ),
        restarts=20,
        generations=80,
    )
    ci = Suite(
        "ci",
        "a reduced suite for regression checks in CI: kuka-table uf vs ghc and jaco-wall uf, "
        "2 restarts of 3 generations",
        (
            Entry("kuka-table", "uf", "cmaes", "manual", 0.1),
            Entry("kuka-table", "ghc", "cmaes", "manual", 0.1),
            Entry("jaco-wall", "uf", "cmaes", "manual", 0.5),
        ),
        restarts=2,
        generations=3,
    )
    return {s.name: s for s in (jaco, kuka, ci)}


def suite_names() -> list[str]:
    """Names of the built-in suites."""
    return sorted([*_paper_suites(), "controllers"])


def load_suite(path: str | Path) -> Suite:
    """A suite from a JSON file: ``{"name", "restarts", "generations", "entries": [{"scenario",
    "controller", "optimizer", "init", "sigma0", "controller_options"}, ...]}``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        entries = tuple(Entry(**item) for item in data["entries"])
        return Suite(
            str(data.get("name", path.stem)),
            str(data.get("description", f"suite from {path}")),
            entries,
            int(data.get("restarts", 3)),
            int(data.get("generations", 20)),
        )
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ConfigurationError(
            f"cannot read bench suite {path}: {exc} (expected JSON with 'entries': a list of "
            "{'scenario', 'controller', 'optimizer', 'init', 'sigma0', 'controller_options'})"
        ) from None


def get_suite(name: str) -> Suite:
    """The built-in suite ``name``, or the suite in JSON file ``name`` (:func:`load_suite`).

    Raises:
        ConfigurationError: For an unknown name (the message lists the suites).
    """
    if name.endswith(".json"):
        return load_suite(name)
    if name == "controllers":
        return _controllers_suite()
    suites = _paper_suites()
    if name not in suites:
        raise ConfigurationError(
            f"unknown bench suite {name!r}; valid suites: {', '.join(suite_names())} (or a suite .json file)"
        )
    return suites[name]


# ---------------------------------------------------------------------------------------------
# running


def _job(entry: Entry, seed: int, generations: int, backend: str, out: str | None) -> dict[str, Any]:
    """One restart of one entry (runs in a worker process): a JSON-friendly record."""
    from .learn import learn
    from .rollout import RolloutEngine
    from .scenarios import make as make_scenario

    scenario = make_scenario(entry.scenario)
    start = time.perf_counter()
    from .controllers import make as make_controller

    options = scenario.controller_options_for(entry.controller)
    options.update(entry.controller_options)
    whole = RolloutEngine(scenario, make_controller(entry.controller, **options), stop_on_violation=False)

    def collision_free(params: Any) -> bool:
        """No contact over the whole episode, whatever else the profile violates (the paper's
        "collision-free" count)."""
        return bool(whole.run(params).margins.get("collision", np.inf) >= 0.0)

    if entry.optimizer == "none":
        engine = RolloutEngine(scenario, make_controller(entry.controller, **options))
        result = engine.run("manual", detail=False)
        params = scenario.manual_for(entry.controller)
        elapsed = time.perf_counter() - start
        return {
            "seed": seed,
            "fitness": float(result.fitness),
            "feasible": bool(result.feasible),
            "reason": result.reason,
            "collision_free": collision_free("manual"),
            "wall_time_s": elapsed,
            "evaluations": 1,
            "curve": [],
            "params": [] if params is None else [float(v) for v in params],
            "backend": "numpy",
        }
    run = learn(
        scenario,
        entry.controller,
        optimizer=entry.optimizer,
        generations=generations,
        sigma0=entry.sigma0,
        seed=seed,
        init=entry.init,
        controller_options=dict(entry.controller_options),
        backend=backend,
        workers=1,
        out=out,
    )
    return {
        "seed": seed,
        "fitness": float(run.fitness),
        "feasible": bool(run.feasible),
        "reason": run.reason,
        "collision_free": collision_free(run.params),
        "wall_time_s": float(run.wall_time_s),
        "evaluations": int(run.evaluations),
        "curve": [float(h["best_so_far"]) for h in run.history],
        "params": [float(v) for v in run.params],
        "backend": run.backend,
    }


def _job_star(args: tuple[Any, ...]) -> dict[str, Any]:
    return _job(*args)


def step_cost_us(entry: Entry, params: Sequence[float] | None, repeats: int = 3) -> float:
    """Median wall time of one control step of ``entry``'s controller [us], on the numpy backend.

    Runs the scenario with ``params`` (the manual profile when ``None`` or empty) ``repeats``
    times, obstacles kept, and divides each rollout's time by the steps it ran.
    """
    from .controllers import make as make_controller
    from .rollout import RolloutEngine
    from .scenarios import make as make_scenario

    scenario = make_scenario(entry.scenario)
    options = scenario.controller_options_for(entry.controller)
    options.update(entry.controller_options)
    engine = RolloutEngine(scenario, make_controller(entry.controller, **options))
    theta: Any = np.asarray(params, dtype=float) if params is not None and len(params) else "manual"
    engine.run(theta, detail=False)  # warm-up (first-call allocations, QP creation paths)
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = engine.run(theta, detail=False)
        samples.append((time.perf_counter() - start) / max(result.steps, 1) * 1e6)
    return float(statistics.median(samples))


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    if not len(values):
        return float("nan"), float("nan")
    arr = np.asarray(values, dtype=float)
    return float(arr.mean()), float(arr.std())


@dataclass
class BenchResult:
    """The runs of a suite, one row per entry, and the K-S tests between entries."""

    suite: str
    restarts: int
    generations: int
    seed: int
    rows: list[dict[str, Any]]
    ks: list[dict[str, Any]]
    wall_time_s: float
    machine: dict[str, Any]
    tolerances: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_TOLERANCES))

    def to_dict(self) -> dict[str, Any]:
        """Content of ``results.json``."""
        from .learn import _jsonable

        return _jsonable(
            {
                "suite": self.suite,
                "restarts": self.restarts,
                "generations": self.generations,
                "seed": self.seed,
                "wall_time_s": self.wall_time_s,
                "machine": self.machine,
                "tolerances": self.tolerances,
                "rows": self.rows,
                "ks": self.ks,
            }
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BenchResult:
        """Inverse of :meth:`to_dict` (``null`` numbers come back as NaN)."""

        def nan(value: Any) -> Any:
            return float("nan") if value is None else value

        rows = [{k: (nan(v) if k in _NUMERIC else v) for k, v in row.items()} for row in data["rows"]]
        return cls(
            data["suite"],
            int(data["restarts"]),
            int(data["generations"]),
            int(data.get("seed", 0)),
            rows,
            list(data.get("ks", [])),
            float(data.get("wall_time_s", 0.0)),
            dict(data.get("machine", {})),
            {**DEFAULT_TOLERANCES, **data.get("tolerances", {})},
        )

    @classmethod
    def load(cls, path: str | Path) -> BenchResult:
        """Read a ``results.json`` (or a baseline in that format)."""
        path = Path(path)
        if not path.is_file():
            raise ConfigurationError(f"no bench results at {path}")
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ConfigurationError(f"{path} is not a softprio bench results file: {exc}") from None

    def markdown(self) -> str:
        """The table (and the K-S tests) as Markdown."""
        lines = [
            f"softprio bench {self.suite}: {self.restarts} restarts x {self.generations} generations, "
            f"{self.wall_time_s:.0f} s on {self.machine.get('cpus', '?')} cores",
            "",
            "| " + " | ".join(_COLUMNS) + " |",
            "|" + "|".join("---" if c in _TEXT_COLUMNS else "---:" for c in _COLUMNS) + "|",
        ]
        for row in self.rows:
            lines.append("| " + " | ".join(_cells(row)) + " |")
        if self.ks:
            lines += ["", "| scenario | a | b | K-S statistic | p-value |", "|---|---|---|---:|---:|"]
            for test in self.ks:
                cells = (test["scenario"], test["a"], test["b"], f"{test['statistic']:.3f}", f"{test['p_value']:.3g}")
                lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def csv(self) -> str:
        """One line per row, raw numbers."""
        buffer = io.StringIO()
        fields = [k for k in self.rows[0] if k != "runs"] if self.rows else []
        writer = csv.DictWriter(buffer, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        for row in self.rows:
            writer.writerow(row)
        return buffer.getvalue()

    def save(self, out: str | Path) -> Path:
        """Write ``table.md``, ``table.csv`` and ``results.json`` into ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.md").write_text(self.markdown())
        (out / "table.csv").write_text(self.csv())
        (out / "results.json").write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return out


_NUMERIC = (
    "fitness_mean",
    "fitness_std",
    "feasible_fitness_mean",
    "feasible_fitness_std",
    "feasible_fraction",
    "collision_free_fraction",
    "wall_time_mean_s",
    "wall_time_std_s",
    "step_us",
    "step_ratio",
    "rollouts_mean",
)

_TEXT_COLUMNS = ("scenario", "controller", "optimizer", "init")
_COLUMNS = (
    "scenario",
    "controller",
    "optimizer",
    "init",
    "restarts",
    "fitness (feasible runs)",
    "fitness (all runs)",
    "feasible",
    "collision-free",
    "wall time [s]",
    "us per step",
    "step cost / reference",
    "rollouts",
)


def _pm(mean: float, std: float) -> str:
    return "-" if math.isnan(mean) else f"{mean:.4f} +- {std:.4f}"


def _percent(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.0%}"


def _cells(row: dict[str, Any]) -> list[str]:
    return [
        row["scenario"],
        row["controller"],
        row["optimizer"],
        row["init"],
        str(row["restarts"]),
        _pm(row["feasible_fitness_mean"], row["feasible_fitness_std"]),
        _pm(row["fitness_mean"], row["fitness_std"]),
        f"{row['feasible_fraction']:.0%}",
        _percent(row.get("collision_free_fraction", float("nan"))),
        f"{row['wall_time_mean_s']:.1f} +- {row['wall_time_std_s']:.1f}",
        f"{row['step_us']:.1f}",
        "-" if math.isnan(row["step_ratio"]) else f"{row['step_ratio']:.2f}",
        f"{row['rollouts_mean']:.0f}",
    ]


def _machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }


def _summarise(entry: Entry, runs: list[dict[str, Any]], step_us: float) -> dict[str, Any]:
    fitness = [r["fitness"] for r in runs]
    feasible = [r["fitness"] for r in runs if r["feasible"]]
    walls = [r["wall_time_s"] for r in runs]
    fm, fs = _mean_std(fitness)
    gm, gs = _mean_std(feasible)
    wm, ws = _mean_std(walls)
    return {
        "key": entry.key,
        "scenario": entry.scenario,
        "controller": entry.controller,
        "optimizer": entry.optimizer,
        "init": "manual" if entry.optimizer == "none" else entry.init,
        "sigma0": entry.sigma0,
        "controller_options": dict(entry.controller_options),
        "restarts": len(runs),
        "fitness_mean": fm,
        "fitness_std": fs,
        "feasible_fitness_mean": gm,
        "feasible_fitness_std": gs,
        "feasible_fraction": float(np.mean([r["feasible"] for r in runs])),
        "collision_free_fraction": float(np.mean([r.get("collision_free", np.nan) for r in runs])),
        "wall_time_mean_s": wm,
        "wall_time_std_s": ws,
        "step_us": step_us,
        "step_ratio": float("nan"),
        "rollouts_mean": float(np.mean([r["evaluations"] for r in runs])),
        "backend": runs[0]["backend"],
        "runs": runs,
    }


def _ks_tests(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    from scipy.stats import ks_2samp

    tests = []
    for i, a in enumerate(rows):
        for b in rows[i + 1 :]:
            if a["scenario"] != b["scenario"] or a["restarts"] < 2 or b["restarts"] < 2:
                continue
            fa = [r["fitness"] for r in a["runs"]]
            fb = [r["fitness"] for r in b["runs"]]
            res = ks_2samp(fa, fb)
            tests.append(
                {
                    "scenario": a["scenario"],
                    "a": _label(a),
                    "b": _label(b),
                    "statistic": float(res.statistic),
                    "p_value": float(res.pvalue),
                }
            )
    return tests


def _label(row: dict[str, Any]) -> str:
    return f"{row['controller']} ({row['optimizer']}, {row['init']})"


def run(
    suite: Suite | str,
    restarts: int | None = None,
    generations: int | None = None,
    *,
    seed: int = 0,
    workers: int = 1,
    backend: str = "auto",
    controller_options: dict[str, Any] | None = None,
    out: str | Path | None = None,
    progress: Callable[[int, int, Entry, dict[str, Any]], None] | None = None,
    timing_repeats: int = 3,
) -> BenchResult:
    """Run every entry of ``suite`` ``restarts`` times and summarise.

    Args:
        suite: A :class:`Suite` or a built-in name (:func:`suite_names`).
        restarts: Seeds per entry (the suite's default when ``None``); an entry that only
            evaluates the manual profile runs once.
        generations: Generations per run (the suite's default when ``None``).
        seed: First seed.
        workers: Learning runs in parallel, one per process (each run itself serial).
        backend: Rollout backend of the learning runs (``auto`` compiles ``uf``).
        controller_options: Options applied to every entry (a controller gain, ``lam``, ...).
        out: Folder for ``table.md``, ``table.csv``, ``results.json`` and every run's
            ``result.json`` (``ENTRY/seedK``).
        progress: Called as ``progress(done, total, entry, record)`` after each run.
        timing_repeats: Timed rollouts per entry for the per-step cost.
    """
    if isinstance(suite, str):
        suite = get_suite(suite)
    restarts = suite.restarts if restarts is None else int(restarts)
    generations = suite.generations if generations is None else int(generations)
    if restarts < 1:
        raise ConfigurationError(f"restarts must be >= 1, got {restarts}")
    if generations < 0:
        raise ConfigurationError(f"generations must be >= 0, got {generations}")
    if workers < 1:
        raise ConfigurationError(f"workers must be >= 1, got {workers}")
    entries = [
        replace(e, controller_options={**e.controller_options, **(controller_options or {})}) for e in suite.entries
    ]
    _validate(entries)
    jobs: list[tuple[int, tuple[Any, ...]]] = []
    for i, entry in enumerate(entries):
        for k in range(1 if entry.optimizer == "none" else restarts):
            run_out = None
            if out is not None and entry.optimizer != "none":
                run_out = str(Path(out) / entry.key.replace("/", "-") / f"seed{seed + k}")
            jobs.append((i, (entry, seed + k, generations, backend, run_out)))
    records: dict[int, list[dict[str, Any]]] = {i: [] for i in range(len(entries))}
    start = time.perf_counter()
    done = 0
    if workers > 1 and len(jobs) > 1:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = {pool.submit(_job_star, args): i for i, args in jobs}
            for future in as_completed(futures):
                i = futures[future]
                record = future.result()
                records[i].append(record)
                done += 1
                if progress is not None:
                    progress(done, len(jobs), entries[i], record)
    else:
        for i, args in jobs:
            record = _job(*args)
            records[i].append(record)
            done += 1
            if progress is not None:
                progress(done, len(jobs), entries[i], record)
    rows = []
    for i, entry in enumerate(entries):
        runs = sorted(records[i], key=lambda r: r["seed"])
        best = max(runs, key=lambda r: r["fitness"])
        rows.append(_summarise(entry, runs, step_cost_us(entry, best["params"], timing_repeats)))
    reference: dict[str, dict[str, Any]] = {}
    for row in rows:  # the first entry of a scenario is its reference for per-step cost ratios
        ref = reference.setdefault(row["scenario"], row)
        row["step_ratio"] = row["step_us"] / ref["step_us"]
        row["step_reference"] = ref["controller"]
    result = BenchResult(
        suite.name, restarts, generations, seed, rows, _ks_tests(rows), time.perf_counter() - start, _machine()
    )
    if out is not None:
        result.save(out)
    return result


def _validate(entries: Iterable[Entry]) -> None:
    """Fail before any run on a name that does not exist."""
    from . import controllers, scenarios
    from .optimizers import resolve

    for entry in entries:
        scenarios.make(entry.scenario)
        if entry.controller not in controllers.names():
            raise ConfigurationError(
                f"unknown controller {entry.controller!r}; valid controllers: {', '.join(controllers.names())}"
            )
        if entry.optimizer != "none":
            resolve(entry.optimizer)
        if entry.init not in ("manual", "random"):
            raise ConfigurationError(f"init must be 'manual' or 'random', got {entry.init!r}")
