"""Per-step cost of the tasks' rows on the numeric path, and of a whole numpy rollout, side by side
with another checkout of the package (e.g. the commit before a change to the tasks).

For each mission, at 200 random states: the kinematics update alone, the update plus every
task's rows (``TaskStack.update``), and their difference, the tasks' own cost, in us per step;
and the whole numpy rollout of the manual profile under ``uf`` (us per step). Each tree runs in
its own process, alternately, ``--rounds`` times; the table gives the medians and the ratio
new / base. A benchmark, not a test: nothing here asserts a time.

    git worktree add /tmp/base <commit>
    python benchmarks/tasks.py --base /tmp/base --json benchmarks/tasks.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

MISSIONS = ("kuka-table", "jaco-wall", "panda-shelf", "ur5-via", "iiwa-ball", "icub-table")
ROOT = Path(__file__).resolve().parents[1]


def _median_loop(fn, n: int, repeats: int = 7) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - start) / n)
    return float(np.median(samples)) * 1e6


def _mission(name: str) -> dict[str, float]:
    from softprio_qp import Kinematics, RolloutEngine, scenarios
    from softprio_qp.problem import Problem
    from softprio_qp.stack import TaskStack
    from softprio_qp.testing import random_state

    scenario = scenarios.make(name)
    robot, rng = scenario.robot, np.random.default_rng(0)
    states = [random_state(robot, rng) for _ in range(200)]
    kin = Kinematics(robot)
    kin.update(*states[0])
    for task in scenario.tasks:
        task.reset(kin, scenario.times)
    stack = TaskStack(scenario.tasks, robot.nv)

    def update_only() -> None:
        for q, qd in states:
            kin.update(q, qd)

    def update_and_rows() -> None:
        for k, (q, qd) in enumerate(states):
            kin.update(q, qd)
            stack.update(kin, k)

    update = _median_loop(update_only, len(states))
    both = _median_loop(update_and_rows, len(states))
    engine = RolloutEngine(Problem.of(scenario, "uf"))
    params = engine.resolve_params("manual")
    engine.run(params)  # warm
    rollout = []
    for _ in range(3):
        start = time.perf_counter()
        result = engine.run(params)
        rollout.append((time.perf_counter() - start) / max(1, result.steps) * 1e6)
    return {"update_us": update, "tasks_us": both - update, "rollout_us": float(np.median(rollout))}


def measure() -> dict[str, dict[str, float]]:
    """The figures of the package importable here (one process, one tree)."""
    return {name: _mission(name) for name in MISSIONS}


def _run_tree(tree: Path) -> dict[str, dict[str, float]]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    here = str(ROOT / "benchmarks")
    code = f"import json, sys; sys.path.insert(0, {here!r}); import tasks; print(json.dumps(tasks.measure()))"
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, required=True, help="the other checkout (its root folder)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rounds: dict[str, list[dict[str, dict[str, float]]]] = {"base": [], "new": []}
    for _ in range(args.rounds):
        rounds["base"].append(_run_tree(args.base))
        rounds["new"].append(_run_tree(ROOT))
    table = {}
    for name in MISSIONS:
        row = {}
        for key in ("update_us", "tasks_us", "rollout_us"):
            base = float(np.median([r[name][key] for r in rounds["base"]]))
            new = float(np.median([r[name][key] for r in rounds["new"]]))
            row[key] = {"base": base, "new": new, "ratio": new / base}
        table[name] = row
    head = f"{'mission':<12} {'tasks base':>11} {'tasks new':>10} {'ratio':>6}"
    print(f"{head}   {'rollout base':>12} {'new':>8} {'ratio':>6}")
    for name, row in table.items():
        t, r = row["tasks_us"], row["rollout_us"]
        print(
            f"{name:<12} {t['base']:>9.1f}us {t['new']:>8.1f}us {t['ratio']:>6.3f}   "
            f"{r['base']:>10.1f}us {r['new']:>6.1f}us {r['ratio']:>6.3f}"
        )
    if args.json is not None:
        record = {"machine": platform.processor() or platform.machine(), "rounds": args.rounds, "missions": table}
        args.json.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
