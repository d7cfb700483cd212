"""Running a suite: every entry's restarts in parallel processes, the per-step cost, the table."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import as_completed
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigurationError, check_choice
from ..outputs import locked
from .report import BenchResult, _ks_tests, _machine, _summarise
from .suites import Entry, Suite, get_suite


def _job(
    entry: Entry, seed: int, generations: int, backend: str, out: str | None, replay: Sequence[str] = ("pybullet",)
) -> dict[str, Any]:
    """One restart of one entry (runs in a worker process): a JSON-friendly record."""
    from ..learn import learn
    from ..problem import Problem
    from ..rollout import RolloutEngine
    from ..run_config import Execution, Keep, Search
    from ..scenarios import make as make_scenario

    scenario = make_scenario(entry.scenario)
    start = time.perf_counter()
    if entry.optimizer == "none":
        engine = RolloutEngine(Problem.of(scenario, entry.controller, controller_options=entry.controller_options))
        result = engine.run("manual", detail=False)
        params = scenario.manual_for(entry.controller)
        elapsed = time.perf_counter() - start
        collision_free, checks = _episode_checks(scenario, entry, "manual", None, replay)
        return {
            "seed": seed,
            "fitness": float(result.fitness),
            "feasible": bool(result.feasible),
            "reason": result.reason,
            "collision_free": collision_free,
            "wall_time_s": elapsed,
            "evaluations": 1,
            "curve": [],
            "params": [] if params is None else [float(v) for v in params],
            "backend": "numpy",
            **checks,
        }
    problem = Problem.of(scenario, entry.controller, controller_options=dict(entry.controller_options))
    search = Search(optimizer=entry.optimizer, generations=generations, sigma0=entry.sigma0, seed=seed, init=entry.init)
    run = learn(problem, search=search, execution=Execution(workers=1, backend=backend), keep=Keep(out=out))
    collision_free, checks = _episode_checks(scenario, entry, run.params, run.rollout, replay)
    return {
        "seed": seed,
        "fitness": float(run.fitness),
        "feasible": bool(run.feasible),
        "reason": run.reason,
        "collision_free": collision_free,
        "wall_time_s": float(run.wall_time_s),
        "evaluations": int(run.evaluations),
        "curve": [float(h["best_so_far"]) for h in run.history],
        "params": [float(v) for v in run.params],
        "backend": run.backend,
        "interrupted": bool(run.interrupted),
        **checks,
    }


def _episode_checks(
    scenario: Any, entry: Entry, params: Any, done: Any, replay: Sequence[str]
) -> tuple[bool, dict[str, Any]]:
    """Whether the whole episode of ``params`` has no contact, whatever else the profile violates
    (the paper's "collision-free" count), and the checks booked on the way: the final distance to
    the goal, whether it is reached and the replay of the profile in each simulator of ``replay``
    (``"pybullet"``, ``"mujoco"``), all against one Pinocchio episode.
    ``done``: the learning run's detailed rollout of ``params``, reused when it reached the
    horizon (it is then the whole episode)."""
    from ..problem import Problem
    from ..rollout import RolloutEngine

    checks: dict[str, Any] = {}
    if done is not None and done.steps < scenario.n_steps:
        done = None  # stopped at a violation: the rest of the episode is still to run
    replay = _replay_sims(scenario, replay)
    if replay:  # its Pinocchio run is the whole episode: no second rollout for the checks
        episode = done
        for sim in replay:
            record, episode = _replay_record(scenario, entry, params, episode, sim)
            checks.update(record)
    elif done is None:
        options = entry.controller_options
        whole = RolloutEngine(
            Problem.of(scenario, entry.controller, stop_on_violation=False, controller_options=options)
        )
        episode = whole.run(params)
    else:
        episode = done
    if scenario.goal_points is not None:
        checks["final_distance_m"] = scenario.miss(episode.end_effector)
        checks["reached"] = scenario.reached(episode.feasible, episode.end_effector)
    if scenario.contacts:
        checks["fell"] = episode.reason == "fall"
    return bool(episode.margins.get("collision", np.inf) >= 0.0), checks


def _replay_sims(scenario: Any, replay: Sequence[str]) -> tuple[str, ...]:
    """The simulators a run of ``scenario`` replays in: a mission on contacts replays on
    MuJoCo's floor instead of pybullet (which has no floor contact)."""
    if not scenario.contacts or not replay:
        return tuple(replay)
    return tuple(dict.fromkeys("mujoco" if sim == "pybullet" else sim for sim in replay))


def _replay_record(
    scenario: Any, entry: Entry, params: Any, reference: Any = None, sim: str = "pybullet"
) -> tuple[dict[str, Any], Any]:
    """The replay of ``params`` in ``sim`` — feasible there (the scenario's constraints on its
    states, and no contact: pybullet's link meshes, MuJoCo's cover spheres), and the
    end-effector path gap — and the whole-episode Pinocchio rollout it was compared with."""
    from ..replay import replay

    options = dict(entry.controller_options)
    report = replay(
        scenario,
        entry.controller,
        params,
        controller_options=options,
        reference=reference,
        sim=sim,
        exact_distances=False,  # the bench books the cover's margins and the simulators' contacts
    )
    feasible = bool(report.replay.feasible and not report.replay_collides)
    contact = "mesh contact" if sim == "pybullet" else "cover contact"
    stayed_up = report.standing is None or report.standing.stayed_up
    record = {
        f"{sim}_feasible": feasible,
        f"{sim}_reason": report.replay.reason or (contact if report.replay_collides else None),
        f"{sim}_path_rms_m": report.path_rms_m,
        f"{sim}_reached": scenario.reached(feasible, report.replay.end_effector) and stayed_up,
    }
    if report.standing is not None:  # on contacts: whether the robot fell in the replay
        record[f"{sim}_fell"] = not stayed_up
    return record, report.reference


def _job_star(args: tuple[Any, ...]) -> dict[str, Any]:
    return _job(*args)


#: Candidates timed together for a compiled entry's per-step cost.
TIMED_POPULATION = 8


def step_timer(entry: Entry, params: Sequence[float] | None, backend: str = "numpy") -> Callable[[], float]:
    """A function timing one measurement of ``entry``'s control step [us] on ``backend``.

    Each call runs the scenario with ``params`` (the manual profile when ``None`` or empty),
    obstacles kept: on the numpy backend one rollout, timed over the steps it ran; on the
    casadi backend, per robot-step, a population of :data:`TIMED_POPULATION` copies on one
    thread over the whole horizon (what a learning run's rollouts cost there; one candidate
    takes a few milliseconds, too short to time on a shared machine). The timer is warmed up.
    """
    from ..problem import Problem
    from ..rollout import RolloutEngine
    from ..scenarios import make as make_scenario

    scenario = make_scenario(entry.scenario)
    problem = Problem.of(scenario, entry.controller, controller_options=entry.controller_options)
    engine = RolloutEngine(problem)
    theta: Any = np.asarray(params, dtype=float) if params is not None and len(params) else "manual"
    if backend == "casadi":
        from ..compiled.rollout import CasadiRollout

        compiled = CasadiRollout(problem.with_stop(False), threads=1)
        population = [engine.resolve_params(theta)] * TIMED_POPULATION

        def once() -> float:
            start = time.perf_counter()
            compiled.evaluate(population)
            return (time.perf_counter() - start) / (scenario.n_steps * len(population)) * 1e6

    else:

        def once() -> float:
            start = time.perf_counter()
            result = engine.run(theta, detail=False)
            return (time.perf_counter() - start) / max(result.steps, 1) * 1e6

    once()  # warm-up (first-call allocations, QP creation paths, the library's first load)
    return once


def step_costs_us(timers: Sequence[Callable[[], float]], rounds: int = 5) -> list[float]:
    """The per-step cost of every timer [us]: the fastest of ``rounds`` interleaved rounds (one
    measurement of each timer per round). A busy machine only ever adds time, and it adds it to
    every entry of a round alike, so the minimum over interleaved rounds — and the ratios between
    entries, which the regression check compares — stay put while the machine is loaded."""
    samples: list[list[float]] = [[] for _ in timers]
    for _ in range(max(1, int(rounds))):
        for k, timer in enumerate(timers):
            samples[k].append(timer())
    return [min(s) for s in samples]


def step_cost_us(entry: Entry, params: Sequence[float] | None, repeats: int = 3, backend: str = "numpy") -> float:
    """The per-step cost of ``entry`` alone (:func:`step_timer`, fastest of ``repeats``) [us]."""
    return step_costs_us([step_timer(entry, params, backend)], repeats)[0]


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
    timing_repeats: int = 5,
    replay: bool | Sequence[str] = True,
    scheduler: str | None = None,
    missions: Sequence[str] | None = None,
) -> BenchResult:
    """Run every entry of ``suite`` ``restarts`` times and summarise.

    Args:
        suite: A :class:`Suite` or a built-in name (:func:`suite_names`).
        restarts: Seeds per entry (when ``None``: an entry's own number, else the suite's
            default); an entry that only evaluates the manual profile runs once.
        generations: Generations per run (the suite's default when ``None``).
        seed: First seed.
        workers: Learning runs in parallel, one per process (each run itself serial).
        backend: Rollout backend of the learning runs (``auto`` compiles whatever has a symbolic form).
        controller_options: Options applied to every entry (a controller gain, ``lam``, ...).
        out: Folder for ``table.md``, ``table.csv``, ``results.json`` and every run's
            ``result.json`` (``ENTRY/seedK``).
        progress: Called as ``progress(done, total, entry, record)`` after each run.
        timing_repeats: Interleaved timing rounds for the per-step costs (the fastest counts).
        replay: Replay every run's final profile in pybullet (a few seconds each) for the
            columns "pybullet feasible" and "pybullet path RMS"; a list of simulators
            (``["pybullet", "mujoco"]``) replays it in each (MuJoCo adds "reached in MuJoCo" and
            "MuJoCo path RMS"); ``False``: no replay.
        scheduler: Address of a Dask scheduler (``tcp://host:8786``): the restarts run on its
            workers, as many at a time as it has, instead of ``workers`` local processes.
        missions: Run only the suite's entries on these scenarios (``None``: all of them).
    """
    suite = get_suite(suite) if isinstance(suite, str) else suite
    given = restarts is not None
    restarts = suite.restarts if restarts is None else int(restarts)
    generations = suite.generations if generations is None else int(generations)
    checks = (("restarts", restarts, 1), ("generations", generations, 0), ("workers", workers, 1), ("seed", seed, 0))
    for what, value, least in checks:
        if value < least:
            raise ConfigurationError(f"{what} must be >= {least}, got {value}")
    entries = _entries(suite, missions, controller_options, scheduler)
    jobs = _jobs(entries, restarts, given, seed, generations, backend, out, replay_simulators(replay))
    start = time.perf_counter()
    with locked(out, "--out"):  # one bench at a time in a folder, its runs and its tables
        records, interrupted = _run_jobs(jobs, entries, workers, progress, scheduler)
        rows = _rows(entries, records, _step_costs(entries, records, timing_repeats, interrupted))
        result = BenchResult(
            suite.name, restarts, generations, seed, rows, _ks_tests(rows), time.perf_counter() - start, _machine(),
            interrupted=interrupted,
        )  # fmt: skip
        if out is not None:
            result.save(out)
    return result


