"""The learning loop: optimiser ask/tell over rollouts, with progress, Ctrl-C safety and files.

``learn`` maximises the fitness of a scenario over the priority parameters. Optimisers
minimise: they are told the candidates' evaluations and read ``-fitness`` (or the margins).
The best candidate ever evaluated (the initial mean included) is the result; it is replayed
once in detail with the numpy backend (whatever backend evaluated the candidates) and written
to ``rollout.npz``.

The parts live in their own modules: the run's configuration (:mod:`.run_config`), its state
and checkpoints (:mod:`.checkpoint`), where candidates are evaluated (:mod:`.evaluation`,
:mod:`.executors`) and several seeds (:mod:`.restarts`). This module holds the loop.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .checkpoint import CHECKPOINT, RunState, load_checkpoint, save_checkpoint
from .contexts import ContextLearning, ContextPolicy
from .controllers import Controller
from .errors import ConfigurationError, check_choice
from .evaluation import BACKENDS, CandidateEvaluator, ContextEvaluator
from .executors import check_workers, resolve_executor
from .optimizers import GradientOptimizer, Method
from .outputs import check_folder, locked, owned_by
from .problem import Problem
from .records import Evaluation, GenerationReport, LearnResult
from .run_config import Execution, Keep, RunConfig, Search, SearchFields, initial_mean
from .scenarios import Scenario
from .scenarios import make as make_scenario
from .signals import HeldSignals
from .version import __version__

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = ["CHECKPOINT", "Execution", "Keep", "RunConfig", "Search", "initial_mean", "learn", "load_checkpoint"]


def learn(
    problem: Problem | Scenario | str | None = None,
    controller: Controller | str | None = None,
    search: Search | None = None,
    *,
    execution: Execution | None = None,
    keep: Keep | None = None,
    contexts: ContextLearning | int | None = None,
    callback: Callable[[GenerationReport], bool | None] | None = None,
    **search_fields: Unpack[SearchFields],
) -> LearnResult:
    """Learn the priority parameters of ``problem``.

    The short call names the mission and gives the search's fields as keywords:
    ``learn("jaco-wall")``, ``learn(scenario, "uf", generations=80, seed=3)``,
    ``learn(problem, generations=80)``. The rest comes in records by concern.

    Args:
        problem: A :class:`~softprio_qp.problem.Problem`; or, the convenience form, a
            :class:`Scenario` or a registered name, with ``controller`` (omit with ``keep.resume``).
        controller: With a scenario: a controller or a registered name (``"uf"`` when omitted),
            built with the scenario's tuned options (``Problem.of(..., controller_options=)`` for others).
        search: How to search (:class:`~softprio_qp.run_config.Search`: optimiser, budget, seed, start).
        execution: Where to run (:class:`~softprio_qp.run_config.Execution`: workers, executor,
            scheduler, backend).
        keep: What to keep (:class:`~softprio_qp.run_config.Keep`: out, checkpoint, resume; a resumed
            run takes its configuration, backend and ``out`` from its checkpoint; pass an
            unregistered scenario or controller again).
        contexts: What to generalise over: a :class:`~softprio_qp.contexts.ContextLearning`, or
            ``K`` (a robust profile, the mean over ``K`` contexts drawn with the seed).
        callback: Called after every generation; returning ``False`` stops the run.
        search_fields: Fields of ``search`` given as keywords (over ``search``'s own).

    Returns:
        The best parameters and the run's record (Ctrl-C ends it early: ``interrupted``).

    Raises:
        ConfigurationError: On a problem given with a controller, an unknown keyword (naming the
            search's fields), and every bad option, before the run.
    """
    run = execution if execution is not None else Execution()
    kept = keep if keep is not None else Keep()
    plan = (search if search is not None else Search()).but(**search_fields)
    out = _checked_outputs(run.workers, run.backend, kept.checkpoint, kept.out)
    state: RunState | None = None
    backend, checkpoint = run.backend, kept.checkpoint
    if kept.resume is not None:
        state, checkpoint, backend, out = _resume(kept.resume, problem, controller, checkpoint, backend, out)
    config = state.config if state is not None else RunConfig.create(
        problem_of_call(problem, controller), plan, backend=backend, contexts=contexts
    )  # fmt: skip
    where = (backend, run.workers, run.executor, run.scheduler)
    same = checkpoint is not None and out is not None and Path(checkpoint).resolve() == Path(out).resolve()
    with locked(out), locked(None if same else checkpoint, "checkpoint"):  # one writer per folder
        return _run(config, state, where, callback, checkpoint, out)


def problem_of_call(problem: Problem | Scenario | str | None, controller: Controller | str | None) -> Problem:
    """The problem a call to :func:`learn` names: itself, or built from a scenario (or a
    registered name) and a controller (``"uf"`` when omitted).

    Raises:
        ConfigurationError: Without a problem, or with a Problem and a controller.
    """
    if problem is None:
        raise ConfigurationError("learn() needs a problem or a scenario (or keep=Keep(resume=DIR))")
    if isinstance(problem, Problem):
        if controller is not None:
            raise ConfigurationError(
                "give learn() a Problem, or a scenario and a controller, not a Problem and a controller"
            )
        return problem
    if isinstance(problem, str):
        problem = make_scenario(problem)
    elif not isinstance(problem, Scenario):
        raise ConfigurationError(f"scenario must be a Scenario or a registered name, got {problem!r}")
    return Problem.of(problem, "uf" if controller is None else controller)


def _resume(
    resume: str | Path, given: Any, controller: Any, checkpoint: str | Path | None, backend: str, out: Path | None
) -> tuple[RunState, str | Path, str, Path | None]:
    """The state of the run checkpointed in ``resume``, and where it goes on: its checkpoint
    (``resume`` itself unless told), its backend (unless told) and its output folder."""
    if isinstance(given, Problem):  # the objects it ran with, for an unregistered scenario or controller
        given, controller = given.scenario, given.controller
    state = _resumed(resume, given, controller)
    backend = state.config.backend if backend == "auto" else backend
    return (
        state,
        resume if checkpoint is None else checkpoint,
        backend,
        _resumed_out(state, resume) if out is None else out,
    )


def _run(
    config: RunConfig,
    state: RunState | None,
    where: tuple[str, int, Any, str | None],
    callback: Callable[[GenerationReport], bool | None] | None,
    checkpoint: str | Path | None,
    out: Path | None,
) -> LearnResult:
    """The learning loop of ``config`` from its start (or from a resumed ``state``), its
    candidates evaluated ``where`` (backend, workers, executor, scheduler); the result written to
    ``out`` even when Ctrl-C ends the loop."""
    start = time.perf_counter()
    opt = state.optimizer if state is not None else config.build_optimizer()
    # armed once the loop ends: a further Ctrl-C or SIGTERM then waits, dropped, for the result
    with HeldSignals(deliver=False, armed=False) as shield, _evaluator(config, opt, *where) as evaluator:
        if state is None:
            state = _first_state(config, opt, evaluator)
            state.out = None if out is None else str(out)  # absolute (checked above)
        book = _Book(state, callback, None if checkpoint is None else Path(checkpoint), start)
        interrupted = _loop(opt, evaluator, book, config.generations, shield)
        shield.arm()  # from here on a further Ctrl-C or SIGTERM waits: the best result is written
        result = _result(state, opt, evaluator, book.elapsed(), interrupted, checkpoint)
        if out is not None:
            result.save(out)
    return result


def _resumed_out(state: RunState, resume: str | Path) -> Path | None:
    """Where a resumed run writes when not told: its checkpoint's ``out``, which is data — written
    only if it is new, empty or holds only this run's own files."""
    if state.out is None:
        return None
    own = owned_by(state.out, resume)
    return check_folder(state.out, "result.json", False, own=own, what="the checkpoint's out")


def _checked_outputs(workers: Any, backend: Any, checkpoint: str | Path | None, out: str | Path | None) -> Path | None:
    """The run's settings that are not the optimiser's, and every output, checked before the run
    (none is lost at its end); ``out`` as an absolute path."""
    check_workers(workers)
    check_choice("backend", backend, BACKENDS)
    if checkpoint is not None:
        check_folder(checkpoint, CHECKPOINT, True, what="checkpoint")
    return None if out is None else check_folder(out, "result.json", True, what="out")


def _result(
    state: RunState, opt: Method, evaluator: CandidateEvaluator | ContextEvaluator, wall_s: float,
    interrupted: bool, checkpoint: str | Path | None = None,
) -> LearnResult:  # fmt: skip
    """The run's record, with its best parameters replayed once in detail (numpy backend); a run
    over contexts replays its nominal context, and its fitness is the aggregate over its contexts."""
    config = state.config
    policy = config.policy
    contexts = None
    if policy is None:
        best = evaluator.engine.run(state.best_params, detail=True)
        fitness, feasible, reason, margins = float(best.fitness), bool(best.feasible), best.reason, best.margins
    else:
        space = policy.space
        best = evaluator.engine.run(policy.theta(state.best_params, np.asarray(space.nominal)), detail=True)
        e = state.best_eval
        fitness, feasible, reason, margins = float(e.fitness), bool(e.feasible), e.reason, dict(e.margins)
        assert isinstance(evaluator, ContextEvaluator)
        per = evaluator.per_context([state.best_params])[0]
        held = ContextEvaluator(evaluator.base, space.held_out(), policy)
        try:  # the held-out contexts, never drawn while learning: how the result generalises
            held_out = held.per_context([state.best_params])[0]
        finally:
            held.close()
        contexts = {
            **config.contexts.as_dict(),  # type: ignore[union-attr]
            "space": space.as_dict(),
            "training": evaluator.contexts.tolist(),
            "fitness": [float(x.fitness) for x in per],
            "feasible": [bool(x.feasible) for x in per],
            "n_profile_params": policy.n,
            "held_out": {
                "fitness": [float(x.fitness) for x in held_out],
                "feasible": [bool(x.feasible) for x in held_out],
                "reason": [x.reason for x in held_out],
            },
        }
    return LearnResult(
        scenario=config.scenario.name, controller=config.controller_name,
        controller_options=config.controller.options(), optimizer=config.optimizer, seed=config.seed,
        init=config.init if isinstance(config.init, str) else "vector", sigma0=config.sigma0,
        popsize=int(opt.popsize), generations=state.done, evaluations=state.evaluations,
        params=state.best_params, fitness=fitness, feasible=feasible, reason=reason,
        initial_fitness=state.initial_fitness, manual_fitness=state.manual_fitness, wall_time_s=wall_s,
        history=state.history, interrupted=interrupted, rollout=best, margins=margins,
        backend=evaluator.backend, notice=evaluator.notice, version=__version__,
        executor=evaluator.executor_name, contexts=contexts,
        checkpoint=None if checkpoint is None else str(Path(checkpoint).resolve()),
    )  # fmt: skip


def _resumed(folder: str | Path, scenario: Any, controller: Any) -> RunState:
    """The checkpointed run in ``folder``; a scenario or controller given as an object is the one
    it ran with (for those that are not registered)."""
    given_scenario = scenario if isinstance(scenario, Scenario) else None
    return load_checkpoint(folder, given_scenario, controller if isinstance(controller, Controller) else None)


def _loop(
    opt: Method, evaluator: CandidateEvaluator | ContextEvaluator, book: _Book, total: int, shield: HeldSignals
) -> bool:
    """Generations until ``total`` or the callback says stop; ``True`` when Ctrl-C (or SIGTERM,
    which the command line turns into one) ended it."""
    try:
        if isinstance(opt, GradientOptimizer):
            _gradient_loop(opt, evaluator, book, total)
            return False
        while book.state.done < total:
            candidates = opt.ask()
            evaluations = evaluator.map(candidates)
            opt.tell(candidates, evaluations)
            if not book.record(candidates, evaluations):
                break
    except KeyboardInterrupt:
        shield.arm()
        return True
    return False


def _gradient_loop(
    opt: GradientOptimizer, evaluator: CandidateEvaluator | ContextEvaluator, book: _Book, total: int
) -> None:
    """The second interface: the optimiser drives its iterations on the compiled gradient."""
    compiled = evaluator.compiled
    if compiled is None:
        raise ConfigurationError(f"{opt.name} needs the casadi backend (backend='casadi')")
    if book.state.done > 0:
        raise ConfigurationError(f"{opt.name} runs cannot be resumed")
    weights = opt.weights

    def on_iteration(points: list[np.ndarray], evaluations: list[Evaluation], passes: int = 2) -> bool:
        # a gradient evaluation is two rollouts: one forward and one backward pass
        return not evaluations or (book.record(points, evaluations, passes=passes) and book.state.done < total)

    from .compiled.gradient import value_and_gradient

    smooth = float(opt.smooth_effort)
    opt.run(lambda x: value_and_gradient(compiled, x, weights, smooth), total, on_iteration, evaluator.map)


@contextlib.contextmanager
def _evaluator(
    config: RunConfig, opt: Method, backend: str, workers: int, executor: Any, scheduler: str | None
) -> Iterator[CandidateEvaluator | ContextEvaluator]:
    """The candidate evaluator of the run (and its executor), closed however the run ends; over
    the run's training contexts when it learns over contexts."""
    gradient = isinstance(opt, GradientOptimizer)
    if gradient and config.contexts is not None:
        raise ConfigurationError(f"{opt.name} follows one episode's gradient; use a sampling optimiser with contexts")
    pool, closer = resolve_executor(executor, workers, scheduler)
    try:
        base = CandidateEvaluator(
            config.learning_problem(opt.uses_constraints),
            workers=workers,
            backend="casadi" if gradient and backend == "auto" else backend,
            executor=pool,
            full_episodes=opt.uses_constraints,
            executor_name=executor if isinstance(executor, str) else None,
        )
        evaluator: CandidateEvaluator | ContextEvaluator = base
        policy = config.policy
        if policy is not None and config.contexts is not None:
            evaluator = ContextEvaluator(
                base, config.training_contexts(), policy, config.contexts.aggregate, config.contexts.level
            )
        try:
            yield evaluator
        finally:
            evaluator.close()
            if isinstance(evaluator, ContextEvaluator):
                evaluator.base.close()
    finally:
        if closer is not None:
            closer.close()


def _first_state(config: RunConfig, opt: Method, evaluator: CandidateEvaluator | ContextEvaluator) -> RunState:
    """The state before the first generation: the start evaluated, the manual profile scored
    (over the training contexts, for a run over contexts)."""
    manual_fitness = None
    x0 = config.start()
    manual = config.scenario.manual_for(config.controller.name)
    if manual is not None and len(manual) != config.problem.n_profile_params:
        manual = None  # a random start under options the manual profile is not for: nothing to score
    elif manual is not None:
        manual = config.problem.extend(manual)  # a learned gain at its start
    policy: ContextPolicy | None = config.policy
    if policy is None:  # the start and the manual profile, on the run's own backend
        same = manual is not None and np.array_equal(manual, x0)
        evaluations = evaluator.map([x0] if manual is None or same else [x0, manual])
        first = evaluations[0]
        if manual is not None:
            manual_fitness = float(evaluations[-1].fitness)
    else:
        start_manual = None if manual is None else policy.start(manual)
        same = start_manual is not None and np.array_equal(start_manual, x0)
        points = [x0] if start_manual is None or same else [x0, start_manual]
        evaluations = evaluator.map(points)  # the start and the manual profile over the contexts
        first = evaluations[0]
        if start_manual is not None:
            manual_fitness = float(evaluations[-1].fitness)
    return RunState(
        config=config, optimizer=opt, best_params=np.array(x0, dtype=float), best_eval=first, evaluations=1,
        history=[], done=0, initial_fitness=float(first.fitness), manual_fitness=manual_fitness, elapsed_s=0.0,
    )  # fmt: skip


class _Book:
    """Books every generation: the best so far, the history, the checkpoint, the callback."""

    def __init__(
        self,
        state: RunState,
        callback: Callable[[GenerationReport], bool | None] | None,
        folder: Path | None,
        start: float,
    ) -> None:
        self.state, self.callback, self.folder, self.start = state, callback, folder, start

    def elapsed(self) -> float:
        """Wall time of the run so far, earlier sessions of a resumed run included [s]."""
        return self.state.elapsed_s + time.perf_counter() - self.start

    def _checkpoint(self, elapsed: float) -> None:
        """Save the run's state; a disk that cannot take it (full, gone) costs the checkpoint,
        not the run: the previous checkpoint stays whole, the run goes on, and its result is
        written at its end."""
        state = self.state
        assert self.folder is not None
        state.elapsed_s, saved = elapsed, state.elapsed_s
        try:
            save_checkpoint(self.folder, state)
        except OSError as exc:
            print(
                f"softprio: checkpoint of generation {state.done} not written ({exc}); the run goes on", file=sys.stderr
            )
        finally:
            state.elapsed_s = saved

    def record(self, candidates: Sequence[np.ndarray], results: Sequence[Evaluation], passes: int = 1) -> bool:
        """Book one generation; ``False`` when the callback asks to stop."""
        state = self.state
        state.evaluations += passes * len(results)
        state.asked.append(np.array(candidates, dtype=float))
        state.told.append(list(results))
        fitnesses = np.array([r.fitness for r in results])
        i = int(np.argmax(fitnesses))
        if fitnesses[i] > state.best_eval.fitness:
            state.best_params, state.best_eval = np.array(candidates[i], dtype=float), results[i]
        state.done += 1
        elapsed = self.elapsed()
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
        if self.folder is not None:
            self._checkpoint(elapsed)
        if self.callback is None:
            return True
        report = GenerationReport(
            state.done, state.config.generations, entry["best"], entry["mean"], entry["best_so_far"],
            entry["feasible_fraction"], state.evaluations, elapsed,
        )  # fmt: skip
        return self.callback(report) is not False
