"""The ``softprio`` command: list, evaluate, learn, bench, plot, replay and export.

Every bad input ends with a one-line ``error: ...`` message and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from .cli_checks import check_learn_options, check_resume_options
from .cli_contexts import add_context_arguments
from .cli_export import add_export_command
from .cli_figures import add_figure_commands
from .errors import SoftPrioError

# Everything heavy (NumPy, Pinocchio, CasADi, the registries) is imported by the command that
# needs it, so `softprio --help` and argument errors answer at once.


def cmd_list(args: argparse.Namespace) -> int:
    """Print the registered robots, scenarios, controllers, optimisers and bench suites."""
    from rich.table import Table

    from . import controllers, optimizers, robots, scenarios
    from .bench import suite_names as bench_suite_names
    from .cli_support import console as new_console
    from .cli_support import scenario_table

    table = Table(title="softprio_qp registry", show_lines=False)
    table.add_column("kind")
    table.add_column("names")
    table.add_row("robots", ", ".join(robots.names()))
    table.add_row("scenarios", ", ".join(scenarios.names()))
    table.add_row("controllers", ", ".join(controllers.names()))
    table.add_row("optimizers", ", ".join(optimizers.names()))
    table.add_row("bench suites", ", ".join(bench_suite_names()))
    console = new_console()
    console.print(table)
    console.print(scenario_table())
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Run one rollout and print its fitness, feasibility and margins."""
    from rich.markup import escape
    from rich.table import Table

    from . import scenarios
    from .cli_support import console as new_console
    from .cli_support import controller_options, load_params, make_controller
    from .rollout import RolloutEngine

    if args.out:  # checked before the rollout: a learn run's rollout.npz is not replaced silently
        from .outputs import check_file

        check_file(args.out, "--out", overwrite=args.overwrite)
    scenario = scenarios.make(args.scenario)
    controller = make_controller(scenario, args.controller, controller_options(args))
    params = load_params(args.params)
    if args.held_out:
        from .cli_contexts import evaluate_held_out

        return evaluate_held_out(args, scenario, controller, params)
    if not isinstance(params, str):  # a run over contexts: its nominal profile (or its own variant)
        from .cli_support import contexts_record
        from .contexts import replayed_problem

        scenario, params = replayed_problem(scenario, params, contexts_record(args.params), args.params)
    engine = RolloutEngine(scenario, controller)
    result = engine.run(params, detail=True)
    table = Table(title=f"{scenario.name} / {args.controller} / params: {args.params}")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("fitness", f"{result.fitness:.4f}")
    table.add_row("raw fitness", f"{result.raw_fitness:.4f}")
    table.add_row("feasible", str(result.feasible))
    table.add_row("reason", result.reason or "-")
    if result.message:
        table.add_row("detail", result.message)
    table.add_row("steps", f"{result.steps} / {scenario.n_steps}")
    final = result.task_errors[-1] if len(result.task_errors) else []
    for task, err in zip(scenario.tasks, final):
        table.add_row(f"final error, {task.name}", f"{err:.4f}")
    units = {"collision": "m", "joint-limit": "rad", "torque-limit": "N.m", "velocity-limit": "rad/s"}
    for name, value in result.margins.items():
        enforced = "" if name in scenario.constraints else " (not enforced)"
        table.add_row(escape(f"worst margin, {name} [{units[name]}]{enforced}"), f"{value:.4f}")
    new_console().print(table)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        result.save(args.out)
    return 0


