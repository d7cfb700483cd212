"""The Talos on its feet: one control step of ``talos-table`` for ``uf-qp`` and ``hqp``, timed.

Per control step, over the manual profile's episode (200 steps, two 6-D sole contacts, the hand,
centre of mass, angular momentum and posture tasks, torque and joint bounds), the median of
``--repeats`` episodes:

* ``controller``: the tasks' update and the controller's torques from the step's one pass of the
  dynamics (what TSID's ``computeProblemData`` + solve does);
* ``robot-step``: the whole step, the dynamics pass, the controller, the constrained dynamics of
  the simulator and the contact checks, the constraint log.

Both on the numpy backend (contacts have no compiled form yet), one core. For scale, TSID 1.10
takes about 220 us per control step from Python on this kind of machine for a Talos with two
6-D sole contacts, CoM, hand and posture tasks (issue 34; TSID is not on PyPI, so it is not run
here). The size of ``uf-qp``'s QP is printed beside it.

    python benchmarks/standing.py --json benchmarks/standing.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from softprio_qp import scenarios
from softprio_qp.controllers.contact_qp import ContactQP
from softprio_qp.problem import Problem
from softprio_qp.rollout import RolloutEngine

MISSION = "talos-table"


class _Timed:
    """A controller's ``torques`` with the seconds of each call kept in :attr:`seconds`."""

    def __init__(self, torques: Any) -> None:
        self.inner, self.seconds = torques, []  # type: ignore[var-annotated]

    def __call__(self, *args: Any) -> Any:
        start = time.perf_counter()
        out = self.inner(*args)
        self.seconds.append(time.perf_counter() - start)
        return out


def time_controller(controller: str, repeats: int) -> dict[str, Any]:
    """Median microseconds per control step and per robot-step over ``repeats`` episodes."""
    engine = RolloutEngine(Problem.of(MISSION, controller))
    engine.run("manual")  # warm: imports, the QP solver's first call
    timed = _Timed(engine.controller.torques)
    engine.controller.torques = timed  # type: ignore[method-assign]
    update = _Timed(engine.stack.update)
    engine.stack.update = update  # type: ignore[method-assign]
    per_step, per_control, fitness = [], [], 0.0
    for _ in range(repeats):
        timed.seconds.clear()
        update.seconds.clear()
        start = time.perf_counter()
        result = engine.run("manual")
        per_step.append((time.perf_counter() - start) / result.steps)
        per_control.append((sum(timed.seconds) + sum(update.seconds)) / result.steps)
        fitness = result.fitness
    row = {
        "controller_us": 1e6 * float(np.median(per_control)),
        "robot_step_us": 1e6 * float(np.median(per_step)),
        "steps": result.steps,
        "feasible": bool(result.feasible),
        "fitness": fitness,
    }
    print(controller, {k: round(v, 1) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    return row


def qp_size() -> dict[str, int]:
    """Variables, equality and inequality rows of ``uf-qp``'s step QP on the mission."""
    mission = scenarios.make(MISSION)
    contact = ContactQP(mission.robot, mission.contacts)
    nv, n_f = mission.robot.nv, contact.n_wrench
    base = int(np.count_nonzero(~contact.actuated))
    return {
        "variables": nv + n_f,
        "equalities": base + n_f,
        "torque_rows": int(np.count_nonzero(contact.actuated)),
        "contact_condition_rows": int(contact.cone.shape[0]),
        "variable_bounds": nv,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    out = {
        "mission": MISSION,
        "backend": "numpy",
        "python": platform.python_version(),
        "repeats": args.repeats,
        "tsid_reference_us": 220.0,
        "uf_qp_size": qp_size(),
        "controllers": {c: time_controller(c, args.repeats) for c in ("uf-qp", "hqp")},
    }
    print(json.dumps(out["uf_qp_size"]))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