def _entries(
    suite: Suite, missions: Sequence[str] | None, controller_options: dict[str, Any] | None, scheduler: str | None
) -> list[Entry]:
    """The suite's entries on ``missions``, with ``controller_options`` over their own, every
    one checked (and the Dask scheduler's address) before any run."""
    entries = [
        replace(e, controller_options={**e.controller_options, **(controller_options or {})})
        for e in _of_missions(suite, missions)
    ]
    _validate(entries)
    if scheduler is not None:  # before any run: Dask would raise an unrelated error, or hang
        from ..executors import check_scheduler_address

        check_scheduler_address(scheduler)
    return entries


def _rows(
    entries: Sequence[Entry], records: dict[int, list[dict[str, Any]]], costs: list[float]
) -> list[dict[str, Any]]:
    """One summary row per entry, its runs by seed; the first entry of a scenario is the
    reference of its per-step cost ratios."""
    rows = [_summarise(entry, sorted(records[i], key=lambda r: r["seed"]), costs[i]) for i, entry in enumerate(entries)]
    reference: dict[str, dict[str, Any]] = {}
    for row in rows:
        ref = reference.setdefault(row["scenario"], row)
        row["step_ratio"] = row["step_us"] / ref["step_us"]
        row["step_reference"] = ref["controller"]
    return rows


