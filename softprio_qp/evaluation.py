"""Evaluating candidates: one rollout per parameter vector, on a backend and an executor.

A candidate's evaluation is a pure function of the scenario, the controller and the
parameters, so the same seed gives the same learning run whatever executor evaluates it.

Backends
    ``numpy``: :class:`~softprio_qp.rollout.RolloutEngine` (Pinocchio), any controller.
    ``casadi``: the compiled closed loop of :mod:`softprio_qp.compiled` (any controller whose
    every part has a symbolic form: ``uf``, ``uf-qp``, ``ghc`` and a user's own), the population
    mapped over threads, failed candidates dropped between chunks of the horizon.
    ``auto``: ``casadi`` when every part compiles and a C compiler is present, else ``numpy``
    with the one-line reason.

Executors
    serial (``workers=1``), a ``spawn`` process pool (``workers=N``, numpy backend; the casadi
    backend maps a population over this process's threads instead), or any
    :class:`concurrent.futures.Executor` — e.g. Dask's ``Client.get_executor()``
    (:func:`~softprio_qp.executors.dask_executor`) — on either backend. Candidates go out in
    chunks; each worker process builds its engine once per (scenario, controller, backend) and
    keeps it: for the casadi backend it loads the compiled library from its cache (keyed by the
    generated code), or compiles it once when its machine has none (this process compiles first,
    so workers that share its file system only load it).
"""

from __future__ import annotations

import hashlib
import pickle
from collections.abc import Sequence
from concurrent.futures import Executor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, NamedTuple

import numpy as np

from .contexts import ContextPolicy, combine, learning_base, space_of
from .errors import ConfigurationError, check_choice
from .executors import available_cores, check_workers, single_threaded_children, spawn_pool
from .problem import Problem, require_problem
from .records import Evaluation
from .rollout import RolloutEngine

BACKENDS = ("auto", "numpy", "casadi")


def evaluate(engine: RolloutEngine, params: np.ndarray) -> Evaluation:
    """Run one candidate through ``engine``."""
    return engine.run(params, detail=False).evaluation()


def resolve_backend(backend: str, problem: Problem) -> tuple[str, str | None]:
    """The backend to use and a one-line notice when ``auto`` fell back to numpy.

    Raises:
        ConfigurationError: On an unknown name, or ``casadi`` for a pair it cannot compile.
    """
    check_choice("backend", backend, BACKENDS)
    if backend == "numpy":
        return "numpy", None
    from .compiled.rollout import compiler, supports

    why = supports(problem)
    if why is None and compiler() is None:
        why = "no C compiler found (gcc, cc, clang or $CC)"
    if why is None and backend == "auto" and _compiling_does_not_pay(problem):
        return "numpy", (
            f"controller {problem.controller.name!r} on contacts runs no faster compiled: using the numpy "
            "backend (backend='casadi' compiles it)"
        )
    if why is None:
        return "casadi", None
    if backend == "casadi":
        raise ConfigurationError(why)
    return "numpy", f"{why}: using the numpy backend"


def _compiling_does_not_pay(problem: Problem) -> bool:
    """Whether ``problem``'s controller stands on contacts where its compiled episode is measured
    no faster than the numeric one (:attr:`~.controllers.base.Controller.auto_compiles_on_contacts`)."""
    return bool(problem.scenario.contacts) and not getattr(problem.controller, "auto_compiles_on_contacts", True)


class _Spec(NamedTuple):
    problem: Problem
    backend: str = "numpy"


_WORKER_ENGINES: dict[str, Any] = {}


def _evaluate_chunk(key: str, spec: bytes, candidates: list[np.ndarray]) -> list[Evaluation]:
    """Evaluate a chunk in a worker, building its engine once per ``key``."""
    engine = _WORKER_ENGINES.get(key)
    if engine is None:
        problem, backend = pickle.loads(spec)
        if backend == "casadi":
            from .compiled.rollout import CasadiRollout

            # one thread per worker: the workers are the parallelism
            engine = CasadiRollout(problem, threads=1)
        else:
            engine = RolloutEngine(problem)
        _WORKER_ENGINES[key] = engine
    if isinstance(engine, RolloutEngine):
        return [evaluate(engine, c) for c in candidates]
    return list(engine.evaluate(candidates)) if candidates else []


