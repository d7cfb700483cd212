"""Transfer to robots the profile never saw: nominal vs robust-to-dynamics vs robust-to-both.

For jaco-wall and kuka-table and each controller, three profiles are learned (seed 0, CMA-ES
from the mission's manual profile, 80 generations: the standard benchmark's manual rows):

* ``nominal``: on the nominal robot;
* ``robust-dynamics``: one profile scored on K plants drawn from the mission's dynamics space
  (``ContextLearning(K, space="dynamics")``: link masses and inertias, armature, friction, delay,
  torque noise; the mean over the K);
* ``robust-both``: the same over K contexts of the mission's goals and obstacles *and* its plants
  (``space="both"``; kuka-table declares no mission contexts, so it has no such row).

Each profile then runs on the 50 held-out plants of the dynamics space (never drawn while
learning), on the nominal mission, (i) in the Pinocchio simulator and (ii) in pybullet with the
same plant applied to its model (its links' masses and inertias, armature, friction, delay and
noise): feasible (pybullet: also no mesh contact), reached (feasible and the end effector ends
within the mission's 2 cm of its goal), fitness.

With ``--observer-gain K`` every controller learns and runs with the disturbance observer
(:mod:`softprio_qp.compensation`, ``observer_gain=K``): the rows with compensation. ``--mujoco``
also replays every plant in MuJoCo, ``--profiles`` picks the rows, ``--no-cost`` skips the timing,
``--replay-from`` runs an earlier table's profiles instead of learning them again, ``--option
KEY=VALUE`` gives a controller option to the controllers that take it (``velocity_horizon=3``:
the velocity bound that holds on a plant two periods late, the QP controllers'; with
``learn_observer_gain=true`` the gain is learned with the profile, from ``--observer-gain``)::

    python benchmarks/transfer.py --observer-gain 20 --profiles nominal,robust-dynamics --mujoco \
        --no-cost --json benchmarks/transfer_observer.json

It also times what the dynamics inputs cost: compiled episodes of the 50 held-out plants on the
nominal plant's library against 50 nominal episodes on the nominal library (one thread,
interleaved repeats, medians), per robot-step.

    python benchmarks/transfer.py --json benchmarks/transfer.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from softprio_qp import learn, scenarios
from softprio_qp.cli_support import option_value
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.contexts import ContextLearning, learning_base, space_of
from softprio_qp.controllers import for_scenario, make
from softprio_qp.problem import Problem
from softprio_qp.replay import replay
from softprio_qp.rollout import RolloutEngine

MISSIONS = ("jaco-wall", "kuka-table")
CONTROLLERS = ("uf", "uf-qp", "ghc", "hqp")
PROFILES = ("nominal", "robust-dynamics", "robust-both")


def _options(controller: str, gain: float, extra: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """The controller options of a row: the disturbance observer's gain, when it has one, and the
    ``--option`` values the controller takes (``velocity_horizon`` is the QP controllers' only;
    ``learn_observer_gain=true``, every controller's, learns the gain from ``--observer-gain``)."""
    own = {*make(controller).options(), "learn_observer_gain"}  # the observer's: every controller's
    options = {**({"observer_gain": gain} if gain else {}), **{k: v for k, v in (extra or {}).items() if k in own}}
    return options or None


def learn_profile(
    mission: str, controller: str, profile: str, optimizer: str, generations: int, k: int, gain: float = 0.0,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """One learned profile and what its run reported (with the observer at ``gain`` [1/s])."""
    scenario = scenarios.make(mission)
    contexts = None if profile == "nominal" else ContextLearning(k, space=profile.removeprefix("robust-"))
    start = time.perf_counter()
    problem = Problem.of(scenario, controller, controller_options=_options(controller, gain, extra))
    run = learn(problem, optimizer=optimizer, generations=generations, seed=0, init="auto", contexts=contexts)
    record: dict[str, Any] = {
        "params": run.params.tolist(),
        **({"learned": problem.learned_values(run.params)} if problem.learned else {}),
        "fitness": float(run.fitness),
        "feasible": bool(run.feasible),
        "wall_s": time.perf_counter() - start,
    }
    if run.contexts is not None:
        held = run.contexts["held_out"]
        record["held_out_feasible"] = f"{sum(held['feasible'])}/{len(held['feasible'])}"
    return record


def on_robot(
    mission: str, controller: str, params: list[float], index: int, gain: float = 0.0, mujoco: bool = False,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The profile on held-out plant ``index``: Pinocchio and pybullet (and MuJoCo)."""
    scenario = scenarios.make(mission)
    space = space_of(scenario, "dynamics")
    variant = space.variant(scenario, space.held_out()[index])
    options = _options(controller, gain, extra)
    report = replay(variant, controller, np.asarray(params), controller_options=options)
    pin_run = report.reference
    row = {"robot": index, "pinocchio": _cell(scenario, pin_run, pin_run.feasible, pin_run.reason)}
    row["pybullet"] = _replayed(scenario, report)
    row["path_rms_mm"] = 1e3 * report.path_rms_m
    if mujoco:
        whole = pin_run.steps == scenario.n_steps  # a whole episode serves as the reference
        other = replay(
            variant, controller, np.asarray(params), controller_options=options, sim="mujoco",
            reference=pin_run if whole else None,
        )  # fmt: skip
        row["mujoco"] = _replayed(scenario, other)
    return row


def _cell(scenario: Any, run: Any, feasible: bool, reason: str | None) -> dict[str, Any]:
    return {
        "feasible": bool(feasible),
        "reason": reason,
        "reached": bool(scenario.reached(feasible, run.end_effector)),
        "miss_cm": 100.0 * scenario.miss(run.end_effector),
        "fitness": float(run.fitness) if feasible else -1.0,
    }


def _replayed(scenario: Any, report: Any) -> dict[str, Any]:
    """The validation simulator's cell: feasible means no violated constraint and no contact."""
    run = report.replay
    feasible = bool(run.feasible and not report.replay_collides)
    return _cell(scenario, run, feasible, run.reason or ("mesh contact" if report.replay_collides else None))


def summary(rows: list[dict[str, Any]], sim: str) -> dict[str, Any]:
    """Counts over the robots in one simulator."""
    cells = [r[sim] for r in rows]
    return {
        "feasible": sum(c["feasible"] for c in cells),
        "reached": sum(c["reached"] for c in cells),
        "robots": len(cells),
        "mean_fitness": float(np.mean([c["fitness"] for c in cells])),
        "median_miss_cm": float(np.median([c["miss_cm"] for c in cells])),
    }


def cost(mission: str, controller: str, repeats: int) -> dict[str, Any]:
    """Per robot-step, compiled: 50 held-out plants on the nominal plant's library vs 50 nominal
    episodes on the nominal library (one thread, interleaved repeats, medians)."""
    scenario = scenarios.make(mission)
    built = for_scenario(scenario, controller)
    space = space_of(scenario, "dynamics")
    with_plant = CasadiRollout(
        Problem.of(learning_base(scenario, "dynamics"), built, stop_on_violation=False), threads=1
    )
    nominal = CasadiRollout(Problem.of(scenario, built, stop_on_violation=False), threads=1)
    params = RolloutEngine(Problem.of(scenario, built)).resolve_params("manual")
    held = space.held_out()
    plant_inputs = [with_plant.inputs_for(space.variant(scenario, c)) for c in held]
    nominal_inputs = [nominal.inputs_for(scenario)] * len(held)
    library, compile_s = with_plant.library, with_plant.compile_seconds
    times: dict[str, list[float]] = {"plant": [], "nominal": []}
    for _ in range(repeats):
        for name, engine, inputs in (("plant", with_plant, plant_inputs), ("nominal", nominal, nominal_inputs)):
            start = time.perf_counter()
            engine.evaluate([params] * len(held), inputs)
            times[name].append(time.perf_counter() - start)
    per_step = {k: 1e6 * float(np.median(v)) / (len(held) * scenario.n_steps) for k, v in times.items()}
    return {
        "us_per_robot_step_with_plant": per_step["plant"],
        "us_per_robot_step_nominal": per_step["nominal"],
        "ratio": per_step["plant"] / per_step["nominal"],
        # the 50 plants ran on the library built once: nothing was compiled again
        "one_library_for_all": with_plant.library == library and with_plant.compile_seconds == compile_s,
    }


def _learn_star(job: tuple[Any, ...]) -> dict[str, Any]:
    return learn_profile(*job)


def _robot_star(job: tuple[Any, ...]) -> dict[str, Any]:
    return on_robot(*job)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", default=",".join(MISSIONS))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--generations", type=int, default=80)
    parser.add_argument("--optimizer", default="cmaes")
    parser.add_argument("--contexts", type=int, default=8, help="K training plants (or contexts) per candidate")
    parser.add_argument("--robots", type=int, default=50, help="held-out plants each profile runs on")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5, help="repeats of the cost measurement")
    parser.add_argument("--json", default="runs/benchmarks/transfer.json")
    parser.add_argument("--profiles", default=",".join(PROFILES))
    parser.add_argument(
        "--observer-gain", type=float, default=0.0, help="learn and run with the disturbance observer at this K [1/s]"
    )
    parser.add_argument("--mujoco", action="store_true", help="also replay every plant in MuJoCo")
    parser.add_argument(
        "--option", action="append", default=[], metavar="KEY=VALUE",
        help="a controller option, given to the controllers that take it (e.g. velocity_horizon=3)",
    )  # fmt: skip
    parser.add_argument("--no-cost", action="store_true", help="skip the cost measurement")
    parser.add_argument(
        "--replay-from", default=None, help="run the profiles of this earlier JSON instead of learning them again"
    )
    args = parser.parse_args()
    missions, controllers = args.missions.split(","), args.controllers.split(",")
    extra = {k: option_value(v) for k, v in (item.split("=", 1) for item in args.option)}
    gain, sims = args.observer_gain, ("pinocchio", "pybullet", *(("mujoco",) if args.mujoco else ()))
    started = time.perf_counter()
    report: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "settings": {
            "generations": args.generations, "contexts": args.contexts, "robots": args.robots, "observer_gain": gain,
            "options": extra,
        },
    }  # fmt: skip
    if not args.no_cost:
        report["cost"] = {f"{m}/{c}": cost(m, c, args.repeats) for m in missions for c in ("uf", "ghc")}
        print(json.dumps(report["cost"], indent=2), flush=True)
    jobs = [
        (m, c, p, args.optimizer, args.generations, args.contexts, gain, extra)
        for m in missions
        for c in controllers
        for p in args.profiles.split(",")
        if p != "robust-both" or scenarios.make(m).contexts is not None
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        if args.replay_from is None:
            learned = dict(zip([j[:3] for j in jobs], pool.map(_learn_star, jobs)))
        else:  # the profiles (and their learning records) of an earlier table
            earlier = json.loads(Path(args.replay_from).read_text())["missions"]
            learned = {j[:3]: earlier[j[0]][j[1]][j[2]]["learning"] for j in jobs}
        print("learned", {"/".join(k): round(v["fitness"], 4) for k, v in learned.items()}, flush=True)
        robot_jobs = [
            (m, c, v["params"], i, gain, args.mujoco, extra)
            for (m, c, _), v in learned.items()
            for i in range(args.robots)
        ]
        rows = list(pool.map(_robot_star, robot_jobs, chunksize=4))
    table: dict[str, Any] = {}
    for n, ((m, c, p), record) in enumerate(learned.items()):
        mine = rows[n * args.robots : (n + 1) * args.robots]
        entry = {"learning": record, **{sim: summary(mine, sim) for sim in sims}}
        table.setdefault(m, {}).setdefault(c, {})[p] = {**entry, "robots": mine}
        print(m, c, p, *(entry[sim] for sim in sims), flush=True)
    report["missions"] = table
    report["wall_s"] = time.perf_counter() - started
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json} in {report['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
