"""``softprio learn``: its options, the run (or its restarts, or its resumption) and its table.

A module of its own beside :mod:`softprio_qp.cli`, which adds it to the parser
(:func:`add_learn_command`); everything heavy is imported by the command that needs it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .cli_checks import check_learn_options, check_resume_options
from .cli_contexts import add_context_arguments
from .errors import SoftPrioError

#: ``command(name, text)``: a subcommand whose ``--help`` opens with the sentence ``softprio
#: --help`` lists (:func:`softprio_qp.cli.build_parser`'s).
Command = Callable[[str, str], argparse.ArgumentParser]


def controller_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", default="uf", help="controller name (default: uf)")
    p.add_argument(
        "--option",
        action="append",
        metavar="KEY=VALUE",
        help="controller option overriding the scenario's tuned value, e.g. --option lam=1000 (repeatable)",
    )


def add_learn_command(command: Command) -> None:
    """``softprio learn``, on the parser ``command`` makes."""
    p_learn = command("learn", "learn the priority profiles with an optimiser")
    p_learn.add_argument("scenario", nargs="?", help="scenario name (see 'softprio list'); omit with --resume")
    controller_arguments(p_learn)
    p_learn.add_argument(
        "--optimizer",
        default="cmaes",
        help="optimiser: cmaes (default), cmaes-constrained, cmaes-1p1-constrained, casadi-gradient, "
        "cmaes+gradient, nevergrad:<Name>, ... (softprio list)",
    )
    p_learn.add_argument(
        "--optimizer-option",
        action="append",
        metavar="KEY=VALUE",
        help="optimiser option, e.g. --optimizer-option smooth_effort=0.003 (repeatable)",
    )
    p_learn.add_argument("--generations", type=int, default=40, help="generations (default: 40)")
    p_learn.add_argument("--popsize", type=int, default=None, help="candidates per generation (default: optimiser's)")
    p_learn.add_argument("--sigma0", type=float, default=0.5, help="initial exploration rate (default: 0.5)")
    p_learn.add_argument("--seed", type=int, default=0, help="seed fixing the run (default: 0)")
    p_learn.add_argument(
        "--init",
        choices=("auto", "manual", "random"),
        default="auto",
        help="start from the manual profile, a seeded random vector, or (auto, the default) the manual "
        "profile when the scenario has one for the controller, else random",
    )
    _learn_execution_arguments(p_learn)
    p_learn.add_argument("--restarts", type=int, default=1, help="run this many seeds from --seed on (default: 1)")
    add_context_arguments(p_learn)
    p_learn.add_argument("--out", help="output folder (default: runs/SCENARIO-CONTROLLER-seedK)")
    p_learn.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p_learn.add_argument("--oversubscribe", action="store_true", help="allow more --workers than cores")
    p_learn.add_argument("--quiet", action="store_true", help="no progress bar")
    p_learn.set_defaults(func=cmd_learn)


def _learn_execution_arguments(p_learn: argparse.ArgumentParser) -> None:
    """Where and how a learning run's candidates are evaluated, and its checkpoints."""
    p_learn.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes (numpy backend) or threads (casadi backend; 1 = all cores) evaluating candidates",
    )
    p_learn.add_argument(
        "--backend",
        choices=("auto", "casadi", "numpy"),
        default="auto",
        help="rollouts: compiled CasADi or numpy/Pinocchio; auto picks casadi when every part compiles (default)",
    )
    p_learn.add_argument(
        "--executor",
        choices=("serial", "process", "dask"),
        default=None,
        help="where numpy-backend candidates run (default: serial, or a process pool with --workers N)",
    )
    p_learn.add_argument("--scheduler", help="Dask scheduler address (default: a LocalCluster of --workers processes)")
    p_learn.add_argument("--checkpoint", help="save the run's state to this folder after every generation")
    p_learn.add_argument("--resume", help="continue the run checkpointed in this folder")


