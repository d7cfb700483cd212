"""Sample efficiency: rollouts each optimiser needs, with every controller, on jaco-wall and
kuka-table — what a user whose every rollout is a run of the real robot should pick.

For each scenario, controller and seed, the target is the best fitness of ``softprio learn
SCENARIO --controller C --generations 40 --seed K`` (CMA-ES from the manual profile, sigma 0.5,
the paper's setting). Every optimiser then starts from the manual profile, or from a random one
(``--init random``, drawn by the seed), with a budget of ``--budget`` times the rollouts CMA-ES
used; the table gives the rollouts (a gradient evaluation counts two: a forward and a backward
pass) at which its best-so-far first reached the target, how many seeds did, the best it found
and how many of its runs ended feasible. The gradient methods use the smooth effort (temperature
0.003 u_max) where the fitness has a max-norm effort (kuka-table). ``nevergrad:BO`` runs with
``uf`` from the manual start only, within ``--bo-budget`` rollouts, unbounded and in a box of +-1
around its start.
``hqp`` has no gradient rows: it picks an order per step through a step function of its
profile, so its fitness is piecewise constant in the parameters.

A second table (``--feasibility N``) counts the jaco-wall ``uf`` runs from ``N`` random starts
that end feasible after 80 generations' worth of rollouts, for ``cmaes``, ``cmaes-constrained``
and ``cmaes-1p1-constrained``.

    python benchmarks/sample_efficiency.py --workers 2 --json benchmarks/sample_efficiency.json \
        --optimizers cmaes cmaes-constrained cmaes-1p1-constrained casadi-gradient cmaes+gradient \
        cmaes-1p1-constrained+gradient
    python benchmarks/sample_efficiency.py --workers 2 --json benchmarks/sample_efficiency.json \
        --append --seeds 1 --controllers uf --inits manual --feasibility 0 \
        --optimizers nevergrad:BO "nevergrad:BO box 1"

(the second adds ``nevergrad:BO``, one seed: its Gaussian process took 4 s per candidate at 100
points on this machine under load, 7 minutes a run).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from softprio_qp import learn, scenarios
from softprio_qp.optimizers import default_popsize
from softprio_qp.run_config import Execution

CONTROLLERS = ("uf", "uf-qp", "ghc", "hqp")
OPTIMIZERS = (
    "cmaes",
    "cmaes-constrained",
    "cmaes-1p1-constrained",
    "casadi-gradient",
    "cmaes+gradient",
    "cmaes-1p1-constrained+gradient",
    "nevergrad:BO",
    "nevergrad:BO box 1",
)
GRADIENT = ("casadi-gradient", "cmaes+gradient", "cmaes-1p1-constrained+gradient")
SMOOTH_EFFORT = 0.003
#: Generations of CMA-ES before the gradient in cmaes+gradient
HYBRID_GENERATIONS = 10


def first_reach(history: list[dict[str, float]], target: float) -> int | None:
    """Rollouts at which the best-so-far first reached ``target``."""
    for entry in history:
        if entry["best_so_far"] >= target - 1e-9:
            return int(entry["evaluations"])
    return None


def settings(name: str, rollouts: int, pop: int, max_norm: bool) -> tuple[str, int, dict[str, Any]]:
    """``(optimizer, generations, options)`` of ``name`` within ``rollouts``."""
    options: dict[str, Any] = {"smooth_effort": SMOOTH_EFFORT} if name in GRADIENT and max_norm else {}
    if name.startswith("nevergrad:BO"):
        if name.endswith("box 1"):
            options["box"] = 1.0
        return "nevergrad:BO", max(1, rollouts // pop), options
    if name == "cmaes-1p1-constrained":
        return name, rollouts, options
    if name == "casadi-gradient":
        return name, rollouts // 2, options
    if name == "cmaes+gradient":
        options["population"] = HYBRID_GENERATIONS
        return name, HYBRID_GENERATIONS + (rollouts - HYBRID_GENERATIONS * pop) // 2, options
    if name == "cmaes-1p1-constrained+gradient":
        options["population"] = rollouts // 2
        return name, rollouts // 2 + rollouts // 4, options
    return name, max(1, rollouts // pop), options


def one_run(scenario: Any, controller: str, name: str, init: str, seed: int, rollouts: int, pop: int) -> dict[str, Any]:
    optimizer, generations, options = settings(name, rollouts, pop, scenario.fitness.max_norm_effort)
    kwargs: dict[str, Any] = {} if optimizer in GRADIENT or optimizer == "cmaes-1p1-constrained" else {"popsize": pop}
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = learn(
            scenario, controller, optimizer=optimizer, generations=generations, seed=seed, init=init,
            optimizer_options=options or None, **kwargs, execution=Execution(backend="casadi"),
        )  # fmt: skip
    return {"best": max([h["best_so_far"] for h in result.history] or [result.initial_fitness]),
            "feasible": bool(result.feasible), "rollouts_run": int(result.evaluations),
            "wall_s": time.perf_counter() - start, "history": result.history}  # fmt: skip


def job(scenario_name: str, controller: str, seed: int, budget: float, bo_budget: int, inits: list[str],
        names: list[str]) -> list[dict[str, Any]]:  # fmt: skip
    """Every optimiser and start of one scenario, controller and seed, against its target."""
    scenario = scenarios.make(scenario_name)
    reference = learn(scenario, controller, generations=40, seed=seed, execution=Execution(backend="casadi"))
    target = max(h["best_so_far"] for h in reference.history)
    target_reach = first_reach(reference.history, target)
    pop = reference.popsize
    rows = []
    for init in inits:
        for name in names:
            if name.startswith("nevergrad:BO") and (controller != "uf" or init != "manual"):
                continue
            if name in GRADIENT and controller == "hqp":
                continue  # its fitness is piecewise constant in the parameters: no gradient
            rollouts = int(budget * reference.evaluations)
            if name.startswith("nevergrad:BO"):
                rollouts = min(rollouts, bo_budget)  # a Gaussian process over every point so far
            run = one_run(scenario, controller, name, init, seed, rollouts, pop)
            history = run.pop("history")
            rows.append({"scenario": scenario_name, "controller": controller, "optimizer": name, "init": init,
                         "seed": seed, "target": target, "cmaes_rollouts_to_target": target_reach,
                         "rollouts_to_target": first_reach(history, target), **run})  # fmt: skip
            print(rows[-1], flush=True)
    return rows


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    table = []
    keys = sorted({(r["scenario"], r["controller"], r["init"]) for r in rows})
    for scenario, controller, init in keys:
        for name in OPTIMIZERS:
            mine = [r for r in rows if (r["scenario"], r["controller"], r["init"], r["optimizer"])
                    == (scenario, controller, init, name)]  # fmt: skip
            if not mine:
                continue
            reached = [r for r in mine if r["rollouts_to_target"] is not None]
            ratio = [r["rollouts_to_target"] / r["cmaes_rollouts_to_target"] for r in reached]
            table.append({
                "scenario": scenario, "controller": controller, "init": init, "optimizer": name,
                "reached": f"{len(reached)}/{len(mine)}",
                "median_rollouts": float(np.median([r["rollouts_to_target"] for r in reached])) if reached else None,
                "median_ratio_to_cmaes": float(np.median(ratio)) if ratio else None,
                "median_best": float(np.median([r["best"] for r in mine])),
                "feasible": f"{sum(r['feasible'] for r in mine)}/{len(mine)}",
                "median_wall_s": float(np.median([r["wall_s"] for r in mine])),
            })  # fmt: skip
    return table


FEASIBILITY_OPTIMIZERS = ("cmaes", "cmaes-constrained", "cmaes-1p1-constrained")


def feasibility(runs: int, workers: int, names: tuple[str, ...] = FEASIBILITY_OPTIMIZERS) -> list[dict[str, Any]]:
    """jaco-wall uf from ``runs`` random starts, 80 generations' worth of rollouts each."""
    scenario = scenarios.make("jaco-wall")
    pop = default_popsize(scenario.manual_for("uf").size)
    with ProcessPoolExecutor(workers) as pool:
        futures = {(n, s): pool.submit(one_run, scenario, "uf", n, "random", s, 80 * pop, pop)
                   for n in names for s in range(runs)}  # fmt: skip
        results = {key: f.result() for key, f in futures.items()}
    return [{"optimizer": n, "runs": runs, "rollouts": 80 * pop,
             "feasible": sum(results[(n, s)]["feasible"] for s in range(runs)),
             "median_best": float(np.median([results[(n, s)]["best"] for s in range(runs)]))}
            for n in names]  # fmt: skip


