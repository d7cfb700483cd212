"""How well the inertias must be known: a robust profile on plants of narrower mass spreads.

Reads a profile learned by ``benchmarks/transfer.py`` (``--mission``, ``--controller``, the
``robust-dynamics`` row of ``--transfer``) and runs it in the Pinocchio simulator on the 50
held-out plants of dynamics spaces that differ from the mission's only in the spread of the
bodies' masses and inertias: feasible, reached (feasible and within the mission's 2 cm), the
median and worst final miss.

    python benchmarks/mass_spread.py --json benchmarks/mass_spread.json
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

import numpy as np

from softprio_qp import scenarios
from softprio_qp.problem import Problem
from softprio_qp.randomisation import dynamics_space
from softprio_qp.rollout import RolloutEngine

SPREADS = (0.0, 0.02, 0.05, 0.1, 0.2)


def on_spread(mission: str, controller: str, params: np.ndarray, mass: float) -> dict[str, float]:
    """The profile on the held-out plants of the mission's dynamics space with mass spread ``mass``."""
    scenario = scenarios.make(mission)
    module = importlib.import_module(f"softprio_qp.scenarios.{mission.replace('-', '_')}")
    space = dynamics_space(scenario.robot, **{**module.DYNAMICS, "mass": mass})
    feasible = reached = 0
    misses = []
    for context in space.held_out():
        variant = space.variant(scenario, context)
        run = RolloutEngine(Problem.of(variant, controller, stop_on_violation=False)).run(params)
        feasible += bool(run.feasible)
        reached += bool(scenario.reached(run.feasible, run.end_effector))
        misses.append(scenario.miss(run.end_effector))
    return {
        "mass_spread": mass,
        "feasible": feasible,
        "reached": reached,
        "robots": len(misses),
        "median_miss_cm": 100.0 * float(np.median(misses)),
        "worst_miss_cm": 100.0 * float(np.max(misses)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transfer", default="benchmarks/transfer.json")
    parser.add_argument("--mission", default="jaco-wall")
    parser.add_argument("--controller", default="uf-qp")
    parser.add_argument("--json", default="runs/benchmarks/mass_spread.json")
    args = parser.parse_args()
    transfer = json.loads(Path(args.transfer).read_text())
    params = np.asarray(transfer["missions"][args.mission][args.controller]["robust-dynamics"]["learning"]["params"])
    rows = [on_spread(args.mission, args.controller, params, mass) for mass in SPREADS]
    for row in rows:
        print(row, flush=True)
    report = {"mission": args.mission, "controller": args.controller, "profile": "robust-dynamics", "rows": rows}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