def cmd_learn(args: argparse.Namespace) -> int:
    """Learn the priorities with a live progress bar and a summary table."""
    from .cli_support import console as new_console
    from .restarts import learn_restarts
    from .run_config import Execution

    check_learn_options(args)
    scenario, controller_name, controller, out, run = _learn_problem(args)
    console = new_console()
    common: dict[str, Any] = {
        "search": _search(args, run[1]),
        "execution": Execution(
            workers=args.workers, backend=args.backend, executor=args.executor, scheduler=args.scheduler
        ),
    }
    if args.contexts is None and args.context_mode != "robust":
        raise SoftPrioError("--context-mode needs --contexts K")
    if args.contexts is not None and not args.resume:
        if args.context_mode == "per-context":
            if args.restarts > 1 or args.checkpoint:
                raise SoftPrioError("--context-mode per-context cannot be combined with --restarts or --checkpoint")
            from .cli_contexts import learn_per_context_command

            return learn_per_context_command(args, console, scenario, controller, out, common)
        from .contexts import ContextLearning

        common["contexts"] = ContextLearning(
            args.contexts, args.context_mode, args.aggregate, args.cvar_level, space=args.context_space
        )
    if args.restarts > 1:
        if args.resume or args.checkpoint:
            raise SoftPrioError("--restarts cannot be combined with --checkpoint or --resume")
        return _learn_restarts(args, console, scenario, controller, out, common, learn_restarts)
    result = _learn_with_progress(args, console, scenario, controller, out, common, *run)
    _print_learned(args, console, scenario, controller_name, result, out)
    return 130 if result.interrupted else 0


def _learn_problem(args: argparse.Namespace) -> tuple[Any, str, Any, Path, tuple[int, int]]:
    """The scenario, controller name, controller, output folder and ``(generations, seed)`` of
    ``softprio learn`` (a resumed run's from its checkpoint), every option checked before any work."""
    from . import optimizers, scenarios
    from .cli_support import check_out, controller_options, make_controller
    from .learn import load_checkpoint
    from .outputs import owned_by

    if args.resume:
        state = load_checkpoint(args.resume)
        config = state.config
        check_resume_options(args, config, _resume_defaults(args.resume))
        out = Path(args.out) if args.out else Path(state.out or args.resume)  # where the run wrote
        # the checkpoint's out is data: written only if it is new, empty or this run's own
        check_out(out, "result.json", args.overwrite, own=owned_by(out, args.resume))
        return config.scenario, config.controller_name, config.controller, out, (config.generations, config.seed)
    if not args.scenario:
        raise SoftPrioError("learn needs a SCENARIO (or --resume DIR)")
    scenario = scenarios.make(args.scenario)
    controller = make_controller(scenario, args.controller, controller_options(args))
    optimizers.resolve(args.optimizer)  # fail early, with the valid names
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{args.controller}-seed{args.seed}"
    check_out(out, "restarts.json" if args.restarts > 1 else "result.json", args.overwrite)
    return scenario, args.controller, controller, out, (args.generations, args.seed)


def _search(args: argparse.Namespace, seed: int) -> Any:
    """The search the command line asks for (its ``--optimizer-option``s refused with ``--resume``,
    by :func:`check_resume_options`)."""
    from .cli_support import key_values
    from .run_config import Search

    options = key_values(args.optimizer_option, "--optimizer-option") if args.optimizer_option else None
    return Search(
        optimizer=args.optimizer, generations=args.generations, popsize=args.popsize, sigma0=args.sigma0,
        seed=seed, init=args.init, optimizer_options=None if args.resume else options,
    )  # fmt: skip


def _learn_with_progress(
    args: argparse.Namespace,
    console: Any,
    scenario: Any,
    controller: Any,
    out: Path,
    common: dict[str, Any],
    generations: int,
    seed: int,
) -> Any:
    """One learning run (or its resumption) behind a live progress bar."""
    from .cli_support import progress_bar
    from .learn import learn
    from .problem import Problem
    from .records import GenerationReport
    from .run_config import Keep

    progress = progress_bar(console, args.quiet)
    with progress:
        bar = progress.add_task(f"seed {seed}", total=generations, best="-", feasible="-", rate="-")

        def on_generation(report: GenerationReport) -> None:
            progress.update(
                bar,
                completed=report.generation,
                best=f"{report.best_so_far:.4f}",
                feasible=f"{report.feasible_fraction:.0%}",
                rate=f"{report.rollouts_per_s:.1f}",
            )

        if args.resume:
            execution = common["execution"]
            return learn(keep=Keep(resume=args.resume, out=out), execution=execution, callback=on_generation)
        problem = Problem.of(scenario, controller)
        return learn(problem, keep=Keep(out=out, checkpoint=args.checkpoint), callback=on_generation, **common)