def _jobs(
    entries: Sequence[Entry],
    restarts: int,
    given: bool,
    seed: int,
    generations: int,
    backend: str,
    out: str | Path | None,
    replay: tuple[str, ...],
) -> list[tuple[int, tuple[Any, ...]]]:
    """``(entry index, arguments of _job)`` of every restart of every entry, each with its folder."""
    jobs: list[tuple[int, tuple[Any, ...]]] = []
    for i, entry in enumerate(entries):
        for k in range(_entry_restarts(entry, restarts, given)):
            run_out = None
            if out is not None and entry.optimizer != "none":
                run_out = str(Path(out) / entry.key.replace("/", "-") / f"seed{seed + k}")
            jobs.append((i, (entry, seed + k, generations, backend, run_out, replay)))
    return jobs


def replay_simulators(replay: bool | Sequence[str]) -> tuple[str, ...]:
    """The simulators a bench replays in: pybullet for ``True``, none for ``False``, else the
    given ones, each once, checked.

    Raises:
        ConfigurationError: On a simulator that is not one of the replay's.
    """
    from ..replay import SIMULATORS

    if isinstance(replay, bool):
        return ("pybullet",) if replay else ()
    sims = tuple(dict.fromkeys(replay))
    for sim in sims:
        check_choice("replay simulator", sim, SIMULATORS)
    return sims


