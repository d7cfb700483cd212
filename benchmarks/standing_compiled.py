"""The Talos on its feet, compiled: ``talos-table`` under ``uf-qp`` on the casadi backend.

* the compiled library: its compilation (once; cached on disk after), the episode against the
  numeric one (largest configuration and speed differences over the manual profile's episode);
* learning: 80 generations from the manual profile on 2 threads, ``--seeds`` seeds, the seconds
  each took and the fitness reached (the issue's bound: 5 minutes on 2 cores);
* the gradient through the whole episode (reverse mode, the QP's solution differentiated at its
  active set): its compilation, one evaluation, and its largest relative difference to central
  finite differences over every priority parameter.

    python benchmarks/standing_compiled.py --json benchmarks/standing_compiled.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from softprio_qp import learn
from softprio_qp.compiled.gradient import value_and_gradient
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.problem import Problem
from softprio_qp.rollout import RolloutEngine
from softprio_qp.run_config import Execution

MISSION, CONTROLLER = "talos-table", "uf-qp"


def episode(compiled: CasadiRollout) -> dict[str, Any]:
    """The compiled episode of the manual profile against the numeric one."""
    engine = RolloutEngine(Problem.of(MISSION, CONTROLLER))
    run, params = engine.run("manual"), engine.resolve_params("manual")
    traj = compiled.trajectory(params)
    evaluation = compiled.evaluate([params])[0]
    return {
        "max_abs_q_difference": float(np.abs(traj["angles"] - run.q).max()),
        "max_abs_qd_difference": float(np.abs(traj["qd"] - run.qd).max()),
        "fitness_compiled": evaluation.fitness,
        "fitness_numeric": run.fitness,
    }


def learning(seeds: int, generations: int) -> list[dict[str, Any]]:
    """Seconds and fitness of ``seeds`` learns from the manual profile on the casadi backend."""
    rows = []
    for seed in range(seeds):
        start = time.perf_counter()
        result = learn(
            Problem.of(MISSION, CONTROLLER), generations=generations, seed=seed, init="manual",
            execution=Execution(workers=2, backend="casadi"),
        )  # fmt: skip
        rows.append({"seed": seed, "seconds": time.perf_counter() - start, "fitness": result.fitness})
        print(rows[-1], flush=True)
    return rows


def gradient(compiled: CasadiRollout, step: float = 1e-5) -> dict[str, Any]:
    """The gradient of the smooth loss at the manual profile against central differences."""
    params = RolloutEngine(Problem.of(MISSION, CONTROLLER)).resolve_params("manual")
    weights = [0.0] * 4
    start = time.perf_counter()
    value_and_gradient(compiled, params, weights)
    first = time.perf_counter() - start
    start = time.perf_counter()
    _, grad, _ = value_and_gradient(compiled, params, weights)
    one = time.perf_counter() - start
    fd = np.zeros_like(grad)
    for i in range(len(params)):
        e = np.zeros_like(params)
        e[i] = step
        fd[i] = (
            value_and_gradient(compiled, params + e, weights)[0] - value_and_gradient(compiled, params - e, weights)[0]
        ) / (2 * step)
    return {
        "first_call_s": first,
        "evaluation_s": one,
        "max_relative_difference_to_finite_differences": float(np.abs(grad - fd).max() / np.abs(fd).max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--generations", type=int, default=80)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    start = time.perf_counter()
    compiled = CasadiRollout(Problem.of(MISSION, CONTROLLER))
    built = {"seconds": time.perf_counter() - start, "cached": compiled.cached, "compile_s": compiled.compile_seconds}
    out = {"mission": MISSION, "controller": CONTROLLER, "python": platform.python_version(), "library": built}
    out["episode"] = episode(compiled)
    out["learning"] = learning(args.seeds, args.generations)
    out["gradient"] = gradient(compiled)
    print(json.dumps(out, indent=2))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