def cmd_learn(args: argparse.Namespace) -> int:
    """Learn the priorities with a live progress bar and a summary table."""
    from rich.markup import escape
    from rich.table import Table

    from . import optimizers, scenarios
    from .cli_support import check_out, controller_options, key_values, make_controller, progress_bar
    from .cli_support import console as new_console
    from .learn import learn, load_checkpoint
    from .outputs import owned_by
    from .records import GenerationReport
    from .restarts import learn_restarts

    check_learn_options(args)
    if args.resume:
        state = load_checkpoint(args.resume)
        config = state.config
        check_resume_options(args, config, vars(build_parser().parse_args(["learn", "--resume", args.resume])))
        scenario, controller_name, controller = config.scenario, config.controller_name, config.controller
        generations, seed = config.generations, config.seed
        out = Path(args.out) if args.out else Path(state.out or args.resume)  # where the run wrote
        # the checkpoint's out is data: written only if it is new, empty or this run's own
        check_out(out, "result.json", args.overwrite, own=owned_by(out, args.resume))
    else:
        if not args.scenario:
            raise SoftPrioError("learn needs a SCENARIO (or --resume DIR)")
        scenario = scenarios.make(args.scenario)
        controller_name = args.controller
        controller = make_controller(scenario, args.controller, controller_options(args))
        optimizers.resolve(args.optimizer)  # fail early, with the valid names
        generations, seed = args.generations, args.seed
        out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{args.controller}-seed{seed}"
        check_out(out, "restarts.json" if args.restarts > 1 else "result.json", args.overwrite)
    console = new_console()
    common = {
        "workers": args.workers,
        "backend": args.backend,
        "executor": args.executor,
        "scheduler": args.scheduler,
    }
    if args.optimizer_option and not args.resume:  # refused with --resume (check_resume_options)
        common["optimizer_options"] = key_values(args.optimizer_option, "--optimizer-option")
    if args.contexts is None and args.context_mode != "robust":
        raise SoftPrioError("--context-mode needs --contexts K")
    if args.contexts is not None and not args.resume:
        if args.context_mode == "per-context":
            if args.restarts > 1 or args.checkpoint:
                raise SoftPrioError("--context-mode per-context cannot be combined with --restarts or --checkpoint")
            from .cli_contexts import learn_per_context_command

            return learn_per_context_command(args, console, scenario, controller, out, common)
        from .contexts import ContextLearning

        common["contexts"] = ContextLearning(args.contexts, args.context_mode, args.aggregate, args.cvar_level)
    if args.restarts > 1:
        if args.resume or args.checkpoint:
            raise SoftPrioError("--restarts cannot be combined with --checkpoint or --resume")
        return _learn_restarts(args, console, scenario, controller, out, common, learn_restarts)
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
            result = learn(resume=args.resume, callback=on_generation, out=out, **common)
        else:
            result = learn(
                scenario,
                controller,
                optimizer=args.optimizer,
                generations=generations,
                popsize=args.popsize,
                sigma0=args.sigma0,
                seed=seed,
                init=args.init,
                callback=on_generation,
                out=out,
                checkpoint=args.checkpoint,
                **common,
            )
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
    if result.contexts is not None:
        from .cli_contexts import print_contexts

        print_contexts(console, result.contexts)
    console.print(f"wrote {out / 'result.json'} and {out / 'rollout.npz'}")
    del controller_name
    return 130 if result.interrupted else 0


def _learn_restarts(args, console, scenario, controller, out, common, learn_restarts) -> int:  # type: ignore[no-untyped-def]
    from rich.markup import escape
    from rich.table import Table

    from .bench.report import plus_minus
    from .records import jsonable, write_atomically

    done: list[str] = []

    def on_run(k: int, run) -> None:  # type: ignore[no-untyped-def]
        done.append(run.fitness)
        if not args.quiet:
            console.print(
                f"seed {run.seed}: fitness {run.fitness:.4f} "
                f"({'feasible' if run.feasible else 'infeasible: ' + str(run.reason)}), {run.wall_time_s:.1f} s"
            )

    result = learn_restarts(
        scenario,
        controller,
        restarts=args.restarts,
        seed=args.seed,
        out=out,
        callback=on_run,
        optimizer=args.optimizer,
        generations=args.generations,
        popsize=args.popsize,
        sigma0=args.sigma0,
        init=args.init,
        **common,
    )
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
    write_atomically(out / "restarts.json", (json.dumps(content, indent=2) + "\n").encode())
    console.print(f"wrote {out}/seedK/result.json and {out / 'restarts.json'}")
    if result.interrupted:
        print("interrupted: the summary counts only the runs that completed", file=sys.stderr)
        return 130
    return 0


