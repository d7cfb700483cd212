"""Speed of the compiled (casadi) rollout backend against the numpy one, and of a whole run.

Measures, medians over repeats (the machine is shared and noisy: compare ratios of one run):

* ``uf`` per robot-step on jaco-wall and kuka-table: numpy (Pinocchio), casadi for one
  candidate on one thread, and casadi for a population of 15 mapped over 2 threads;
* the per-step cost of ``uf``, ``uf-qp`` and ``ghc`` on both backends where they exist;
* how the casadi cost grows with the number of tasks (1-6, Jaco) and the horizon
  (500-8000 steps);
* ``softprio learn jaco-wall --generations 80`` in-process: with an empty compile cache
  (compilation included) and again with the cache filled (time until the first generation
  starts, and the whole run).

    python benchmarks/compiled.py            # writes benchmarks/compiled.json
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from speed import median_time  # benchmarks/ is on the path when this script runs

from softprio_qp import RolloutEngine, controllers, learn, scenarios
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.scenarios.jaco_wall import KP_CARTESIAN
from softprio_qp.tasks import FramePositionTask


def candidates(theta: np.ndarray, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [theta + rng.normal(0.0, 0.2, theta.size) for _ in range(n)]


def uf_speed(scenario, repeats: int, cache: Path) -> dict[str, float]:
    controller = controllers.make("uf", **scenario.controller_options_for("uf"))
    engine = RolloutEngine(scenario, controller)
    theta = scenario.manual_for("uf")
    theta = np.zeros(engine.n_params) if theta is None else theta
    steps = scenario.n_steps
    one = CasadiRollout(scenario, controller, threads=1, cache=cache)
    two = CasadiRollout(scenario, controller, threads=2, cache=cache)
    population = candidates(theta, 15)
    engine.run(theta)
    one.evaluate([theta])
    two.evaluate(population)
    numpy_us = median_time(lambda: engine.run(theta), repeats) / steps * 1e6
    single_us = median_time(lambda: one.evaluate([theta]), repeats) / steps * 1e6
    mapped_us = median_time(lambda: two.evaluate(population), repeats) / steps / len(population) * 1e6
    return {
        "numpy_us": numpy_us,
        "casadi_1_candidate_1_thread_us": single_us,
        "casadi_15_candidates_2_threads_us": mapped_us,
        "speedup_mapped_vs_numpy": numpy_us / mapped_us,
        "step_instructions": one.step_instructions,
    }


def qp_speed(scenario, repeats: int) -> dict[str, float]:
    free = scenarios.make(scenario)
    free.obstacles = []  # every controller runs the whole horizon
    out = {}
    for name in ("uf", "uf-qp", "ghc"):
        engine = RolloutEngine(free, controllers.make(name, **free.controller_options_for(name)))
        manual = free.manual_for(name, engine.n_params)
        if manual is None:
            manual = free.manual_for("uf", engine.n_params)
        theta = manual if manual is not None else np.zeros(engine.n_params)
        engine.run(theta)
        out[name] = median_time(lambda e=engine, t=theta: e.run(t), repeats) / free.n_steps * 1e6
    return out


def task_scaling(repeats: int, cache: Path) -> dict[int, float]:
    """casadi us per robot-step of jaco-wall with 1-6 tasks (extra link-position tasks)."""
    base = scenarios.make("jaco-wall")
    extra = [
        FramePositionTask("j2s6s200_link_3", [0.0, -0.2, 0.6], kp=KP_CARTESIAN, duration=8.0, name="link 3"),
        FramePositionTask("j2s6s200_link_5", [-0.2, -0.4, 0.6], kp=KP_CARTESIAN, duration=8.0, name="link 5"),
        FramePositionTask("j2s6s200_link_6", [-0.1, -0.5, 0.65], kp=KP_CARTESIAN, duration=8.0, name="link 6"),
    ]
    ordered = [base.tasks[0], base.tasks[2], base.tasks[1], *extra]  # end-effector, posture, link 4, ...
    out = {}
    for n in range(1, 7):
        scenario = base.with_horizon(base.horizon)
        scenario.tasks = [t for t in ordered[:n]]
        for task in scenario.tasks:
            task.bind(scenario.robot)
        controller = controllers.make("uf", **scenario.controller_options_for("uf"))
        compiled = CasadiRollout(scenario, controller, threads=2, cache=cache)
        population = candidates(np.zeros(compiled.n_params), 15)
        compiled.evaluate(population)
        seconds = median_time(lambda c=compiled, p=population: c.evaluate(p), repeats)
        out[n] = seconds / scenario.n_steps / len(population) * 1e6
    return out


def horizon_scaling(repeats: int, cache: Path) -> dict[int, float]:
    base = scenarios.make("jaco-wall")
    controller = controllers.make("uf", **base.controller_options_for("uf"))
    out = {}
    for steps in (500, 1000, 2000, 4000, 8000):
        scenario = base.with_horizon(steps * base.dt)
        compiled = CasadiRollout(scenario, controller, threads=2, cache=cache)
        population = candidates(base.manual_for("uf"), 15)
        compiled.evaluate(population)
        seconds = median_time(lambda c=compiled, p=population: c.evaluate(p), repeats)
        out[steps] = seconds / steps / len(population) * 1e6
    return out


def learning_run(generations: int) -> dict[str, float]:
    import os

    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as empty:
        os.environ["SOFTPRIO_CACHE"] = empty
        try:
            for label in ("fresh_cache", "cached"):
                marks: list[float] = []
                start = time.perf_counter()
                result = learn(
                    "jaco-wall",
                    generations=generations,
                    seed=0,
                    callback=lambda r, marks=marks: marks.append(time.perf_counter()),
                )
                wall = time.perf_counter() - start
                per_generation = float(np.median(np.diff(marks)))
                out[f"{label}_wall_s"] = wall
                out[f"{label}_start_s"] = marks[0] - start - per_generation  # until generation 1 begins
                out[f"{label}_rollouts"] = result.evaluations
                out[f"{label}_fitness"] = result.fitness
                out["backend"] = result.backend  # type: ignore[assignment]
        finally:
            os.environ.pop("SOFTPRIO_CACHE", None)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--generations", type=int, default=80)
    parser.add_argument("--json", default="benchmarks/compiled.json")
    args = parser.parse_args()
    report: dict[str, object] = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()}
    }
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp)
        uf = {name: uf_speed(scenarios.make(name), args.repeats, cache) for name in ("jaco-wall", "kuka-table")}
        report["uf_us_per_robot_step"] = uf
        print("uf, us per robot-step (medians):")
        for name, row in uf.items():
            print(
                f"  {name:<11s} numpy {row['numpy_us']:6.1f} | casadi 1 cand. 1 thread "
                f"{row['casadi_1_candidate_1_thread_us']:5.2f} | casadi 15 cand. 2 threads "
                f"{row['casadi_15_candidates_2_threads_us']:5.2f} | speed-up {row['speedup_mapped_vs_numpy']:.0f}x"
            )
        qp = {name: qp_speed(name, max(3, args.repeats // 2)) for name in ("jaco-wall", "kuka-table")}
        report["controllers_numpy_us_per_step"] = qp
        print("controllers, numpy backend, us per step (casadi: uf only, above):")
        for name, row in qp.items():
            print("  " + name + ": " + ", ".join(f"{k} {v:.0f}" for k, v in row.items()))
        tasks = task_scaling(args.repeats, cache)
        report["casadi_uf_tasks_us_per_robot_step"] = tasks
        print(
            "casadi uf, jaco, 15 candidates on 2 threads, by number of tasks: "
            + ", ".join(f"{n}: {v:.2f}" for n, v in tasks.items())
        )
        horizons = horizon_scaling(args.repeats, cache)
        report["casadi_uf_horizon_us_per_robot_step"] = horizons
        print("casadi uf, jaco-wall, by horizon [steps]: " + ", ".join(f"{n}: {v:.2f}" for n, v in horizons.items()))
    run = learning_run(args.generations)
    report["learn_jaco_wall"] = {"generations": args.generations, **run}
    print(
        f"softprio learn jaco-wall --generations {args.generations}: fresh cache {run['fresh_cache_wall_s']:.1f} s "
        f"(learning starts after {run['fresh_cache_start_s']:.1f} s), cached {run['cached_wall_s']:.1f} s "
        f"(starts after {run['cached_start_s']:.2f} s); fitness {run['cached_fitness']:.4f}"
    )
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
