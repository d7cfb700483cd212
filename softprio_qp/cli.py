"""The ``softprio`` command: list, evaluate, learn, bench, plot and replay.

Every bad input ends with a one-line ``error: ...`` message and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from . import controllers, optimizers, robots, scenarios
from .bench import suite_names as bench_suite_names
from .bench.report import plus_minus
from .cli_support import console as new_console
from .cli_support import controller_options, load_params, make_controller, progress_bar
from .errors import SoftPrioError
from .replay import REPLAY_SUBSTEPS


def cmd_list(args: argparse.Namespace) -> int:
    """Print the registered robots, scenarios, controllers, optimisers and bench suites."""
    from rich.table import Table

    table = Table(title="softprio_qp registry", show_lines=False)
    table.add_column("kind")
    table.add_column("names")
    table.add_row("robots", ", ".join(robots.names()))
    table.add_row("scenarios", ", ".join(scenarios.names()))
    table.add_row("controllers", ", ".join(controllers.names()))
    table.add_row("optimizers", ", ".join(optimizers.names()))
    table.add_row("bench suites", ", ".join(bench_suite_names()))
    new_console().print(table)
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Run one rollout and print its fitness, feasibility and margins."""
    from rich.markup import escape
    from rich.table import Table

    from .rollout import RolloutEngine

    scenario = scenarios.make(args.scenario)
    controller = make_controller(scenario, args.controller, controller_options(args))
    engine = RolloutEngine(scenario, controller)
    params = load_params(args.params)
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

    from .learn import learn, load_checkpoint
    from .records import GenerationReport
    from .restarts import learn_restarts

    if args.resume:
        state = load_checkpoint(args.resume)
        config = state.config
        scenario, controller_name, controller = config.scenario, config.controller_name, config.controller
        generations, seed = config.generations, config.seed
        out = Path(args.out) if args.out else Path(state.out or args.resume)  # where the run wrote
    else:
        if not args.scenario:
            raise SoftPrioError("learn needs a SCENARIO (or --resume DIR)")
        scenario = scenarios.make(args.scenario)
        controller_name = args.controller
        controller = make_controller(scenario, args.controller, controller_options(args))
        optimizers.resolve(args.optimizer)  # fail early, with the valid names
        generations, seed = args.generations, args.seed
        out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{args.controller}-seed{seed}"
    console = new_console()
    common = {
        "workers": args.workers,
        "backend": args.backend,
        "executor": args.executor,
        "scheduler": args.scheduler,
    }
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
        result.backend,
    )
    console.print(table)
    console.print(f"wrote {out / 'result.json'} and {out / 'rollout.npz'}")
    del controller_name
    return 130 if result.interrupted else 0


