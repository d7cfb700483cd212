"""The humanoid at scale: icub-table's per-step cost by number of tasks and DOF on both backends,
and learning with uf, uf-qp and ghc (manual vs learned, wall time).

Cost per robot-step (median of ``--repeats``):

* compiled: a population of 16 candidates on 2 threads, per candidate-step, and one candidate
  on one thread; the compilation time (a cold cache) beside it;
* numpy: one rollout of the manual profile on Pinocchio, per step.

By tasks: the first 6 to 12 tasks of icub-table on the 20-joint iCub. By DOF: the six arm tasks
(hands, elbows, wrists) on the iCub with the neck locked (17 joints) and the neck and torso
locked (14 joints; the chest is then part of the fixed base).

Learning: ``softprio learn icub-table`` with ``uf`` (compiled), ``uf-qp`` (compiled, DAQP) for
``--generations``, and ``ghc`` with the ranking parametrisation on the numpy backend for
``--ghc-generations`` on 2 worker processes (compiled, its 80-generation learn is
``python benchmarks/compiled.py --only icub``). ``--learning-only`` into an existing file keeps
its cost tables and replaces its learning rows.

    python benchmarks/icub.py --json benchmarks/icub.json
    python benchmarks/icub.py --learning-only --controllers ghc --ghc-generations 20 --json benchmarks/icub_ghc.json
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from softprio_qp import learn, robots
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.controllers import for_scenario
from softprio_qp.problem import Problem
from softprio_qp.robots import ICUB_LEG_JOINTS, example_robot_data_dir, example_robot_urdf, from_urdf
from softprio_qp.rollout import RolloutEngine
from softprio_qp.run_config import Execution
from softprio_qp.scenarios import icub_table as it
from softprio_qp.scenarios.base import Scenario

ARM_TASKS = ("right hand", "left hand", "right elbow out", "left elbow out", "right wrist", "left wrist")
NECK = ("neck_pitch", "neck_roll", "neck_yaw")
TORSO = ("torso_pitch", "torso_roll", "torso_yaw")


def icub_variant(locked: tuple[str, ...]) -> robots.Robot:
    """The iCub with more joints locked (links fixed to the world are not covered)."""
    return from_urdf(
        example_robot_urdf("icub_description/robots/icub.urdf"), name=f"icub-{20 - len(locked)}",
        package_dirs=[example_robot_data_dir()], locked_joints=ICUB_LEG_JOINTS + locked,
        armature=[a for a, n in zip(robots.ICUB_ARMATURE, robots.load("icub").joint_names) if n not in locked],
        sphere_spacing=0.03,
    )  # fmt: skip


def scenario_with(robot: robots.Robot, names: tuple[str, ...], horizon: float) -> Scenario:
    """icub-table's tasks ``names`` on ``robot`` (the manual profile's rows of those tasks)."""
    base = it.icub_table_scenario(horizon=horizon)
    tasks = {t.name: t for t in it.icub_tasks(robot)}
    rows = it.MANUAL_UF.reshape(len(it.TASK_NAMES), -1)
    manual = np.concatenate([rows[it.TASK_NAMES.index(n)] for n in names])
    links = [c.link for c in robot.cover.capsules]
    pairs = [p for p in it.SELF_COLLISION if p[0] in links and p[1] in links]
    return Scenario(
        f"icub-{robot.nv}dof-{len(names)}tasks", robot, [tasks[n] for n in names], it.home(robot), base.fitness,
        "r_hand", horizon=horizon, dt=base.dt, obstacles=base.obstacles, self_collision=pairs,
        fitness_frames=("l_hand",), manual_params={"uf": manual}, joint_damping=it.JOINT_DAMPING,
        controller_options=base.controller_options,
    )  # fmt: skip


def costs(scenario: Scenario, repeats: int) -> dict[str, float]:
    controller = for_scenario(scenario, "uf")
    manual = scenario.manual_for("uf")
    rng = np.random.default_rng(0)
    population = [manual + rng.normal(0, 0.3, manual.size) for _ in range(16)]
    with tempfile.TemporaryDirectory() as cache:
        start = time.perf_counter()
        engine = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), threads=2, cache=cache)
        compile_s = time.perf_counter() - start
        single = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), threads=1, cache=cache)
        pop, one = [], []
        for _ in range(repeats):
            t = time.perf_counter()
            engine.evaluate(population)
            pop.append((time.perf_counter() - t) / (16 * scenario.n_steps))
            t = time.perf_counter()
            single.evaluate([manual])
            one.append((time.perf_counter() - t) / scenario.n_steps)
    short = scenario.with_horizon(2.0)
    numpy_engine = RolloutEngine(Problem.of(short, for_scenario(short, "uf"), stop_on_violation=False))
    steps = []
    for _ in range(max(1, repeats // 2)):
        t = time.perf_counter()
        numpy_engine.run(short.manual_for("uf"))
        steps.append((time.perf_counter() - t) / short.n_steps)
    return {
        "dof": scenario.robot.nv, "tasks": len(scenario.tasks), "compile_s": compile_s,
        "compiled_pop16_2threads_us": 1e6 * float(np.median(pop)), "compiled_1_us": 1e6 * float(np.median(one)),
        "numpy_us": 1e6 * float(np.median(steps)),
    }  # fmt: skip


def learning(generations: int, ghc_generations: int, controllers: list[str]) -> list[dict[str, object]]:
    rows = []
    ghc = Problem.of("icub-table", "ghc", controller_options={"pairs": "ranking"})
    for controller, problem, kwargs in (
        ("uf", "icub-table", {"generations": generations}),
        ("uf-qp", "icub-table", {"generations": generations}),
        (
            "ghc",
            ghc,
            {
                "generations": ghc_generations,
                "execution": Execution(backend="numpy", workers=2),
                "popsize": 8,
                "init": "random",
            },
        ),  # fmt: skip
    ):
        if controller not in controllers:
            continue
        start = time.perf_counter()
        result = learn(problem, controller if isinstance(problem, str) else None, seed=0, **kwargs)
        rows.append(
            {
                "controller": controller,
                "backend": result.backend,
                "generations": result.generations,
                "rollouts": result.evaluations,
                "wall_s": time.perf_counter() - start,
                "manual": result.manual_fitness,
                "initial": result.initial_fitness,
                "learned": result.fitness,
                "feasible": result.feasible,
                "reason": result.reason,
            }  # fmt: skip
        )
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--generations", type=int, default=80)
    parser.add_argument("--ghc-generations", type=int, default=4)
    parser.add_argument("--controllers", nargs="+", default=["uf", "uf-qp", "ghc"], help="who learns")
    parser.add_argument("--learning-only", action="store_true", help="skip the cost tables")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    icub = robots.load("icub")
    by_tasks: list[dict[str, float]] = []
    by_dof: list[dict[str, float]] = []
    if args.learning_only:  # into an existing file: its cost tables are kept, its learning replaced
        learned = learning(args.generations, args.ghc_generations, args.controllers)
        if args.json:
            payload = json.loads(args.json.read_text()) if args.json.exists() else {}
            payload |= {"learning_args": vars(args) | {"json": str(args.json)}, "learning": learned}
            args.json.write_text(json.dumps(payload, indent=2) + "\n")
        return
    for n in range(6, 13):
        by_tasks.append(costs(scenario_with(icub, it.TASK_NAMES[:n], it.HORIZON), args.repeats))
        print(by_tasks[-1], flush=True)
    for locked in ((), NECK, NECK + TORSO):
        robot = icub if not locked else icub_variant(locked)
        by_dof.append(costs(scenario_with(robot, ARM_TASKS, it.HORIZON), args.repeats))
        print(by_dof[-1], flush=True)
    learned = learning(args.generations, args.ghc_generations, args.controllers)
    if args.json:
        payload = {"args": vars(args) | {"json": str(args.json)}, "by_tasks": by_tasks, "by_dof": by_dof,
                   "learning": learned}  # fmt: skip
        args.json.write_text(json.dumps(payload, indent=2) + "\n")


if __name__ == "__main__":
    main()