def _figures(name: str):  # type: ignore[no-untyped-def]
    """The command ``name`` of :mod:`softprio_qp.cli_figures`, imported when it runs."""

    def run(args: argparse.Namespace) -> int:
        from . import cli_figures

        return int(getattr(cli_figures, name)(args))

    run.__name__ = name
    return run


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``softprio``."""
    parser = argparse.ArgumentParser(
        prog="softprio",
        description="Learn soft task priorities of multi-task robot controllers (Modugno et al. 2016).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, text: str) -> argparse.ArgumentParser:
        """A subcommand whose ``--help`` opens with the same sentence ``softprio --help`` lists."""
        return sub.add_parser(name, help=text, description=text[0].upper() + text[1:] + ".")

    p_list = command("list", "list robots, scenarios, controllers and optimisers")
    p_list.set_defaults(func=cmd_list)

    def controller_arguments(p: argparse.ArgumentParser) -> None:
        p.add_argument("--controller", default="uf", help="controller name (default: uf)")
        p.add_argument(
            "--option",
            action="append",
            metavar="KEY=VALUE",
            help="controller option overriding the scenario's tuned value, e.g. --option lam=1000 (repeatable)",
        )

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("scenario", help="scenario name (see 'softprio list')")
        controller_arguments(p)

    p_eval = command("evaluate", "run one rollout and print fitness and margins")
    common(p_eval)
    p_eval.add_argument(
        "--params", default="manual", help="'manual' (default) or a result.json / .json list / .npy file"
    )
    p_eval.add_argument("--out", help="write the rollout to this .npz file")
    p_eval.add_argument("--overwrite", action="store_true", help="replace the --out file if it exists")
    p_eval.add_argument(
        "--held-out",
        action="store_true",
        help="score the parameters on the scenario's held-out contexts (a contextual result.json as such)",
    )
    p_eval.set_defaults(func=cmd_evaluate)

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
    p_learn.add_argument("--restarts", type=int, default=1, help="run this many seeds from --seed on (default: 1)")
    add_context_arguments(p_learn)
    p_learn.add_argument("--out", help="output folder (default: runs/SCENARIO-CONTROLLER-seedK)")
    p_learn.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p_learn.add_argument("--oversubscribe", action="store_true", help="allow more --workers than cores")
    p_learn.add_argument("--quiet", action="store_true", help="no progress bar")
    p_learn.set_defaults(func=cmd_learn)

    p_bench = command("bench", "benchmark controllers: restarts of a suite, a table, a baseline check")
    p_bench.add_argument("suite", help="a built-in suite (see 'softprio list') or a suite JSON file")
    p_bench.add_argument("--restarts", type=int, default=None, help="seeds per entry (default: the suite's)")
    p_bench.add_argument("--generations", type=int, default=None, help="generations per run (default: the suite's)")
    p_bench.add_argument("--seed", type=int, default=0, help="first seed (default: 0)")
    p_bench.add_argument("--workers", type=int, default=1, help="learning runs in parallel, one per process")
    p_bench.add_argument(
        "--backend", choices=("auto", "casadi", "numpy"), default="auto", help="rollout backend of the runs"
    )
    p_bench.add_argument(
        "--option", action="append", metavar="KEY=VALUE", help="controller option applied to every entry (repeatable)"
    )
    p_bench.add_argument("--out", help="output folder (default: runs/bench-SUITE)")
    p_bench.add_argument("--overwrite", action="store_true", help="replace a bench already in --out")
    p_bench.add_argument("--oversubscribe", action="store_true", help="allow more --workers than cores")
    p_bench.add_argument("--check", metavar="BASELINE.json", help="compare with a baseline; exit 1 on regression")
    p_bench.add_argument("--save-baseline", metavar="FILE", help="also write the results as a baseline file")
    p_bench.add_argument("--quiet", action="store_true", help="no line per finished run")
    p_bench.add_argument("--missions", metavar="NAME[,NAME...]", help="run only the suite's entries on these scenarios")
    p_bench.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the restarts on the workers of this Dask scheduler (tcp://host:8786) instead of --workers processes",
    )
    p_bench.add_argument(
        "--no-replay",
        action="store_true",
        help="skip the pybullet replay of every run's profile (the 'pybullet feasible' column)",
    )
    p_bench.set_defaults(func=_figures("cmd_bench"))

    add_figure_commands(command)
    add_export_command(command)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, handled like Ctrl-C: the run ends with the best found so far (exit 143,
    or 129 for SIGHUP)."""


_TERMINATED: list[int | None] = [None]


def _terminate(signum: int, frame: object) -> None:
    _TERMINATED[0] = signum
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``softprio`` console script.

    Exit codes: 0 done, 1 a regression found by ``bench --check``, 2 bad input (or a file that
    cannot be written), 130 interrupted by Ctrl-C, 143 by SIGTERM, 129 by SIGHUP (the best result
    so far is written in all three cases); anything else is a bug. A closed stdout pipe
    (``| head``) does not end a run: it goes on silently (:mod:`softprio_qp.terminal`).
    """
    from .terminal import protect_streams

    protect_streams()
    parser = build_parser()
    args = parser.parse_args(argv)
    _TERMINATED[0] = None
    previous = {signum: signal.signal(signum, _terminate) for signum in (signal.SIGTERM, signal.SIGHUP)}
    try:
        code = _run(args)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    ended = _TERMINATED[0]
    return 128 + int(ended) if ended is not None and code == 130 else code


def _run(args: argparse.Namespace) -> int:
    try:
        if getattr(args, "workers", 1) < 1:
            raise SoftPrioError("--workers must be >= 1")
        cores = os.cpu_count() or 1
        if getattr(args, "workers", 1) > cores:
            if not getattr(args, "oversubscribe", False):
                print(f"note: --workers {args.workers} capped at the {cores} cores (--oversubscribe keeps it)")
                args.workers = cores
            else:
                print(f"warning: {args.workers} workers on {cores} cores: they compete for them", file=sys.stderr)
        restarts = getattr(args, "restarts", 1)
        if restarts is not None and restarts < 1:
            raise SoftPrioError("--restarts must be >= 1")
        if (getattr(args, "generations", 0) or 0) < 0:
            raise SoftPrioError("--generations must be >= 0")
        return int(args.func(args))
    except SoftPrioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file that cannot be written (a full disk, a read-only folder)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
