"""Speed of the reference (NumPy + Pinocchio) rollout path: microseconds per control step.

Measures, on jaco-wall with the manual profile (2000 steps, every step feasible):

* the whole rollout (kinematics + tasks + ``uf`` + simulator + constraint checks), median
  over repeats, in us per robot-step;
* the parts of one step, each timed alone in a loop over a recorded trajectory;
* every built-in controller (``uf``, ``uf-qp``, ``ghc``; the QP ones with ProxSuite — reusing
  the previous active set, the default, and calling ProxSuite every step — and with DAQP)
  through the same rollout on jaco-wall and kuka-table, side by side (the scenario's
  manual profile for the controller, ``uf``'s for ``uf-qp`` where it has none, else all 0);
* optionally (``--learn``) the wall time of a whole learning run.

Timings are medians; the machine is shared and noisy, so compare ratios measured in one run.
A benchmark, not a test: nothing here asserts a time.

    python benchmarks/speed.py                     # per-step tables
    python benchmarks/speed.py --learn 80 --workers 2   # plus an 80-generation learning run
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from softprio_qp import Kinematics, RolloutEngine, controllers, learn, scenarios
from softprio_qp.problem import Problem
from softprio_qp.run_config import Execution


def median_time(fn, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return float(np.median(samples))


def per_step_parts(engine: RolloutEngine, states: np.ndarray, velocities: np.ndarray) -> dict[str, float]:
    """us per call of each part of a control step, over recorded states."""
    kin = Kinematics(engine.robot)
    stack, controller, sim = engine.stack, engine.controller, engine.simulator
    kin.update(states[0], velocities[0])
    for task in engine.tasks:
        task.reset(kin, engine.times)
    controller.reset(engine.robot, engine.tasks, engine.scenario.dt)
    alpha = engine.priorities.profile(engine.resolve_params("manual"), engine.times)
    n = len(states) - 1
    parts: dict[str, float] = {}

    def loop_update() -> None:
        for k in range(n):
            kin.update(states[k], velocities[k])

    parts["kinematics.update (computeAllTerms + frames + chol)"] = median_time(loop_update, 5) / n
    kin.update(states[n // 2], velocities[n // 2])

    def loop_tasks() -> None:
        for k in range(n):
            kin._jacobians.clear()
            kin._bias_acc.clear()
            kin._positions.clear()  # noqa: E702
            stack.update(kin, k)

    parts["tasks: 3 x write_terms"] = median_time(loop_tasks, 5) / n

    def loop_controller() -> None:
        for k in range(n):
            controller.torques(kin, stack, alpha[k])

    parts["uf torques (eq. 6 + 8)"] = median_time(loop_controller, 5) / n
    u = controller.torques(kin, stack, alpha[n // 2])

    def loop_sim() -> None:
        for k in range(n):
            sim.reset(states[k], velocities[k])
            sim.step(u, kin, k)

    parts["simulator step (implicit friction + integrate)"] = median_time(loop_sim, 5) / n
    buffer = np.empty((len(engine.cover_joints), 4, 4))

    def loop_placements() -> None:
        for _ in range(n):
            kin.joint_placements(engine.cover_joints, buffer)

    parts["log joint placements (for collision checks)"] = median_time(loop_placements, 5) / n
    return {k: v * 1e6 for k, v in parts.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--learn", type=int, default=0, metavar="GENERATIONS", help="also time a learning run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--json",
        default="runs/benchmarks/speed.json",
        help="where to write the figures (benchmarks/speed.json is the committed record: pass it to refresh)",
    )
    args = parser.parse_args()

    scenario = scenarios.make("jaco-wall")
    engine = RolloutEngine(Problem.of(scenario, "uf"))
    engine.run("manual")  # warm up
    steps = scenario.n_steps
    rollout_s = median_time(lambda: engine.run("manual"), args.repeats)
    result = engine.run("manual")
    report: dict[str, object] = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "scenario": scenario.name,
        "controller": "uf",
        "steps_per_rollout": steps,
        "rollout_us_per_step": rollout_s / steps * 1e6,
        "rollout_ms": rollout_s * 1e3,
        "parts_us": per_step_parts(engine, np.asarray(result.q), np.asarray(result.qd)),
    }
    print(f"jaco-wall, uf + Pinocchio simulator, {steps} steps, median of {args.repeats}:")
    print(f"  whole rollout: {report['rollout_us_per_step']:.1f} us per robot-step ({report['rollout_ms']:.0f} ms)")
    for name, value in report["parts_us"].items():  # type: ignore[union-attr]
        print(f"  {name:<52s} {value:6.1f} us")
    controllers_us: dict[str, dict[str, float]] = {}
    for scenario_name in ("jaco-wall", "kuka-table"):
        free = scenarios.make(scenario_name)
        free.obstacles = []  # every controller runs the whole horizon
        runs: dict[str, tuple[RolloutEngine, np.ndarray]] = {}
        for label, name, solver, reuse in (
            ("uf", "uf", None, None),
            ("uf-qp", "uf-qp", "proxsuite", True),
            ("uf-qp/no-reuse", "uf-qp", "proxsuite", False),
            ("uf-qp/daqp", "uf-qp", "daqp", None),
            ("ghc", "ghc", "proxsuite", True),
            ("ghc/no-reuse", "ghc", "proxsuite", False),
            ("ghc/daqp", "ghc", "daqp", None),
        ):
            options = dict(free.controller_options.get(name, {}))
            if solver is not None:
                options["qp_solver"] = solver
            if reuse is not None:  # ProxSuite every step, as before the active-set reuse
                options["reuse_active_set"] = reuse
            bench = RolloutEngine(Problem.of(free, controllers.for_scenario(free, name, options)))
            manual = free.manual_for(name, bench.n_params)
            if manual is None and name == "uf-qp":  # same layout as uf: time it on uf's profile
                manual = free.manual_for("uf", bench.n_params)
            theta = manual if manual is not None else np.zeros(bench.n_params)
            bench.run(theta)
            runs[label] = (bench, theta)
        # interleaved rounds (one rollout of every controller per round): a burst of load on
        # the shared machine hits all controllers alike instead of one block of repeats
        samples: dict[str, list[float]] = {label: [] for label in runs}
        for _ in range(max(5, args.repeats // 2)):
            for label, (bench, theta) in runs.items():
                start = time.perf_counter()
                bench.run(theta)
                samples[label].append((time.perf_counter() - start) / free.n_steps * 1e6)
        per_controller = {label: float(np.median(values)) for label, values in samples.items()}
        controllers_us[scenario_name] = per_controller
        print(f"  controllers on {scenario_name} without obstacles (whole step, dynamics to simulator):")
        for name, value in per_controller.items():
            print(f"    {name:<15s} {value:7.1f} us/step   ({value / per_controller['uf']:.1f} x uf)")
    report["controllers_us_per_step"] = controllers_us
    if args.learn:
        start = time.perf_counter()
        run = learn(scenario, generations=args.learn, seed=0, execution=Execution(workers=args.workers))
        wall = time.perf_counter() - start
        report["learn"] = {
            "generations": args.learn,
            "workers": args.workers,
            "rollouts": run.evaluations,
            "wall_time_s": wall,
            "fitness": run.fitness,
            "feasible": run.feasible,
        }
        print(
            f"  learn jaco-wall, {args.learn} generations, {args.workers} workers: {wall:.1f} s wall, "
            f"{run.evaluations} rollouts, fitness {run.fitness:.4f} (feasible {run.feasible})"
        )
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
