"""Every QP solver this machine has, inside ``uf-qp`` and ``ghc`` on the numpy path.

For each solver (:func:`~softprio_qp.controllers.qp_solvers.qp_solver_names`: ProxSuite and DAQP
driven directly, every other one through qpsolvers) and each controller, one rollout of the
kuka-table manual profile (2 s, 200 steps): the median time per control step over repeats, in
interleaved rounds, and the largest torque difference to ProxSuite's over the rollout.

    python benchmarks/qp_solvers.py --json benchmarks/qp_solvers.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from softprio_qp import RolloutEngine, controllers, scenarios
from softprio_qp.controllers.qp_solvers import qp_solver_names
from softprio_qp.problem import Problem


def measure(repeats: int, horizon: float) -> dict[str, dict[str, dict[str, float]]]:
    """Per controller and solver: median us per step and max |u - u_proxsuite| [N.m]."""
    scenario = scenarios.make("kuka-table").with_horizon(horizon)
    engines = {
        (ctrl, solver): RolloutEngine(
            Problem.of(scenario, controllers.for_scenario(scenario, ctrl, {"qp_solver": solver}))
        )
        for ctrl in ("uf-qp", "ghc")
        for solver in qp_solver_names()
    }
    times: dict[tuple[str, str], list[float]] = {key: [] for key in engines}
    torques = {}
    for _ in range(repeats):  # interleaved: the shared machine's bursts hit every solver alike
        for key, engine in engines.items():
            start = time.perf_counter()
            run = engine.run("manual", detail=True)
            times[key].append((time.perf_counter() - start) / len(run.u) * 1e6)
            torques[key] = run.u
    out: dict[str, dict[str, dict[str, float]]] = {}
    for (ctrl, solver), samples in times.items():
        gap = float(np.abs(torques[ctrl, solver] - torques[ctrl, "proxsuite"]).max())
        out.setdefault(ctrl, {})[solver] = {"us_per_step": float(np.median(samples)), "max_torque_gap_Nm": gap}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--horizon", type=float, default=2.0, help="seconds of kuka-table per rollout")
    parser.add_argument("--json", default="runs/benchmarks/qp_solvers.json", help="where to write the figures")
    args = parser.parse_args()
    table = measure(args.repeats, args.horizon)
    print("| controller | solver | us per step | max torque gap to ProxSuite [N.m] |")
    print("|---|---|---:|---:|")
    for ctrl, rows in table.items():
        for solver, row in rows.items():
            print(f"| {ctrl} | {solver} | {row['us_per_step']:.0f} | {row['max_torque_gap_Nm']:.1e} |")
    report = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "scenario": "kuka-table (manual profile)",
        "horizon_s": args.horizon,
        "repeats": args.repeats,
        "numpy_path": table,
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
