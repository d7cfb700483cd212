"""Several learning runs: seeded restarts of one configuration (in parallel processes when they
can be), and the per-context baseline (one run per context of a scenario)."""

from __future__ import annotations

import dataclasses
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from .contexts import space_of
from .controllers import Controller
from .errors import ConfigurationError
from .learn import learn
from .records import LearnResult, RestartsResult
from .scenarios import Scenario
from .scenarios import make as make_scenario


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
    jobs: list[dict[str, Any]] = []
    for k in range(restarts):
        job = dict(kwargs, scenario=scenario, controller=controller, seed=seed + k)
        if out is not None:
            job["out"] = Path(out) / f"seed{seed + k}"
        jobs.append(job)
    runs: list[LearnResult] = []
    parallel = workers > 1 and kwargs.get("backend", "auto") == "numpy" and kwargs.get("executor") is None
    if parallel:
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_learn_one, dict(j, workers=1)) for j in jobs]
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
            run = learn(**job, workers=workers)
            runs.append(run)
            if callback is not None:
                callback(k, run)
            if run.interrupted:  # Ctrl-C reached this run: the later seeds do not start
                break
    return RestartsResult(runs, interrupted=any(r.interrupted for r in runs))


def learn_per_context(
    scenario: Scenario,
    controller: Any = "uf",
    contexts: np.ndarray | None = None,
    *,
    space: str = "mission",
    **options: Any,
) -> list[Any]:
    """The per-context baseline: one ordinary learning run per context (the scenario's held-out
    set by default), each on its variant; ``options`` go to :func:`softprio_qp.learn.learn`
    (``out=DIR`` writes ``DIR/context-I``). Each result's ``contexts`` records its context; its
    ``rollout`` is the variant's. ``space``: the mission's contexts, its plants' or both."""
    chosen = space_of(scenario, space)
    contexts = chosen.held_out() if contexts is None else np.atleast_2d(np.asarray(contexts, dtype=float))
    out = options.pop("out", None)
    results = []
    for i, c in enumerate(contexts):
        folder = None if out is None else f"{out}/context-{i}"
        result = learn(chosen.variant(scenario, c), controller, **options)
        record = {"mode": "per-context", "index": i, "context": np.asarray(c).tolist()}
        if space != "mission":
            record["context_space"] = space
        result = dataclasses.replace(result, contexts=record)
        if folder is not None:
            result.save(folder)
        results.append(result)
    return results