def _step_costs(
    entries: Sequence[Entry], records: dict[int, list[dict[str, Any]]], rounds: int, interrupted: bool
) -> list[float]:
    """Per entry, the per-step cost of its best run's profile on its backend [us], all entries
    timed in interleaved rounds (:func:`step_costs_us`); NaN for an entry without complete runs."""
    costs = [float("nan")] * len(entries)
    if interrupted:
        return costs
    timed, timers = [], []
    for i, entry in enumerate(entries):
        complete = [r for r in records[i] if not r.get("interrupted", False)]
        if complete:
            best = max(complete, key=lambda r: r["fitness"])
            timed.append(i)
            timers.append(step_timer(entry, best["params"], backend=complete[0]["backend"]))
    for i, cost in zip(timed, step_costs_us(timers, rounds)):
        costs[i] = cost
    return costs


def _heaviest_first(jobs: list[tuple[int, tuple[Any, ...]]], entries: Sequence[Entry]) -> list[tuple[int, Any]]:
    """The jobs in the order a pool should start them: the missions on contacts first, then by
    the robot's size and the episode's length (``nv^2`` x steps), so the longest runs do not come
    last and leave a worker idle (the records are booked by entry, whatever the order)."""
    from ..scenarios import make as make_scenario

    weight: dict[str, tuple[bool, int]] = {}
    for entry in entries:
        if entry.scenario not in weight:
            scenario = make_scenario(entry.scenario)
            weight[entry.scenario] = (bool(scenario.contacts), scenario.robot.nv**2 * scenario.n_steps)
    return sorted(jobs, key=lambda job: weight[entries[job[0]].scenario], reverse=True)