def markdown(table: list[dict[str, Any]]) -> str:
    """The table as Markdown (for the docs), one row per scenario, controller, start and optimiser."""
    lines = ["| scenario | controller | start | optimiser | reached | rollouts to target | vs `cmaes` | best (median) "
             "| feasible |", "|---|---|---|---|:---:|---:|---:|---:|:---:|"]  # fmt: skip
    for t in table:
        med, ratio = t["median_rollouts"], t["median_ratio_to_cmaes"]
        lines.append(f"| {t['scenario']} | `{t['controller']}` | {t['init']} | `{t['optimizer']}` | {t['reached']} | "
                     f"{'-' if med is None else f'{med:.0f}'} | {'-' if ratio is None else f'{ratio:.2f}'} | "
                     f"{t['median_best']:.4f} | {t['feasible']} |")  # fmt: skip
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--budget", type=float, default=1.0, help="budget as a multiple of CMA-ES's rollouts")
    parser.add_argument("--bo-budget", type=int, default=100, help="most rollouts nevergrad:BO gets")
    parser.add_argument("--scenarios", nargs="+", default=["jaco-wall", "kuka-table"])
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    parser.add_argument("--optimizers", nargs="+", default=list(OPTIMIZERS))
    parser.add_argument("--inits", nargs="+", default=["manual", "random"])
    parser.add_argument("--feasibility", type=int, default=20, help="random-start runs of the feasibility table")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--append", action="store_true", help="add these runs to those of --json (same settings)")
    parser.add_argument("--markdown", type=Path, help="print the table of this JSON record as Markdown, run nothing")
    args = parser.parse_args()
    if args.markdown:
        print(markdown(json.loads(args.markdown.read_text())["table"]))
        return
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(job, s, c, k, args.budget, args.bo_budget, args.inits, args.optimizers)
                   for s in args.scenarios for c in args.controllers for k in range(args.seeds)]  # fmt: skip
        rows = [r for f in futures for r in f.result()]
    feasible = feasibility(args.feasibility, args.workers) if args.feasibility else []
    wall = time.perf_counter() - start
    invocations = [{k: str(v) for k, v in vars(args).items()}]
    if args.append and args.json and args.json.is_file():
        before = json.loads(args.json.read_text())
        rows, feasible = before["runs"] + rows, before["feasibility"] + feasible
        wall += before["wall_s"]
        invocations = before["args"] + invocations
    table = summarise(rows)
    print(f"{'scenario':11s} {'ctrl':6s} {'init':7s} {'optimizer':31s} {'reached':>7s} {'rollouts':>8s} {'ratio':>6s} "
          f"{'best':>8s} {'feasible':>8s}")  # fmt: skip
    for t in table:
        med, ratio = t["median_rollouts"], t["median_ratio_to_cmaes"]
        print(f"{t['scenario']:11s} {t['controller']:6s} {t['init']:7s} {t['optimizer']:31s} {t['reached']:>7s} "
              f"{'-' if med is None else f'{med:.0f}':>8s} {'-' if ratio is None else f'{ratio:.2f}':>6s} "
              f"{t['median_best']:8.4f} {t['feasible']:>8s}")  # fmt: skip
    for f in feasible:
        print(f"jaco-wall uf random starts: {f['optimizer']:22s} feasible {f['feasible']}/{f['runs']}")
    if args.json:
        record = {"args": invocations, "wall_s": wall,
                  "table": table, "feasibility": feasible, "runs": rows}  # fmt: skip
        args.json.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