class CandidateEvaluator:
    """Evaluates candidates on a backend, serially or on an executor.

    Args:
        problem: The :class:`~softprio_qp.problem.Problem` (its stop rule replaced by
            ``full_episodes``'s).
        workers: For the numpy backend, processes of a ``spawn`` pool (1: this process); for
            the casadi backend, threads of its population map (1: all cores).
        backend: ``"numpy"``, ``"casadi"`` or ``"auto"``.
        executor: A ``concurrent.futures.Executor`` to use instead of the process pool or the
            threads (e.g. a Dask client's executor), on either backend; not closed here.
        full_episodes: Run every episode to the horizon, so margins and raw fitness cover the
            whole of it (constraint-aware optimisers need this); otherwise both backends stop a
            candidate at its first failure.
        chunks_per_worker: Chunks a generation is cut into per worker; by default one
            candidate per chunk, which balances best: a rollout that stops at its first violation
            costs a fraction of a feasible one (the per-chunk overhead is about a millisecond);
            on the casadi backend, one chunk per worker.
        executor_name: How to call ``executor`` in :attr:`executor_name` (its type by default).
    """

    def __init__(
        self,
        problem: Problem,
        workers: int = 1,
        backend: str = "numpy",
        executor: Executor | None = None,
        full_episodes: bool = False,
        chunks_per_worker: int | None = None,
        executor_name: str | None = None,
    ) -> None:
        problem = require_problem(problem, "CandidateEvaluator").with_stop(not full_episodes)
        controller = problem.controller
        self.problem = problem
        self.engine = RolloutEngine(problem)
        self.controller = controller
        self.workers = check_workers(workers)
        self.backend, self.notice = resolve_backend(backend, problem)
        self.compiled = None
        self._executor: Executor | None = None
        self._own_executor = False
        self.chunks_per_worker = None if chunks_per_worker is None else max(1, int(chunks_per_worker))
        #: What evaluates the candidates: "threads" (compiled, this process), "serial",
        #: "process pool", or the given executor's name (e.g. "dask").
        self.executor_name = "serial"
        if self.backend == "casadi":
            from .compiled.rollout import CasadiRollout

            threads = self.workers if self.workers > 1 else available_cores()
            # built here in any case: it fills the cache the workers load from, and a gradient
            # optimiser runs on it
            try:
                self.compiled = CasadiRollout(problem, threads=threads)
            except ConfigurationError as exc:  # the compiler failed, or built what does not load
                if backend != "auto":
                    raise
                self.backend, self.notice = "numpy", f"{str(exc).splitlines()[0]}: using the numpy backend"
        if self.backend == "casadi":
            self.executor_name = "threads"
            if executor is None:
                return
        self._spec = b""
        self._key = ""
        if executor is not None or self.workers > 1:
            # what the workers build their engine from (only picklable setups go to workers)
            self._spec = pickle.dumps(tuple(_Spec(problem, self.backend)))
            self._key = hashlib.sha1(self._spec).hexdigest()
        if executor is not None:
            self._executor = executor
            self.executor_name = executor_name or type(executor).__name__
        elif self.workers > 1:
            self._executor = self._start_pool()
            self._own_executor = True
            self.executor_name = "process pool"

    def _start_pool(self) -> Executor:
        """A spawn pool of ``workers`` processes, started and building their engines now (each
        worker keeps its linear algebra on one thread: the matrices are 6x6 to 40x40, and a second
        BLAS thread per worker only competes with the other worker)."""
        pool = spawn_pool(self.workers)
        with single_threaded_children():
            for _ in range(self.workers):
                pool.submit(_evaluate_chunk, self._key, self._spec, [])
        return pool

    @property
    def executor(self) -> Executor | None:
        """The executor the candidates go to (``None``: this process)."""
        return self._executor

    @property
    def parallel_slots(self) -> int:
        """How many candidates are evaluated at once."""
        if self._executor is not None:
            return self.workers
        if self.compiled is not None:
            return self.compiled.threads
        return 1

    def map(self, candidates: Sequence[np.ndarray]) -> list[Evaluation]:
        """Evaluations of ``candidates``, in order."""
        candidates = [np.asarray(c, dtype=float) for c in candidates]
        if self._executor is None:
            if self.compiled is not None:
                return self.compiled.evaluate(candidates)
            return [evaluate(self.engine, c) for c in candidates]
        per_worker = self.chunks_per_worker
        if per_worker is None and self.backend == "casadi":
            per_worker = 1  # a compiled candidate costs microseconds per step: one chunk per worker
        n_chunks = len(candidates) if per_worker is None else min(len(candidates), self.workers * per_worker)
        n_chunks = max(1, n_chunks)
        bounds = np.linspace(0, len(candidates), n_chunks + 1).astype(int)
        chunks = [candidates[a:b] for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        for attempt in range(3):
            try:
                futures = [self._executor.submit(_evaluate_chunk, self._key, self._spec, c) for c in chunks]
                results: list[Evaluation] = []
                for future in futures:
                    results.extend(future.result())
                return results
            except BrokenProcessPool:
                # a worker process died (killed, out of memory): a fresh pool evaluates the whole
                # generation again; evaluations are pure, so the results are the same
                if not self._own_executor or attempt == 2:
                    raise
                self._executor.shutdown(wait=False, cancel_futures=True)
                self._executor = self._start_pool()
        raise AssertionError("unreachable")

    def close(self) -> None:
        """Shut down the worker pool this evaluator started (a given executor stays open)."""
        if self._executor is not None and self._own_executor:
            self._executor.shutdown(wait=False, cancel_futures=True)
        self._executor = None

    def __enter__(self) -> CandidateEvaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ContextEvaluator:
    """Scores candidates over a set of contexts (the :class:`CandidateEvaluator` interface).

    On the compiled backend in this process, every (candidate, context) pair is one column of
    the same threaded map (the variants' references, goals and obstacles are inputs of the
    library). On the numpy backend, or with an executor, one evaluator per context shares the
    nominal evaluator's executor.

    Args:
        base: The nominal scenario's evaluator (its backend, threads and executor are used).
        contexts: The contexts (k, d).
        policy: The map from a candidate to each context's profile.
        how, level: The aggregate (:func:`aggregate`).
    """

    def __init__(
        self, base: CandidateEvaluator, contexts: np.ndarray, policy: ContextPolicy, how: str = "mean",
        level: float = 0.25,
    ) -> None:  # fmt: skip
        self.base, self.policy, self.how, self.level = base, policy, how, level
        scenario = base.engine.scenario
        self.contexts = np.atleast_2d(np.asarray(contexts, dtype=float))
        self.variants = [policy.space.variant(scenario, c) for c in self.contexts]
        self._inputs = None
        self._evaluators: list[CandidateEvaluator] = []
        if base.compiled is not None and base.executor is None:
            self._inputs = [base.compiled.inputs_for(v) for v in self.variants]
        else:
            executor = base.executor
            self._evaluators = [
                CandidateEvaluator(
                    base.problem.on(v),
                    workers=base.workers if executor is not None else 1,
                    backend=base.backend,
                    executor=executor,
                    full_episodes=not base.engine.stop_on_violation,
                    executor_name=base.executor_name,
                )
                for v in self.variants
            ]

    # what the learning loop reads of an evaluator: the base evaluator's
    engine = property(lambda self: self.base.engine)
    controller = property(lambda self: self.base.controller)
    backend = property(lambda self: self.base.backend)
    notice = property(lambda self: self.base.notice)
    compiled = property(lambda self: self.base.compiled)
    executor_name = property(lambda self: self.base.executor_name)
    workers = property(lambda self: self.base.workers)
    parallel_slots = property(lambda self: self.base.parallel_slots)

    def per_context(self, candidates: Sequence[np.ndarray]) -> list[list[Evaluation]]:
        """For each candidate, its evaluation on every context (k of them)."""
        k = len(self.variants)
        thetas = [[self.policy.theta(x, c) for c in self.contexts] for x in candidates]
        if self._inputs is not None and self.compiled is not None:
            flat = [t for row in thetas for t in row]
            evaluations = self.compiled.evaluate(flat, self._inputs * len(candidates)) if flat else []
            return [evaluations[i * k : (i + 1) * k] for i in range(len(candidates))]
        columns = [evaluator.map([row[j] for row in thetas]) for j, evaluator in enumerate(self._evaluators)]
        return [[columns[j][i] for j in range(k)] for i in range(len(candidates))]

    def map(self, candidates: Sequence[np.ndarray]) -> list[Evaluation]:
        """The aggregated evaluation of each candidate."""
        return [combine(row, self.how, self.level) for row in self.per_context(candidates)]

    def close(self) -> None:
        """Close the per-context evaluators (the base evaluator is its owner's to close)."""
        for evaluator in self._evaluators:
            evaluator.close()


def evaluate_contexts(
    problem: Problem,
    params: np.ndarray,
    contexts: np.ndarray | None = None,
    mode: str = "robust",
    backend: str = "auto",
    space: str = "mission",
) -> list[Evaluation]:
    """The evaluation of ``params`` on each context (the scenario's held-out set by default):
    a profile (``mode="robust"``, any single-goal profile too) or a contextual ``[theta0, W]``;
    ``space``: the contexts of the missions, of the plants or both (:func:`space_of`).

    Raises:
        ConfigurationError: When the scenario declares no contexts.
        ShapeError: On a parameter vector of the wrong length for ``mode``.
    """
    problem = require_problem(problem, "evaluate_contexts")
    scenario = problem.scenario
    base_problem, chosen = problem.on(learning_base(scenario, space)), space_of(scenario, space)
    contexts = chosen.held_out() if contexts is None else np.atleast_2d(np.asarray(contexts, dtype=float))
    with CandidateEvaluator(base_problem, backend=backend) as base:
        policy = ContextPolicy(chosen, base.engine.n_params, mode)
        evaluator = ContextEvaluator(base, contexts, policy)
        try:
            return evaluator.per_context([np.asarray(params, dtype=float)])[0]
        finally:
            evaluator.close()
