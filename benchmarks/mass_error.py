"""The final miss on a robot whose every body is 20 % lighter, or 20 % heavier, with and without
the disturbance observer, in Pinocchio, pybullet and MuJoCo.

Reads the robust-dynamics profiles of ``benchmarks/transfer.py``'s two tables: the one learned
without compensation (``--transfer``) and the one learned with it (``--observer``, its
``settings.observer_gain``), and runs, for ``--mission`` and ``--controller``:

* today's profile as it is (no observer: the transfer page's 6.6 and 9.2 cm for jaco-wall uf-qp);
* today's profile with the observer switched on (nothing learned again);
* the profile learned with the observer.

    python benchmarks/mass_error.py --json benchmarks/mass_error.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from softprio_qp import scenarios
from softprio_qp.plant import Plant
from softprio_qp.replay import replay

SCALES = (0.8, 1.0, 1.2)


def on_plant(mission: str, controller: str, params: np.ndarray, gain: float, scale: float) -> dict[str, Any]:
    """The profile on the robot with every body scaled by ``scale``: per simulator, feasible and
    the final miss [cm]."""
    scenario = scenarios.make(mission)
    variant = dataclasses.replace(scenario, plant=Plant.of(scenario.robot, mass_scale=scale))
    options = {"observer_gain": gain} if gain else None
    bullet = replay(variant, controller, params, controller_options=options)
    reference = bullet.reference if bullet.reference.steps == scenario.n_steps else None
    mujoco = replay(variant, controller, params, controller_options=options, sim="mujoco", reference=reference)
    cells = {"pinocchio": (bullet.reference, False), "pybullet": (bullet.replay, bullet.replay_collides)}
    cells["mujoco"] = (mujoco.replay, mujoco.replay_collides)
    return {
        sim: {"feasible": bool(run.feasible and not touched), "miss_cm": 100.0 * scenario.miss(run.end_effector)}
        for sim, (run, touched) in cells.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transfer", default="benchmarks/transfer.json")
    parser.add_argument("--observer", default="benchmarks/transfer_observer.json")
    parser.add_argument("--mission", default="jaco-wall")
    parser.add_argument("--controller", default="uf-qp")
    parser.add_argument("--json", default="runs/benchmarks/mass_error.json")
    args = parser.parse_args()
    today = json.loads(Path(args.transfer).read_text())["missions"][args.mission][args.controller]
    learned = json.loads(Path(args.observer).read_text())
    gain = float(learned["settings"]["observer_gain"])
    mine = learned["missions"][args.mission][args.controller]["robust-dynamics"]
    profiles = {
        "today's robust profile": (np.asarray(today["robust-dynamics"]["learning"]["params"]), 0.0),
        "today's robust profile + observer": (np.asarray(today["robust-dynamics"]["learning"]["params"]), gain),
        "robust profile learned with the observer": (np.asarray(mine["learning"]["params"]), gain),
    }
    table = {
        name: {str(s): on_plant(args.mission, args.controller, p, k, s) for s in SCALES}
        for name, (p, k) in profiles.items()
    }
    for name, row in table.items():
        print(name, json.dumps(row))
    report = {"mission": args.mission, "controller": args.controller, "observer_gain": gain, "profiles": table}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
