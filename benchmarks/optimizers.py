"""Optimisers and evaluation at scale, on jaco-wall: the figures of the README's optimiser table.

* process pool: a learning run on the numpy backend, serial and on a 2-worker pool (ratio);
* ``casadi-gradient`` against ``cmaes`` from the manual profile: rollouts each needs to reach
  the fitness ``cmaes`` ends its 40 generations with (a gradient evaluation counts as two
  rollouts, one forward and one backward pass);
* feasibility from random initial parameters: seeds 0-9 x 40 generations, ``cmaes`` and
  ``cmaes-constrained`` (paper: 11 of 100 restarts feasible).

    python benchmarks/optimizers.py                # writes benchmarks/optimizers.json
    python benchmarks/optimizers.py --skip-feasibility
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import warnings
from pathlib import Path

import numpy as np

from softprio_qp import learn, scenarios
from softprio_qp.run_config import Execution


def rollouts_to_reach(history: list[dict[str, float]], target: float) -> int | None:
    for entry in history:
        if entry["best_so_far"] >= target - 1e-9:  # the final fitness is a numpy replay: equal to 1e-15
            return int(entry["evaluations"])
    return None


def pool_speedup(generations: int) -> dict[str, float]:
    scenario = scenarios.make("jaco-wall")
    kwargs = dict(generations=generations, seed=0)
    start = time.perf_counter()
    serial = learn(scenario, **kwargs, execution=Execution(backend="numpy"))
    serial_s = time.perf_counter() - start
    start = time.perf_counter()
    pooled = learn(scenario, **kwargs, execution=Execution(backend="numpy", workers=2))
    pooled_s = time.perf_counter() - start
    assert np.array_equal(serial.params, pooled.params)  # same run, whatever evaluates it
    return {"generations": generations, "serial_s": serial_s, "pool_2_s": pooled_s, "speedup": serial_s / pooled_s}


def gradient_vs_cmaes(iterations: int) -> dict[str, object]:
    scenario = scenarios.make("jaco-wall")
    cmaes = learn(scenario, generations=40, seed=0)
    gradient = learn(scenario, optimizer="casadi-gradient", generations=iterations, seed=0)
    target = cmaes.fitness
    return {
        "target_fitness": target,
        "cmaes": {
            "fitness": cmaes.fitness,
            "rollouts": cmaes.evaluations,
            "to_target": rollouts_to_reach(cmaes.history, target),
        },
        "casadi_gradient": {
            "fitness": gradient.fitness,
            "rollouts": gradient.evaluations,
            "iterations": gradient.generations,
            "to_target": rollouts_to_reach(gradient.history, target),
            "wall_s": gradient.wall_time_s,
        },
    }


def feasibility(seeds: int, generations: int) -> dict[str, dict[str, object]]:
    scenario = scenarios.make("jaco-wall")
    out: dict[str, dict[str, object]] = {}
    for name in ("cmaes", "cmaes-constrained"):
        runs = [learn(scenario, optimizer=name, generations=generations, seed=s, init="random") for s in range(seeds)]
        feasible = [r.feasible for r in runs]
        ok = [r.fitness for r in runs if r.feasible]
        out[name] = {
            "feasible": int(sum(feasible)),
            "runs": seeds,
            "feasible_fraction": float(np.mean(feasible)),
            "feasible_fitness_mean": float(np.mean(ok)) if ok else None,
            "feasible_fitness_std": float(np.std(ok)) if ok else None,
            "per_seed": [{"seed": r.seed, "fitness": r.fitness, "reason": r.reason} for r in runs],
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pool-generations", type=int, default=40)
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--skip-feasibility", action="store_true")
    parser.add_argument(
        "--json",
        default="runs/benchmarks/optimizers.json",
        help="where to write the figures (benchmarks/optimizers.json is the committed record: pass it to refresh)",
    )
    args = parser.parse_args()
    warnings.filterwarnings("ignore", module="cma")
    report: dict[str, object] = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()}
    }
    pool = pool_speedup(args.pool_generations)
    report["process_pool"] = pool
    print(
        f"numpy backend, jaco-wall, {pool['generations']} generations: serial {pool['serial_s']:.1f} s, "
        f"2-worker pool {pool['pool_2_s']:.1f} s: {pool['speedup']:.2f}x"
    )
    grad = gradient_vs_cmaes(args.iterations)
    report["gradient_vs_cmaes"] = grad
    c, g = grad["cmaes"], grad["casadi_gradient"]
    print(
        f"target {grad['target_fitness']:.4f} (cmaes, 40 generations): cmaes needs {c['to_target']} rollouts; "
        f"casadi-gradient {g['to_target']} (forward + backward), ends at {g['fitness']:.4f} "
        f"after {g['rollouts']} rollouts"
    )
    if not args.skip_feasibility:
        feas = feasibility(args.seeds, 40)
        report["feasibility_random_init"] = feas
        for name, row in feas.items():
            print(
                f"{name:<18s} feasible {row['feasible']}/{row['runs']}, feasible fitness {row['feasible_fitness_mean']}"
            )
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
