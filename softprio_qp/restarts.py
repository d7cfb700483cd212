"""Several learning runs: seeded restarts of one configuration (in parallel processes when they
can be), and the per-context baseline (one run per context of a scenario)."""

from __future__ import annotations

import dataclasses
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .contexts import ContextLearning, space_of
from .controllers import Controller
from .errors import ConfigurationError
from .learn import learn, problem_of_call
from .problem import Problem, require_problem
from .records import LearnResult, RestartsResult
from .run_config import Execution, Keep, Search, SearchFields
from .scenarios import Scenario

if TYPE_CHECKING:
    from typing_extensions import Unpack


def _learn_one(job: tuple[Problem, Search, Execution, Keep, Any]) -> LearnResult:
    problem, search, execution, keep, contexts = job
    return learn(problem, search=search, execution=execution, keep=keep, contexts=contexts)


def learn_restarts(
    problem: Problem | Scenario | str,
    controller: Controller | str | None = None,
    restarts: int = 10,
    *,
    search: Search | None = None,
    execution: Execution | None = None,
    out: str | Path | None = None,
    contexts: ContextLearning | int | None = None,
    callback: Callable[[int, LearnResult], None] | None = None,
    **search_fields: Unpack[SearchFields],
) -> RestartsResult:
    """Run seeds ``seed .. seed + restarts - 1`` of one configuration (``seed``: the search's).

    With the numpy backend and ``workers > 1`` the runs go in parallel, one per worker
    process (each run serial); otherwise they run one after the other, each with ``workers``.
    Results go to ``out/seedK`` when ``out`` is given. ``problem``, ``controller``, ``search``,
    ``execution``, ``contexts`` and the search's fields are those of :func:`~softprio_qp.learn.learn`.
    """
    if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 1:
        raise ConfigurationError(f"restarts must be a whole number >= 1, got {restarts!r}")
    base = problem_of_call(problem, controller)
    plan = (search if search is not None else Search()).but(**search_fields)
    run = execution if execution is not None else Execution()
    jobs = []
    for k in range(restarts):
        keep = Keep(out=None if out is None else Path(out) / f"seed{plan.seed + k}")
        jobs.append((base, plan.but(seed=plan.seed + k), run, keep, contexts))
    runs: list[LearnResult] = []
    if run.workers > 1 and run.backend == "numpy" and run.executor is None:
        serial = dataclasses.replace(run, workers=1)
        with ProcessPoolExecutor(max_workers=run.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_learn_one, (*job[:2], serial, *job[3:])) for job in jobs]
            try:
                for k, future in enumerate(futures):
                    runs.append(future.result())
                    if callback is not None:
                        callback(k, runs[-1])
                    if runs[-1].interrupted:
                        break
            except KeyboardInterrupt:
                for future in futures:
                    future.cancel()  # the queued seeds never start
                return RestartsResult(runs, interrupted=True)
    else:
        for k, job in enumerate(jobs):
            runs.append(_learn_one(job))
            if callback is not None:
                callback(k, runs[-1])
            if runs[-1].interrupted:  # Ctrl-C reached this run: the later seeds do not start
                break
    return RestartsResult(runs, interrupted=any(r.interrupted for r in runs))


def learn_per_context(
    problem: Problem,
    contexts: np.ndarray | None = None,
    *,
    space: str = "mission",
    out: str | Path | None = None,
    search: Search | None = None,
    execution: Execution | None = None,
) -> list[Any]:
    """The per-context baseline: one ordinary learning run per context (the scenario's held-out
    set by default), each on its variant, with ``search`` and ``execution`` (those of
    :func:`softprio_qp.learn.learn`); ``out=DIR`` writes ``DIR/context-I``. Each result's
    ``contexts`` records its context; its ``rollout`` is the variant's. ``space``: the mission's
    contexts, its plants' or both."""
    problem = require_problem(problem, "learn_per_context")
    scenario = problem.scenario
    chosen = space_of(scenario, space)
    contexts = chosen.held_out() if contexts is None else np.atleast_2d(np.asarray(contexts, dtype=float))
    results = []
    for i, c in enumerate(contexts):
        folder = None if out is None else f"{out}/context-{i}"
        result = learn(problem.on(chosen.variant(scenario, c)), search=search, execution=execution)
        record = {"mode": "per-context", "index": i, "context": np.asarray(c).tolist()}
        if space != "mission":
            record["context_space"] = space
        result = dataclasses.replace(result, contexts=record)
        if folder is not None:
            result.save(folder)
        results.append(result)
    return results
