"""The strict hierarchy (``hqp``) checked as an independent reviewer would, and timed.

* ``bounds``: at random states (``testing.random_state``, speeds of 1 rad/s, where braking
  bounds bind) of jaco-wall, kuka-table, panda-shelf, iiwa-ball and ur5-via, the states whose
  stated bounds (joint position and velocity bounds on ``qdd``, torque limits) an LP (HiGHS)
  finds feasible, and of those the ones where ``hqp``'s acceleration leaves them (relative
  1e-6). The others are counted with the conflict the step reports.
* ``plants``: kuka-table's 50 held-out plants (its dynamics space) under the mission's ``hqp``
  profile, numpy and compiled: feasible on each, whether the two agree, and every episode that
  failed on a QP with whether an LP finds that step's limits feasible.
* ``solvers``: per hierarchical solve (the elastic level and every task level) at random
  states, the time and the success rate (every level optimal to 1e-6 against the full-space
  reference, Clarabel with the higher levels' task accelerations as equality constraints: its
  task's residual and every higher task's acceleration, ``tests/test_hierarchy.py``) for each
  ``qp_solver``.

    python benchmarks/hierarchy.py --json benchmarks/hierarchy.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from softprio_qp import scenarios
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.contexts import learning_base, space_of
from softprio_qp.controllers import for_scenario
from softprio_qp.problem import Problem
from softprio_qp.rollout import RolloutEngine
from softprio_qp.testing import random_state

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_hierarchy import levels_agree, lp_feasible, reference_levels, step_at  # noqa: E402

ARMS = ("jaco-wall", "kuka-table", "panda-shelf", "iiwa-ball", "ur5-via")


def bounds(states: int) -> dict[str, Any]:
    rows = {}
    for mission in ARMS:
        engine = RolloutEngine(Problem.of(mission, "hqp"))
        robot, rng = engine.scenario.robot, np.random.default_rng(1)
        feasible = violated = reported = 0
        for _ in range(states):
            q, qd = random_state(robot, rng, speed=1.0)
            torques, lo, hi, mass, low, up, _ = step_at(engine, q, qd, int(rng.integers(engine.scenario.n_steps)), 0.5)
            qdd = np.linalg.solve(mass, torques.u - engine.kin.bias)
            scale = 1.0 + np.abs(np.concatenate([lo[np.isfinite(lo)], hi[np.isfinite(hi)]])).max()
            if lp_feasible(lo, hi, mass, low, up):
                feasible += 1
                violated += int(bool(np.any(qdd < lo - 1e-6 * scale) or np.any(qdd > hi + 1e-6 * scale)))
            else:
                reported += int(torques.failure is not None and "the limits conflict" in torques.failure)
        rows[mission] = {
            "states": states,
            "feasible": feasible,
            "violated_where_feasible": violated,
            "infeasible_reported": f"{reported}/{states - feasible}",
        }
        print(mission, rows[mission], flush=True)
    return rows


def plants() -> dict[str, Any]:
    """kuka-table's 50 held-out plants, numpy against compiled."""
    scenario = scenarios.make("kuka-table")
    built = for_scenario(scenario, "hqp")
    space = space_of(scenario, "dynamics")
    held = space.held_out()
    params = RolloutEngine(Problem.of(scenario, built)).resolve_params("manual")
    compiled = CasadiRollout(Problem.of(learning_base(scenario, "dynamics"), built), threads=1)
    inputs = [compiled.inputs_for(space.variant(scenario, c)) for c in held]
    evaluations = compiled.evaluate([params] * len(held), inputs)
    rows = []
    for i, (context, evaluation) in enumerate(zip(held, evaluations)):
        variant = space.variant(scenario, context)
        engine = RolloutEngine(Problem.of(variant, for_scenario(variant, "hqp")))
        run = engine.run(params)
        row = {
            "plant": i,
            "numpy": {"feasible": bool(run.feasible), "reason": run.reason},
            "compiled": {"feasible": bool(evaluation.feasible), "reason": evaluation.reason},
            "agree": bool(run.feasible == evaluation.feasible and run.reason == evaluation.reason),
        }
        if run.reason == "qp-failed":
            row["numpy"]["message"] = run.message
            row["numpy"]["limits_feasible_by_lp"] = _failed_step_feasible(engine, run)
        rows.append(row)
    return {
        "plants": len(rows),
        "numpy_feasible": sum(r["numpy"]["feasible"] for r in rows),
        "compiled_feasible": sum(r["compiled"]["feasible"] for r in rows),
        "agree": sum(r["agree"] for r in rows),
        "qp_failed_on_lp_feasible_limits": sum(bool(r["numpy"].get("limits_feasible_by_lp")) for r in rows),
        "rows": rows,
    }


