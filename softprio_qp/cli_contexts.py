"""The ``softprio`` commands' parts for contexts: ``learn --contexts`` lines and the per-context
baseline, ``evaluate --held-out``."""

from __future__ import annotations

import argparse

from .errors import SoftPrioError

#: The most context features the held-out table shows as columns.
MAX_COLUMNS = 6


def evaluate_held_out(args: argparse.Namespace, scenario, controller, params) -> int:  # type: ignore[no-untyped-def]
    """``evaluate --held-out``: one row per held-out context, and the summary."""
    import numpy as np
    from rich.markup import escape
    from rich.table import Table

    from .cli_support import console as new_console
    from .cli_support import context_mode_of
    from .contexts import space_of
    from .evaluation import evaluate_contexts
    from .problem import Problem

    space = space_of(scenario, args.context_space)
    if isinstance(params, str):
        params = scenario.manual_for(controller.name)
        if params is None:
            raise SoftPrioError(f"{scenario.name} has no manual profile for {controller.name}")
    mode = context_mode_of(args.params)
    problem = Problem.of(scenario, controller)
    evaluations = evaluate_contexts(problem, params, mode=mode, space=args.context_space)
    table = Table(title=f"{scenario.name} / {args.controller} / {args.params} on the held-out contexts ({mode})")
    shown = space.names if space.dim <= MAX_COLUMNS else ()  # a plant's dozen features do not fit
    for column in ("context", *shown, "fitness", "feasible"):
        table.add_column(escape(column), justify="right")
    for i, (c, e) in enumerate(zip(space.held_out(), evaluations)):
        ok = "yes" if e.feasible else f"no ({e.reason})"
        table.add_row(str(i), *(f"{v:+.3f}" for v in c[: len(shown)]), f"{e.fitness:.4f}", escape(ok))
    if not shown:
        where = f"space_of(scenario, {args.context_space!r}).held_out()"
        table.caption = f"context i: row i of {where} ({space.dim} features)"
    console = new_console()
    console.print(table)
    fitness = np.array([e.fitness for e in evaluations])
    console.print(
        f"held-out: feasible on {sum(e.feasible for e in evaluations)}/{len(evaluations)}, "
        f"mean fitness {fitness.mean():.4f} (infeasible = -1)"
    )
    return 0


def print_contexts(console, contexts: dict) -> None:  # type: ignore[no-untyped-def, type-arg]
    """The training and held-out lines of a run over contexts."""
    import numpy as np

    training, held = np.asarray(contexts["fitness"]), contexts["held_out"]
    held_fitness = np.asarray(held["fitness"])
    how = contexts["aggregate"] + (f" {contexts['level']:.0%}" if contexts["aggregate"] == "cvar" else "")
    k = len(training)
    console.print(f"fitness columns: the {how} over {k} training contexts; rollouts: candidates, each run on all {k}")
    console.print(
        f"{contexts['mode']} profile on its {k} training contexts: feasible on {sum(contexts['feasible'])}/{k}, "
        f"mean fitness {training.mean():.4f}"
    )
    console.print(
        f"held-out ({len(held_fitness)} contexts, never drawn while learning): feasible on "
        f"{sum(held['feasible'])}/{len(held_fitness)}, mean fitness {held_fitness.mean():.4f}"
    )


def learn_per_context_command(args, console, scenario, controller, out, common) -> int:  # type: ignore[no-untyped-def]
    """``--context-mode per-context``: one ordinary run on each of the first K held-out contexts."""
    import numpy as np
    from rich.markup import escape
    from rich.table import Table

    from .contexts import space_of
    from .records import json_text, write_atomically
    from .restarts import learn_per_context

    space = space_of(scenario, args.context_space)
    held = space.held_out()
    if args.contexts > len(held):
        raise SoftPrioError(f"--contexts {args.contexts}: {scenario.name} has {len(held)} held-out contexts")
    contexts = held[: args.contexts]
    from .problem import Problem

    results = learn_per_context(Problem.of(scenario, controller), contexts, out=out, space=args.context_space, **common)
    table = Table(title=f"softprio learn {scenario.name}: one run per held-out context")
    for column in ("context", *space.names, "fitness", "feasible", "wall [s]"):
        table.add_column(escape(column), justify="right")
    for i, (c, r) in enumerate(zip(contexts, results)):
        table.add_row(
            str(i), *(f"{v:+.3f}" for v in c), f"{r.fitness:.4f}", "yes" if r.feasible else f"no ({r.reason})",
            f"{r.wall_time_s:.1f}",
        )  # fmt: skip
    console.print(table)
    fitness = np.array([r.fitness for r in results])
    summary = {
        "contexts": contexts.tolist(), "fitness": fitness.tolist(), "feasible": [r.feasible for r in results],
        "mean_fitness": float(fitness.mean()), "wall_s": float(sum(r.wall_time_s for r in results)),
    }  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    write_atomically(out / "per-context.json", json_text(summary).encode())
    console.print(
        f"feasible on {sum(summary['feasible'])}/{len(results)}, mean fitness {summary['mean_fitness']:.4f}; "
        f"wrote {out}/context-I/result.json and {out / 'per-context.json'}"
    )
    return 0


def add_context_arguments(p_learn: argparse.ArgumentParser) -> None:
    """``learn``'s options for contexts."""
    p_learn.add_argument(
        "--contexts",
        type=int,
        metavar="K",
        help="learn over K contexts of the scenario (goals, obstacle poses), drawn with --seed, and "
        "score the result on its held-out contexts; with --context-mode per-context, one run on each "
        "of the first K held-out contexts",
    )
    p_learn.add_argument(
        "--context-mode",
        choices=("robust", "contextual", "per-context"),
        default="robust",
        help="one profile for all contexts (robust, default), theta0 + W c (contextual), or one run per "
        "held-out context (per-context, the baseline)",
    )
    p_learn.add_argument(
        "--context-space",
        choices=("mission", "dynamics", "both"),
        default="mission",
        help="what the contexts vary: the mission (goals, obstacles; default), the robot and its loop "
        "(dynamics: inertias, armature, friction, delay, torque noise) or both",
    )
    p_learn.add_argument(
        "--aggregate",
        choices=("mean", "worst", "cvar"),
        default="mean",
        help="fitness over the K contexts: mean (default), worst case, or CVaR at --cvar-level",
    )
    p_learn.add_argument(
        "--cvar-level", type=float, default=0.25, help="fraction of worst contexts CVaR averages (default: 0.25)"
    )