def _learn_restarts(args, console, scenario, controller, out, common, learn_restarts) -> int:  # type: ignore[no-untyped-def]
    from rich.markup import escape
    from rich.table import Table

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
    (out / "restarts.json").write_text(
        json.dumps({"summary": summary, "runs": [str(out / f"seed{r.seed}") for r in result.runs]}, indent=2) + "\n"
    )
    console.print(f"wrote {out}/seedK/result.json and {out / 'restarts.json'}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Run a benchmark suite, print and write its table; with ``--check``, compare to a baseline."""
    from rich.markup import escape

    from . import bench
    from .bench import baseline as baseline_check

    suite = bench.get_suite(args.suite)
    baseline = bench.BenchResult.load(args.check) if args.check else None
    restarts, generations = args.restarts, args.generations
    if baseline is not None:  # a check reruns the baseline's configuration unless told otherwise
        restarts = baseline.restarts if restarts is None else restarts
        generations = baseline.generations if generations is None else generations
    console = new_console()
    out = Path(args.out) if args.out else Path("runs") / f"bench-{suite.name}"

    def on_run(done: int, total: int, entry: bench.Entry, record: dict) -> None:  # type: ignore[type-arg]
        if not args.quiet:
            state = "feasible" if record["feasible"] else f"infeasible ({record['reason']})"
            console.print(
                escape(
                    f"[{done:>3}/{total}] {entry.key} seed {record['seed']}: fitness {record['fitness']:.4f}, "
                    f"{state}, {record['wall_time_s']:.1f} s"
                )
            )

    result = bench.run(
        suite,
        restarts,
        generations,
        seed=args.seed,
        workers=args.workers,
        backend=args.backend,
        controller_options=controller_options(args),
        out=out,
        progress=on_run,
    )
    print(result.markdown(), end="")
    console.print(f"wrote {out / 'table.md'}, {out / 'table.csv'} and {out / 'results.json'}")
    if args.save_baseline:
        path = Path(args.save_baseline)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
        console.print(f"wrote baseline {path}")
    if baseline is not None:
        diffs = baseline_check.check(result, baseline)
        failed = [d for d in diffs if not d.ok]
        print(baseline_check.diff_table(diffs))
        if failed:
            print(f"regression: {len(failed)} of {len(diffs)} checks failed against {args.check}", file=sys.stderr)
            return 1
        print(f"no regression against {args.check} ({len(diffs)} checks)")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """Write the PNGs of a learning run or a benchmark folder."""
    from .plots import write_plots

    paths = write_plots(args.folder, args.out)
    print(f"wrote {len(paths)} figures: " + ", ".join(str(p) for p in paths))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """Replay a learned profile in pybullet beside Pinocchio and compare."""
    from rich.markup import escape
    from rich.table import Table

    from .replay import replay_run

    if args.sim != "pybullet":
        raise SoftPrioError(f"--sim must be 'pybullet', got {args.sim!r}")
    report = replay_run(args.folder, substeps=args.substeps, render=args.render)
    ref, rep = report.reference, report.replay
    table = Table(title=escape(f"replay of {args.folder}: Pinocchio vs pybullet"))
    table.add_column("quantity")
    table.add_column("Pinocchio", justify="right")
    table.add_column("pybullet", justify="right")
    table.add_row("fitness", f"{ref.fitness:.4f}", f"{rep.fitness:.4f}")
    table.add_row("feasible", str(ref.feasible), str(rep.feasible))
    table.add_row("reason", ref.reason or "-", rep.reason or "-")
    table.add_row(
        escape("collision (sphere cover), worst margin [m]"),
        f"{ref.margins['collision']:.4f}",
        f"{rep.margins['collision']:.4f}",
    )
    for name, value in report.mesh_distance_m.items():
        shown = f">= {report.query_distance_m:.4f}" if value >= report.query_distance_m else f"{value:.4f}"
        table.add_row(escape(f"link meshes to {name}, closest [m] (pybullet)"), "-", shown)
    contact = report.mesh_contact_time_s
    table.add_row("mesh contact (pybullet)", "-", "none" if contact is None else f"at {contact:.2f} s")
    table.add_row(
        escape("end-effector path difference, RMS / max [m]"), "", f"{report.path_rms_m:.4f} / {report.path_max_m:.4f}"
    )
    new_console().print(table)
    out = Path(args.folder) / "replay.json"
    from .records import jsonable

    out.write_text(json.dumps(jsonable(report.to_dict()), indent=2) + "\n")
    print(f"wrote {out}" + (f" and {args.render}" if args.render else ""))
    return 0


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
    p_eval.set_defaults(func=cmd_evaluate)

    p_learn = command("learn", "learn the priority profiles with an optimiser")
    p_learn.add_argument("scenario", nargs="?", help="scenario name (see 'softprio list'); omit with --resume")
    controller_arguments(p_learn)
    p_learn.add_argument(
        "--optimizer",
        default="cmaes",
        help="optimiser: cmaes (default), cmaes-constrained, casadi-gradient, nevergrad:<Name>, ...",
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
        help="rollouts: compiled CasADi (uf) or numpy/Pinocchio; auto picks casadi when it can (default)",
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
    p_learn.add_argument("--out", help="output folder (default: runs/SCENARIO-CONTROLLER-seedK)")
    p_learn.add_argument("--quiet", action="store_true", help="no progress bar")
    p_learn.set_defaults(func=cmd_learn)

    p_bench = command("bench", "benchmark controllers: restarts of a suite, a table, a baseline check")
    p_bench.add_argument("suite", help="a built-in suite (" + ", ".join(bench_suite_names()) + ") or a suite JSON file")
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
    p_bench.add_argument("--check", metavar="BASELINE.json", help="compare with a baseline; exit 1 on regression")
    p_bench.add_argument("--save-baseline", metavar="FILE", help="also write the results as a baseline file")
    p_bench.add_argument("--quiet", action="store_true", help="no line per finished run")
    p_bench.set_defaults(func=cmd_bench)

    p_plot = command("plot", "PNG figures of a learning run (Fig. 5 panels) or of a bench folder")
    p_plot.add_argument("folder", help="a 'softprio learn' or 'softprio bench' output folder")
    p_plot.add_argument("--out", help="folder for the PNGs (default: the input folder)")
    p_plot.set_defaults(func=cmd_plot)

    p_replay = command("replay", "replay a learned profile in pybullet and compare with Pinocchio")
    p_replay.add_argument("folder", help="a 'softprio learn' output folder")
    p_replay.add_argument("--sim", default="pybullet", help="validation simulator (pybullet)")
    p_replay.add_argument(
        "--substeps",
        type=int,
        default=REPLAY_SUBSTEPS,
        help=f"pybullet steps per control period (default: {REPLAY_SUBSTEPS})",
    )
    p_replay.add_argument("--render", metavar="FILE.gif|FILE.png", help="draw frames offscreen (TinyRenderer)")
    p_replay.set_defaults(func=cmd_replay)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: the run ends with the best found so far (exit 143)."""


_TERMINATED = [False]


def _terminate(signum: int, frame: object) -> None:
    _TERMINATED[0] = True
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``softprio`` console script.

    Exit codes: 0 done, 1 a regression found by ``bench --check``, 2 bad input (or a file that
    cannot be written), 130 interrupted by Ctrl-C, 143 by SIGTERM (the best result so far is
    written in both cases); anything else is a bug.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    _TERMINATED[0] = False
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        code = _run(args)
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 143 if _TERMINATED[0] and code == 130 else code


def _run(args: argparse.Namespace) -> int:
    try:
        if getattr(args, "workers", 1) < 1:
            raise SoftPrioError("--workers must be >= 1")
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