def _failed_step_feasible(engine: RolloutEngine, run: Any) -> bool:
    """Whether the limits of the step a numpy episode failed at can all be met (an LP)."""
    step = run.failure_step
    schedule = engine.priorities.profile(run.params, engine.times)[step][0]
    _, lo, hi, mass, low, up, _ = step_at(engine, run.q[step], run.qd[step], step, float(schedule))
    return lp_feasible(lo, hi, mass, low, up)


def solvers(states: int, names: tuple[str, ...]) -> dict[str, Any]:
    """Time per hierarchical solve and success rate against the full-space reference."""
    rows: dict[str, Any] = {}
    for mission in ("kuka-table", "icub-table"):
        for solver in names:
            problem = Problem.of(mission, "hqp", controller_options={"qp_solver": solver})
            engine = RolloutEngine(problem)
            controller, robot = engine.controller, engine.scenario.robot
            rng = np.random.default_rng(2)
            seconds, ok, compared, no_reference = [], 0, 0, 0
            for _ in range(states):
                q, qd = random_state(robot, rng, speed=0.3)
                torques, lo, hi, mass, low, up, spent = step_at(engine, q, qd, 0, 0.5)
                seconds.append(spent)
                if torques.failure is not None:
                    continue
                order = controller._order_indices[controller._pick(0.5)]
                reference = reference_levels(controller, engine.stack, order, lo, hi, mass, low, up)
                if reference is None:
                    no_reference += 1
                    continue
                compared += 1
                ok += int(levels_agree(controller.last_levels, reference, engine.stack, order))
            rows[f"{mission}/{solver}"] = {
                "nv": robot.nv,
                "levels": len(controller._order_indices[0]),
                "median_us_per_solve": 1e6 * float(np.median(seconds)),
                "success": f"{ok}/{states}",
                "compared": compared,
                "failed_steps": states - compared - no_reference,
                "no_reference": no_reference,
            }
            print(mission, solver, rows[f"{mission}/{solver}"], flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--states", type=int, default=1000, help="random states per mission (bounds)")
    parser.add_argument("--solver-states", type=int, default=200)
    parser.add_argument("--solvers", default="daqp,proxsuite,clarabel")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--parts", default="bounds,plants,solvers", help="parts to run (the rest kept from --json)")
    args = parser.parse_args()
    start = time.perf_counter()
    parts = set(args.parts.split(","))
    before = json.loads(args.json.read_text()) if args.json and args.json.exists() else {}
    out = {"machine": {"python": platform.python_version(), "processor": platform.processor()}}
    runs = {
        "bounds": lambda: bounds(args.states),
        "plants": plants,
        "solvers": lambda: solvers(args.solver_states, tuple(args.solvers.split(","))),
    }
    for part, run in runs.items():  # each part written as soon as it is done
        out[part] = run() if part in parts else before.get(part)
        out["wall_s"] = time.perf_counter() - start
        if args.json:
            args.json.write_text(json.dumps(out, indent=2) + "\n")
    if out["plants"]:
        print(json.dumps({k: v for k, v in out["plants"].items() if k != "rows"}, indent=2))


if __name__ == "__main__":
    main()
