"""The ``softprio`` command: list, evaluate, learn, bench, plot, replay, export and check-robot.

Every bad input ends with a one-line ``error: ...`` message and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from .cli_export import add_export_command
from .cli_figures import add_figure_commands
from .cli_learn import Command, add_learn_command, controller_arguments
from .cli_robot import add_check_robot_command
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
    from .cli_support import check_learned_gain, controller_options, load_params, make_controller
    from .cli_support import console as new_console
    from .problem import Problem
    from .rollout import RolloutEngine

    if args.out:  # checked before the rollout: a learn run's rollout.npz is not replaced silently
        from .outputs import check_file

        check_file(args.out, "--out", overwrite=args.overwrite)
    if args.context_space != "mission" and not args.held_out:
        raise SoftPrioError("--context-space applies to --held-out: give --held-out")
    scenario = scenarios.make(args.scenario)
    controller = make_controller(scenario, args.controller, controller_options(args))
    params = load_params(args.params)
    check_learned_gain(args.params, controller_options(args))
    if args.held_out:
        from .cli_contexts import evaluate_held_out

        return evaluate_held_out(args, scenario, controller, params)
    if not isinstance(params, str):  # a run over contexts: its nominal profile (or its own variant)
        from .cli_support import contexts_record
        from .contexts import replayed_problem

        scenario, params = replayed_problem(scenario, params, contexts_record(args.params), args.params)
    engine = RolloutEngine(Problem.of(scenario, controller))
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
    from .sphere_groups import EXACT_BELOW

    grouped = engine.limits.grouped  # a fitted cover: margins from 5 cm up are bounds
    for name, value in result.margins.items():
        enforced = "" if name in scenario.constraints else " (not enforced)"
        bound = ">= " if name == "collision" and grouped and value >= EXACT_BELOW else ""
        table.add_row(escape(f"worst margin, {name} [{units[name]}]{enforced}"), f"{bound}{value:.4f}")
    new_console().print(table)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        result.save(args.out)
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
        return sub.add_parser(name, help=text, description=text[0].upper() + text[1:] + ".")

    command("list", "list robots, scenarios, controllers and optimisers").set_defaults(func=cmd_list)
    _add_evaluate(command)
    add_learn_command(command)
    _add_bench(command)
    add_figure_commands(command)
    add_export_command(command)
    add_check_robot_command(command)
    return parser


def _add_evaluate(command: Command) -> None:
    p_eval = command("evaluate", "run one rollout and print fitness and margins")
    p_eval.add_argument("scenario", help="scenario name (see 'softprio list')")
    controller_arguments(p_eval)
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
    p_eval.add_argument(
        "--context-space",
        choices=("mission", "dynamics", "both"),
        default="mission",
        help="with --held-out: the held-out missions (default), robots (dynamics) or both",
    )
    p_eval.set_defaults(func=cmd_evaluate)


def _add_bench(command: Command) -> None:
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
    p_bench.add_argument(
        "--replay-sims",
        default="pybullet",
        metavar="SIM[,SIM]",
        help="the simulators every run's profile is replayed in: pybullet (default), or pybullet,mujoco "
        "for the 'reached in MuJoCo' and 'MuJoCo path RMS' columns too",
    )
    p_bench.set_defaults(func=_figures("cmd_bench"))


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