def _print_learned_gain(console: Any, scenario: Any, controller_name: str, result: Any) -> None:
    """The observer gain a run learned with its profile (nothing when it learned none)."""
    import numpy as np

    from .controllers.compensated import OBSERVER_OPTION
    from .problem import Problem

    problem = Problem.of(scenario, controller_name, controller_options=result.controller_options)
    if problem.learned:
        values = problem.learned_values(np.asarray(result.params)[: problem.n_params])
        start = result.controller_options.get(OBSERVER_OPTION)
        console.print(f"learned {OBSERVER_OPTION}: {values[OBSERVER_OPTION]:.4g} 1/s (from {start:g})")


def _print_learned(
    args: argparse.Namespace, console: Any, scenario: Any, controller_name: str, result: Any, out: Path
) -> None:
    """The notes and the summary table of a finished learning run."""
    from rich.markup import escape
    from rich.table import Table

    if result.notice:
        console.print(f"note: {escape(result.notice)}")
    if not args.resume and args.init == "auto" and result.init == "random":
        console.print(
            f"note: {escape(scenario.name)} has no manual profile for {escape(controller_name)}: "
            "learned from a seeded random start (--init random)"
        )
    table = Table(title=f"softprio learn {scenario.name}" + (" (interrupted)" if result.interrupted else ""))
    for column in ("seed", "learned fitness", "feasible", "manual fitness", "gens", "rollouts", "wall [s]", "backend"):
        table.add_column(escape(column), justify="right")
    manual = "-" if result.manual_fitness is None else f"{result.manual_fitness:.4f}"
    table.add_row(
        str(result.seed),
        f"{result.fitness:.4f}",
        "yes" if result.feasible else f"no ({result.reason})",
        manual,
        str(result.generations),
        str(result.evaluations),
        f"{result.wall_time_s:.1f}",
        result.backend + ("" if result.executor in ("threads", "serial") else f" ({result.executor})"),
    )
    console.print(table)
    _print_learned_gain(console, scenario, controller_name, result)
    if result.contexts is not None:
        from .cli_contexts import print_contexts

        print_contexts(console, result.contexts)
    console.print(f"wrote {out / 'result.json'} and {out / 'rollout.npz'}")


def _learn_restarts(args, console, scenario, controller, out, common, learn_restarts) -> int:  # type: ignore[no-untyped-def]
    from rich.markup import escape
    from rich.table import Table

    from .bench.report import plus_minus
    from .records import json_text, jsonable, write_atomically

    done: list[str] = []

    def on_run(k: int, run) -> None:  # type: ignore[no-untyped-def]
        done.append(run.fitness)
        if not args.quiet:
            console.print(
                f"seed {run.seed}: fitness {run.fitness:.4f} "
                f"({'feasible' if run.feasible else 'infeasible: ' + str(run.reason)}), {run.wall_time_s:.1f} s"
            )

    from .problem import Problem

    problem = Problem.of(scenario, controller)
    result = learn_restarts(problem, restarts=args.restarts, out=out, callback=on_run, **common)
    summary = result.summary()
    table = Table(title=f"softprio learn {scenario.name} x {args.restarts} restarts ({args.optimizer})")
    for column in ("restarts", "fitness (all)", "fitness (feasible)", "feasible", "wall per run [s]", "rollouts"):
        table.add_column(escape(column), justify="right")
    table.add_row(
        str(summary["restarts"]),
        plus_minus(summary["fitness_mean"], summary["fitness_std"]),
        plus_minus(summary["feasible_fitness_mean"], summary["feasible_fitness_std"]),
        f"{summary['feasible_fraction']:.0%}",
        f"{summary['wall_time_mean_s']:.1f}",
        f"{summary['evaluations_mean']:.0f}",
    )
    console.print(table)
    out.mkdir(parents=True, exist_ok=True)
    runs = [{"folder": str(out / f"seed{r.seed}"), "interrupted": r.interrupted} for r in result.runs]
    content = {"summary": jsonable(summary), "interrupted": result.interrupted, "runs": runs}
    write_atomically(out / "restarts.json", json_text(content).encode())
    console.print(f"wrote {out}/seedK/result.json and {out / 'restarts.json'}")
    if result.interrupted:
        print("interrupted: the summary counts only the runs that completed", file=sys.stderr)
        return 130
    return 0


def _resume_defaults(resume: str) -> dict[str, Any]:
    """What ``softprio learn --resume DIR`` alone gives every option (the defaults a resumed run's
    options are checked against)."""
    parser = argparse.ArgumentParser(prog="softprio")
    sub = parser.add_subparsers(dest="command")
    add_learn_command(lambda name, text: sub.add_parser(name, help=text))
    return vars(parser.parse_args(["learn", "--resume", resume]))
