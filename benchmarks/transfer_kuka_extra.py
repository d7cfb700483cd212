"""Two more kuka-table rows for the Transfer page: what does not move ``ghc`` and ``hqp`` there.

Both with the observer (K = 10) and ``velocity_horizon=3``, the transfer table's protocol
otherwise (seed 0, CMA-ES, 80 generations, K = 8 training plants, the 50 held-out plants in
Pinocchio, pybullet and MuJoCo; :mod:`transfer`'s functions):

* ``hqp-two-orders``: ``hqp`` given a second order to switch to (posture above the flange, then
  the mission's flange above the posture), so its schedule has something to learn;
* ``ghc-flange-first``: ``ghc`` learned from the flange above the posture (every logit -4)
  instead of the manual profile (equal priority).

    python benchmarks/transfer_kuka_extra.py --json benchmarks/transfer_kuka_extra.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import transfer  # noqa: E402

from softprio_qp import learn, scenarios  # noqa: E402
from softprio_qp.contexts import ContextLearning  # noqa: E402
from softprio_qp.problem import Problem  # noqa: E402

MISSION, GAIN, PLANTS = "kuka-table", 10.0, 50
SIMULATORS = ("pinocchio", "pybullet", "mujoco")
#: row -> (controller, options, start)
ROWS: dict[str, tuple[str, dict[str, Any], str]] = {
    "hqp-two-orders": ("hqp", {"velocity_horizon": 3, "orders": "posture>flange;flange>posture"}, "auto"),
    "ghc-flange-first": ("ghc", {"velocity_horizon": 3}, "flange-first"),
}


def learn_row(name: str) -> dict[str, Any]:
    """The row's robust-dynamics profile and what its run reported."""
    controller, extra, init = ROWS[name]
    options = transfer._options(controller, GAIN, extra)
    problem = Problem.of(scenarios.make(MISSION), controller, controller_options=options)
    start: Any = np.full(problem.n_params, -4.0) if init == "flange-first" else "auto"
    began = time.perf_counter()
    run = learn(
        problem, optimizer="cmaes", generations=80, seed=0, init=start, contexts=ContextLearning(8, space="dynamics")
    )
    held = run.contexts["held_out"]
    return {
        "params": run.params.tolist(), "fitness": float(run.fitness), "feasible": bool(run.feasible),
        "wall_s": time.perf_counter() - began, "options": options, "init": init,
        "held_out_feasible": f"{sum(held['feasible'])}/{len(held['feasible'])}",
    }  # fmt: skip


def _robot(job: tuple[str, list[float], int]) -> dict[str, Any]:
    name, params, index = job
    controller, extra, _ = ROWS[name]
    return transfer.on_robot(MISSION, controller, params, index, GAIN, True, extra)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default="runs/benchmarks/transfer_kuka_extra.json")
    parser.add_argument("--rows", default=",".join(ROWS), help=f"which rows ({', '.join(ROWS)})")
    args = parser.parse_args()
    names = args.rows.split(",")
    began = time.perf_counter()
    with ProcessPoolExecutor(2) as pool:
        learned = dict(zip(names, pool.map(learn_row, names)))
        jobs = [(name, row["params"], i) for name, row in learned.items() for i in range(PLANTS)]
        rows = list(pool.map(_robot, jobs, chunksize=4))
    table: dict[str, Any] = {}
    for k, name in enumerate(learned):
        mine = rows[k * PLANTS : (k + 1) * PLANTS]
        table[name] = {"learning": learned[name], **{s: transfer.summary(mine, s) for s in SIMULATORS}, "robots": mine}
        print(name, *(table[name][s] for s in SIMULATORS), flush=True)
    report = {"wall_s": time.perf_counter() - began, "rows": table}
    if Path(args.json).exists():  # the other rows of an earlier run stay
        report["rows"] = {**json.loads(Path(args.json).read_text())["rows"], **table}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
