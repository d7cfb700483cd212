"""Three simulators on the nominal model: Pinocchio, pybullet and MuJoCo replaying learned profiles.

For jaco-wall and kuka-table, learn ``uf`` (seed 0, 80 generations, the README's runs), then
replay the learned profile closed loop in pybullet (4 substeps per control period, the replay's
default) and in MuJoCo (1 and 4 substeps): the end-effector path's distance to Pinocchio's (RMS
and worst), the final miss of the goal, feasibility, and the wall time of each replay.

    python benchmarks/simulators.py --json benchmarks/simulators.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

from softprio_qp import learn, scenarios
from softprio_qp.replay import replay

MISSIONS = ("jaco-wall", "kuka-table")
#: (simulator, substeps per control period)
REPLAYS = (("pybullet", 4), ("mujoco", 1), ("mujoco", 4))


def agreement(mission: str, generations: int) -> dict[str, object]:
    """The learned profile of ``mission`` in Pinocchio and in every replay of :data:`REPLAYS`."""
    scenario = scenarios.make(mission)
    run = learn(scenario, "uf", generations=generations, seed=0)
    out: dict[str, object] = {"fitness": float(run.fitness), "feasible": bool(run.feasible)}
    for sim, substeps in REPLAYS:
        start = time.perf_counter()
        report = replay(scenario, "uf", run.params, sim=sim, substeps=substeps, reference=run.rollout)
        out[f"{sim}_{substeps}"] = {
            "path_rms_mm": 1e3 * report.path_rms_m,
            "path_max_mm": 1e3 * report.path_max_m,
            "final_miss_cm": 1e2 * scenario.miss(report.replay.end_effector),
            "pinocchio_final_miss_cm": 1e2 * scenario.miss(report.reference.end_effector),
            "feasible": bool(report.replay.feasible and not report.replay_collides),
            "reason": report.replay.reason,
            "wall_s": time.perf_counter() - start,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=80)
    parser.add_argument("--json", default="runs/benchmarks/simulators.json")
    args = parser.parse_args()
    report = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "generations": args.generations,
        "missions": {m: agreement(m, args.generations) for m in MISSIONS},
    }
    print(json.dumps(report, indent=2))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
