"""Sample efficiency: rollouts each optimiser needs to reach the fitness ``cmaes`` ends 40
generations with, on jaco-wall and kuka-table — what a user whose every rollout is a run of the
real robot should pick.

For each scenario and seed, the target is the best fitness of ``softprio learn SCENARIO
--generations 40 --seed K`` (CMA-ES from the manual profile, sigma 0.5). Every optimiser then
starts from the same manual profile with the same seed and a budget of ``--budget`` times the
rollouts CMA-ES used; the table gives the rollouts (a gradient evaluation counts two: a forward
and a backward pass) and the wall time at which its best-so-far first reached the target, or
"not reached" with the best it found.

    python benchmarks/sample_efficiency.py --json benchmarks/sample_efficiency.json
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

from softprio_qp import learn, scenarios

OPTIMIZERS = ("cmaes", "cmaes-constrained", "casadi-gradient", "nevergrad:BO")


def first_reach(history: list[dict[str, float]], target: float) -> tuple[int | None, float | None]:
    """Rollouts and wall time at which the best-so-far first reached ``target``."""
    for entry in history:
        if entry["best_so_far"] >= target - 1e-9:
            return int(entry["evaluations"]), float(entry["elapsed_s"])
    return None, None


def run(scenario_name: str, seed: int, budget: float, bo_budget: int) -> list[dict[str, object]]:
    scenario = scenarios.make(scenario_name)
    reference = learn(scenario, "uf", generations=40, seed=seed)
    target = max(h["best_so_far"] for h in reference.history)
    rows = []
    for name in OPTIMIZERS:
        pop = reference.popsize
        rollouts = int(budget * reference.evaluations)
        if name == "nevergrad:BO":
            rollouts = min(rollouts, bo_budget)  # a Gaussian process over every point so far
        generations = max(1, rollouts // (2 if name == "casadi-gradient" else pop))
        kwargs = {} if name == "casadi-gradient" else {"popsize": pop}
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = learn(scenario, "uf", optimizer=name, generations=generations, seed=seed, **kwargs)
        wall = time.perf_counter() - start
        reach, reach_s = first_reach(result.history, target)
        best = max([h["best_so_far"] for h in result.history] or [result.initial_fitness])
        rows.append(
            {
                "scenario": scenario_name,
                "seed": seed,
                "optimizer": name,
                "target": target,
                "rollouts_to_target": reach,
                "wall_s_to_target": reach_s,
                "best": best,
                "rollouts_run": result.evaluations,
                "wall_s": wall,
            }  # fmt: skip
        )
        print(rows[-1], flush=True)
    return rows


def summarise(rows: list[dict[str, object]]) -> list[dict[str, object]]:
    table = []
    for scenario in sorted({r["scenario"] for r in rows}):
        for name in OPTIMIZERS:
            mine = [r for r in rows if r["scenario"] == scenario and r["optimizer"] == name]
            reached = [r for r in mine if r["rollouts_to_target"] is not None]

            def median(key: str, runs: list[dict[str, object]]) -> float | None:
                return float(np.median([r[key] for r in runs])) if runs else None

            table.append(
                {
                    "scenario": scenario,
                    "optimizer": name,
                    "reached": f"{len(reached)}/{len(mine)}",
                    "median_rollouts": median("rollouts_to_target", reached),
                    "median_wall_s": median("wall_s_to_target", reached),
                    "median_best": median("best", mine),
                    "median_target": median("target", mine),
                }  # fmt: skip
            )
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--budget", type=float, default=2.0, help="budget as a multiple of CMA-ES's rollouts")
    parser.add_argument("--bo-budget", type=int, default=150, help="most rollouts nevergrad:BO gets")
    parser.add_argument("--scenarios", nargs="+", default=["jaco-wall", "kuka-table"])
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rows = [
        r for name in args.scenarios for seed in range(args.seeds) for r in run(name, seed, args.budget, args.bo_budget)
    ]
    table = summarise(rows)
    print(f"{'scenario':12s} {'optimizer':18s} {'reached':>8s} {'rollouts':>9s} {'wall [s]':>9s} {'best':>8s}")
    for t in table:
        med = t["median_rollouts"]
        wall = t["median_wall_s"]
        print(
            f"{t['scenario']:12s} {t['optimizer']:18s} {t['reached']:>8s} {'-' if med is None else f'{med:.0f}':>9s} "
            f"{'-' if wall is None else f'{wall:.1f}':>9s} {t['median_best']:8.4f}"
        )
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "table": table,
                                         "runs": rows}, indent=2) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