def _run_jobs(
    jobs: list[tuple[int, tuple[Any, ...]]],
    entries: Sequence[Entry],
    workers: int,
    progress: Callable[[int, int, Entry, dict[str, Any]], None] | None,
    scheduler: str | None = None,
) -> tuple[dict[int, list[dict[str, Any]]], bool]:
    """Every job's record by entry, and whether Ctrl-C cut the suite short. On Ctrl-C the
    queued runs never start, the running ones end (with what they found, marked
    ``interrupted`` when the signal reached them too) and are collected; a second Ctrl-C drops
    them."""
    records: dict[int, list[dict[str, Any]]] = {i: [] for i in range(len(entries))}

    def book(i: int, record: dict[str, Any]) -> None:
        records[i].append(record)
        if progress is not None:
            progress(sum(len(r) for r in records.values()), len(jobs), entries[i], record)

    if scheduler is None and (workers <= 1 or len(jobs) <= 1):
        for i, args in jobs:
            try:
                record = _job(*args)
            except KeyboardInterrupt:
                return records, True
            book(i, record)
            if record.get("interrupted"):  # the Ctrl-C arrived inside the learning run
                return records, True
        return records, False
    client = None
    if scheduler is not None:
        from ..executors import dask_executor

        pool, client = dask_executor(scheduler)
    else:
        from ..executors import one_core_pool

        pool = one_core_pool(workers)  # each run on one core, as the table's wall times say
    futures = {pool.submit(_job_star, args): i for i, args in _heaviest_first(jobs, entries)}
    pending = set(futures)
    try:
        for future in as_completed(futures):
            pending.discard(future)
            book(futures[future], future.result())
        return records, False
    except KeyboardInterrupt:
        for future in pending:
            future.cancel()  # the queued runs never start (a running one cannot be cancelled)
        with contextlib.suppress(KeyboardInterrupt):
            for future in as_completed([f for f in pending if not f.cancelled()]):
                if future.exception() is None:
                    book(futures[future], future.result())
        return records, True
    finally:
        if client is not None:
            client.close()  # the cluster is someone else's: only our connection ends
        else:
            pool.shutdown(wait=False, cancel_futures=True)


def _of_missions(suite: Suite, missions: Sequence[str] | None) -> tuple[Entry, ...]:
    """The suite's entries on ``missions`` (all of them for ``None``)."""
    if missions is None:
        return suite.entries
    present = list(dict.fromkeys(e.scenario for e in suite.entries))
    unknown = [m for m in missions if m not in present]
    if unknown or not missions:
        raise ConfigurationError(
            f"suite {suite.name!r} has no mission {', '.join(map(repr, unknown)) or '(none given)'}; "
            f"its missions: {', '.join(present)}"
        )
    return tuple(e for e in suite.entries if e.scenario in missions)


def _entry_restarts(entry: Entry, restarts: int, given: bool) -> int:
    """Seeds of an entry: one to evaluate a manual profile; else the entry's own number unless
    the run was given ``restarts``."""
    if entry.optimizer == "none":
        return 1
    return restarts if given or entry.restarts is None else entry.restarts


def _validate(entries: Iterable[Entry]) -> None:
    """Fail before any run on a name that does not exist or an option that does not apply to an
    entry's controller (naming the entry and listing that controller's options)."""
    from .. import controllers, scenarios
    from ..optimizers import resolve

    for entry in entries:
        if entry.restarts is not None and (not isinstance(entry.restarts, int) or entry.restarts < 1):
            raise ConfigurationError(f"entry {entry.key}: restarts must be a whole number >= 1, got {entry.restarts!r}")
        scenario = scenarios.make(entry.scenario)
        check_choice("controller", entry.controller, controllers.names())
        try:
            controllers.for_scenario(scenario, entry.controller, entry.controller_options)
        except controllers.ControllerOptionsError as exc:
            raise ConfigurationError(
                f"the options {entry.controller_options} do not apply to entry {entry.key}: {exc.cause}. "
                f"Options of {entry.controller!r}: {', '.join(exc.valid)}"
            ) from None
        if entry.optimizer != "none":
            resolve(entry.optimizer)
        check_choice("init", entry.init, ("manual", "random"))
