"""How the random initial parameters are drawn, and what it does to the feasible fraction.

The paper does not say how its random initial priorities were drawn. ``init="random"`` draws
every RBF logit from ``N(0, RANDOM_INIT_STD^2)`` (``run_config``: 1, chosen by this study; it
was 2 before); this script compares three reasonable choices, each the CMA-ES initial mean of
``--restarts`` seeded runs with the paper's exploration rate (0.5 on jaco-wall, 0.1 on kuka-table-paper):

* ``N(0, 1)`` — ours: logits within +-2 mostly, priorities between 0.12 and 0.88, every task half on;
* ``N(0, 2^2)`` — the previous choice: priorities from nearly off to nearly on (0.02-0.98 within 2 sigma);
* ``U(0, 1) priorities`` — a uniform draw of each RBF weight *as a priority*, mapped to its logit.

Reported per scenario and choice: the feasible fraction of the initial means themselves and of
the learned results, and the mean learned fitness over the feasible runs.

    python benchmarks/random_init.py --json benchmarks/random_init.json
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
from pathlib import Path

import numpy as np
from scipy.special import logit

from softprio_qp import controllers, learn, scenarios
from softprio_qp.problem import Problem
from softprio_qp.rollout import RolloutEngine

CHOICES = {
    "N(0, 1) (ours)": lambda rng, n: rng.normal(0.0, 1.0, n),
    "N(0, 2^2) (before)": lambda rng, n: rng.normal(0.0, 2.0, n),
    "U(0, 1) priorities": lambda rng, n: logit(rng.uniform(0.01, 0.99, n)),
}
SETUPS = {"jaco-wall": (0.5, 40), "kuka-table-paper": (0.1, 80)}


def study(scenario_name: str, restarts: int) -> list[dict[str, object]]:
    scenario = scenarios.make(scenario_name)
    sigma0, generations = SETUPS[scenario_name]
    controller = controllers.for_scenario(scenario, "uf")
    n_params = scenario.priorities_for(controller.profiles(len(scenario.tasks))).n_params
    engine = RolloutEngine(Problem.of(scenario, controller))
    rows = []
    for name, draw in CHOICES.items():
        initial, learned = [], []
        for seed in range(restarts):
            x0 = draw(np.random.default_rng(seed), n_params)
            initial.append(bool(engine.run(x0, detail=False).feasible))
            with contextlib.redirect_stdout(io.StringIO()):
                result = learn(scenario, "uf", generations=generations, sigma0=sigma0, seed=seed, init=x0)
            learned.append((bool(result.feasible), float(result.fitness)))
        feasible = [f for ok, f in learned if ok]
        rows.append(
            {
                "scenario": scenario_name,
                "choice": name,
                "restarts": restarts,
                "generations": generations,
                "initial_feasible": float(np.mean(initial)),
                "learned_feasible": float(np.mean([ok for ok, _ in learned])),
                "learned_fitness_feasible_mean": float(np.mean(feasible)) if feasible else float("nan"),
            }
        )
        print(
            f"| {scenario_name} | {name} | {restarts} x {generations} | {rows[-1]['initial_feasible']:.0%} | "
            f"{rows[-1]['learned_feasible']:.0%} | {rows[-1]['learned_fitness_feasible_mean']:.4f} |",
            flush=True,
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--restarts", type=int, default=20)
    parser.add_argument("--json", type=Path, help="write the table to this file")
    args = parser.parse_args()
    print("| scenario | initial logits | runs | feasible at start | feasible learned | fitness (feasible) |")
    print("|---|---|---|---:|---:|---:|")
    rows = [row for name in SETUPS for row in study(name, args.restarts)]
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
