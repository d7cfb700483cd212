"""Priorities that generalise: single-goal, robust, contextual and per-context profiles on the
held-out contexts of jaco-wall (goal in a 20 x 20 x 10 cm box around p*, wall +-5 cm).

Every method learns with the defaults of ``softprio learn jaco-wall`` (uf, CMA-ES from the
manual profile, sigma 0.5, compiled) for ``--generations`` generations, then is scored on the
scenario's 20 held-out contexts (never drawn while learning; an infeasible context counts -1):

* manual — the hand-tuned profile, for reference;
* single-goal — today's profile, learned on the nominal mission only;
* robust (mean / CVaR 25 %) — one profile scored over ``--k`` training contexts per candidate;
* contextual (mean / CVaR 25 %) — ``theta(c) = theta0 + W f(c)`` learned over the same ``--k`` contexts;
* per-context — one ordinary run per held-out context, on that very context (``--k`` times the
  budget of the single-goal run per context: an upper reference, not a generalising method).

    python benchmarks/contexts.py --json benchmarks/contexts.json
    python benchmarks/contexts.py --k 16 --only-cvar --json benchmarks/contexts_k16.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from softprio_qp import learn, scenarios
from softprio_qp.contexts import ContextLearning
from softprio_qp.evaluation import evaluate_contexts
from softprio_qp.problem import Problem
from softprio_qp.restarts import learn_per_context
from softprio_qp.run_config import Search


def row(name: str, fitness: list[float], feasible: list[bool], rollouts: int, wall: float) -> dict[str, object]:
    f = np.asarray(fitness)
    ok = np.asarray(feasible)
    return {
        "method": name,
        "held_out_feasible": float(ok.mean()),
        "held_out_mean_fitness": float(f.mean()),
        "held_out_mean_fitness_feasible": float(f[ok].mean()) if ok.any() else None,
        "rollouts": int(rollouts),
        "wall_s": float(wall),
        "fitness": f.tolist(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=80)
    parser.add_argument("--k", type=int, default=8, help="training contexts of robust and contextual")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--only-cvar", action="store_true", help="only the two CVaR rows (robust, contextual): the --k study"
    )
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    scenario = scenarios.make("jaco-wall")
    rows = []
    common = {"generations": args.generations, "seed": args.seed}
    if not args.only_cvar:
        manual = evaluate_contexts(Problem.of(scenario, "uf"), scenario.manual_for("uf"))
        rows.append(row("manual", [e.fitness for e in manual], [e.feasible for e in manual], 0, 0.0))
        single = learn(scenario, "uf", **common)
        held = evaluate_contexts(Problem.of(scenario, "uf"), single.params)
        rows.append(row("single-goal", [e.fitness for e in held], [e.feasible for e in held], single.evaluations,
                        single.wall_time_s))  # fmt: skip
    methods = [
        ("robust (mean)", ContextLearning(args.k, "robust", "mean")),
        ("robust (CVaR 25 %)", ContextLearning(args.k, "robust", "cvar", 0.25)),
        ("contextual (mean)", ContextLearning(args.k, "contextual", "mean")),
        ("contextual (CVaR 25 %)", ContextLearning(args.k, "contextual", "cvar", 0.25)),
    ]
    if args.only_cvar:
        methods = [m for m in methods if "CVaR" in m[0]]
    for name, spec in methods:
        result = learn(scenario, "uf", contexts=spec, **common)
        h = result.contexts["held_out"]
        rows.append(row(name, h["fitness"], h["feasible"], result.evaluations * args.k, result.wall_time_s))
        print(rows[-1]["method"], rows[-1]["held_out_feasible"], rows[-1]["held_out_mean_fitness"], flush=True)
    if not args.only_cvar:
        start = time.perf_counter()
        per = learn_per_context(Problem.of(scenario, "uf"), search=Search(**common))
        wall = time.perf_counter() - start
        rows.append(row("per-context", [r.fitness for r in per], [r.feasible for r in per],
                        sum(r.evaluations for r in per), wall))  # fmt: skip
    print(f"{'method':22s} {'feasible':>9s} {'mean':>8s} {'mean(feas.)':>12s} {'rollouts':>9s} {'wall [s]':>9s}")
    for r in rows:
        mf = r["held_out_mean_fitness_feasible"]
        print(
            f"{r['method']:22s} {r['held_out_feasible']:9.0%} {r['held_out_mean_fitness']:8.4f} "
            f"{'-' if mf is None else f'{mf:.4f}':>12s} {r['rollouts']:9d} {r['wall_s']:9.1f}"
        )
    if args.json:
        args.json.write_text(json.dumps({"args": vars(args) | {"json": str(args.json)}, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
