"""Speed of the compiled (casadi) rollout backend against the numpy one, and of a whole run.

Measures, medians over repeats (the machine is shared and noisy: compare ratios of one run):

* ``uf`` per robot-step on jaco-wall and kuka-table: numpy (Pinocchio), casadi for one
  candidate on one thread, and casadi for a population of 15 mapped over 2 threads;
* the per-step cost of ``uf``, ``uf-qp``, ``ghc`` and ``hqp`` on both backends, and each compiled one's
  ratio to the compiled ``uf`` of the same run;
* early stop: a population from random starts on jaco-wall with and without it;
* ``softprio learn kuka-table --controller ghc --generations 80`` (cache filled);
* how the casadi cost grows with the number of tasks (1-6, Jaco) and the horizon
  (500-8000 steps);
* ``softprio learn jaco-wall --generations 80`` in-process: with an empty compile cache
  (compilation included) and again with the cache filled (time until the first generation
  starts, and the whole run);
* one rollout at a time on one core (what a gradient run, a per-context run and an exported
  controller do): compiled ``uf``, ``uf-qp``, ``ghc`` and ``hqp`` on jaco-wall without obstacles, in
  interleaved rounds with the same ``uf`` loop hand-written in C++ on Pinocchio when its binary
  is given (``--anchor``, built from the project's speed reference, ``shared/anchors/cpp_loop``);
* with ``--icub``: the 12-task icub-table, compiled ``ghc`` against compiled ``uf`` per
  robot-step, and ``softprio learn icub-table --controller ghc --generations G``.

    python benchmarks/compiled.py --json benchmarks/compiled.json --anchor ../anchor/uf_loop --icub
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from speed import median_time  # benchmarks/ is on the path when this script runs

from softprio_qp import RolloutEngine, controllers, learn, scenarios
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.problem import Problem
from softprio_qp.scenarios.jaco_wall import KP_CARTESIAN
from softprio_qp.tasks import FramePositionTask


def candidates(theta: np.ndarray, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [theta + rng.normal(0.0, 0.2, theta.size) for _ in range(n)]


def uf_speed(scenario, repeats: int, cache: Path) -> dict[str, float]:
    controller = controllers.for_scenario(scenario, "uf")
    engine = RolloutEngine(Problem.of(scenario, controller))
    theta = scenario.manual_for("uf")
    theta = np.zeros(engine.n_params) if theta is None else theta
    steps = scenario.n_steps
    one = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), threads=1, cache=cache)
    two = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), threads=2, cache=cache)
    population = candidates(theta, 15)
    engine.run(theta)
    one.evaluate([theta])
    two.evaluate(population)
    numpy_us = median_time(lambda: engine.run(theta), repeats) / steps * 1e6
    single_us = median_time(lambda: one.evaluate([theta]), repeats) / steps * 1e6
    mapped_us = median_time(lambda: two.evaluate(population), repeats) / steps / len(population) * 1e6
    return {
        "numpy_us": numpy_us,
        "casadi_1_candidate_1_thread_us": single_us,
        "casadi_15_candidates_2_threads_us": mapped_us,
        "speedup_mapped_vs_numpy": numpy_us / mapped_us,
        "step_instructions": one.step_instructions,
    }


def _start(scenario, name: str, n_params: int) -> np.ndarray:
    """The manual profile of ``name`` (uf's when it has none that fits), else zeros."""
    for key in (name, "uf"):
        manual = scenario.manual_for(key, n_params)
        if manual is not None:
            return manual
    return np.zeros(n_params)


def controllers_speed(name: str, repeats: int, cache: Path) -> dict[str, dict[str, float]]:
    """us per step of every controller: numpy (one rollout), and casadi per robot-step for 15
    candidates on 2 threads, in interleaved rounds; the ratio of each casadi figure to uf's."""
    free = scenarios.make(name)
    free.obstacles = []  # every controller runs the whole horizon
    out: dict[str, dict[str, float]] = {}
    runs = {}
    for ctrl in ("uf", "uf-qp", "ghc", "hqp"):
        controller = controllers.for_scenario(free, ctrl)
        engine = RolloutEngine(Problem.of(free, controller))
        compiled = CasadiRollout(Problem.of(free, controller, stop_on_violation=False), threads=2, cache=cache)
        theta = _start(free, ctrl, engine.n_params)
        population = candidates(theta, 15)
        engine.run(theta)
        compiled.evaluate(population)
        runs[ctrl] = (engine, compiled, theta, population)
    numpy_t: dict[str, list[float]] = {c: [] for c in runs}
    casadi_t: dict[str, list[float]] = {c: [] for c in runs}
    for _ in range(repeats):  # interleaved: the shared machine's bursts hit all alike
        for ctrl, (engine, compiled, theta, population) in runs.items():
            casadi_t[ctrl].append(median_time(lambda c=compiled, p=population: c.evaluate(p), 1))
            if len(numpy_t[ctrl]) < max(2, repeats // 3):
                numpy_t[ctrl].append(median_time(lambda e=engine, t=theta: e.run(t), 1))
    for ctrl in runs:
        out[ctrl] = {
            "numpy_us": float(np.median(numpy_t[ctrl])) / free.n_steps * 1e6,
            "casadi_15_candidates_2_threads_us": float(np.median(casadi_t[ctrl])) / free.n_steps / 15 * 1e6,
        }
    for ctrl in runs:
        out[ctrl]["ratio_to_uf"] = (
            out[ctrl]["casadi_15_candidates_2_threads_us"] / out["uf"]["casadi_15_candidates_2_threads_us"]
        )
    return out


def early_stop(repeats: int, cache: Path) -> dict[str, float]:
    """A population from ``--init random`` on jaco-wall (sigma 0.5 around 0, as ``learn`` draws
    it): its cost with and without dropping the failed candidates between chunks."""
    scenario = scenarios.make("jaco-wall")
    controller = controllers.for_scenario(scenario, "uf")
    full = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), threads=2, cache=cache)
    early = CasadiRollout(Problem.of(scenario, controller), threads=2, cache=cache, early_stop=True)
    rng = np.random.default_rng(0)
    population = [rng.normal(0.0, 0.5, full.n_params) * 4 for _ in range(15)]
    full.evaluate(population)
    early.evaluate(population)
    t_full = median_time(lambda: full.evaluate(population), repeats)
    t_early = median_time(lambda: early.evaluate(population), repeats)
    _, ran = early.accumulators(population)
    return {
        "horizon_s": t_full,
        "early_stop_s": t_early,
        "ratio": t_early / t_full,
        "feasible": int(sum(e.feasible for e in early.evaluate(population))),
        "mean_steps_run": float(np.mean(ran)),
        "horizon_steps": scenario.n_steps,
    }


def learn_wall(scenario: str, controller: str, generations: int) -> dict[str, float]:
    """Wall time of ``softprio learn SCENARIO --controller C --generations G`` in-process, cached."""
    learn(scenario, controller=controller, generations=1, seed=0)  # fills the cache
    start = time.perf_counter()
    result = learn(scenario, controller=controller, generations=generations, seed=0)
    return {
        "wall_s": time.perf_counter() - start,
        "fitness": result.fitness,
        "rollouts": result.evaluations,
        "backend": result.backend,  # type: ignore[dict-item]
    }


def task_scaling(repeats: int, cache: Path) -> dict[int, float]:
    """casadi us per robot-step of jaco-wall with 1-6 tasks (extra link-position tasks)."""
    base = scenarios.make("jaco-wall")
    extra = [
        FramePositionTask("j2s6s200_link_3", [0.0, -0.2, 0.6], kp=KP_CARTESIAN, duration=8.0, name="link 3"),
        FramePositionTask("j2s6s200_link_5", [-0.2, -0.4, 0.6], kp=KP_CARTESIAN, duration=8.0, name="link 5"),
        FramePositionTask("j2s6s200_link_6", [-0.1, -0.5, 0.65], kp=KP_CARTESIAN, duration=8.0, name="link 6"),
    ]
    ordered = [base.tasks[0], base.tasks[2], base.tasks[1], *extra]  # end-effector, posture, link 4, ...
    out = {}
    for n in range(1, 7):
        scenario = base.with_horizon(base.horizon)
        scenario.tasks = [t for t in ordered[:n]]
        for task in scenario.tasks:
            task.bind(scenario.robot)
        controller = controllers.for_scenario(scenario, "uf")
        compiled = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), threads=2, cache=cache)
        population = candidates(np.zeros(compiled.n_params), 15)
        compiled.evaluate(population)
        seconds = median_time(lambda c=compiled, p=population: c.evaluate(p), repeats)
        out[n] = seconds / scenario.n_steps / len(population) * 1e6
    return out


def horizon_scaling(repeats: int, cache: Path) -> dict[int, float]:
    base = scenarios.make("jaco-wall")
    controller = controllers.for_scenario(base, "uf")
    out = {}
    for steps in (500, 1000, 2000, 4000, 8000):
        scenario = base.with_horizon(steps * base.dt)
        compiled = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), threads=2, cache=cache)
        population = candidates(base.manual_for("uf"), 15)
        compiled.evaluate(population)
        seconds = median_time(lambda c=compiled, p=population: c.evaluate(p), repeats)
        out[steps] = seconds / steps / len(population) * 1e6
    return out


def learning_run(generations: int) -> dict[str, float]:
    import os

    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as empty:
        os.environ["SOFTPRIO_CACHE"] = empty
        try:
            for label in ("fresh_cache", "cached"):
                marks: list[float] = []
                start = time.perf_counter()
                result = learn(
                    "jaco-wall",
                    generations=generations,
                    seed=0,
                    callback=lambda r, marks=marks: marks.append(time.perf_counter()),
                )
                wall = time.perf_counter() - start
                per_generation = float(np.median(np.diff(marks)))
                out[f"{label}_wall_s"] = wall
                out[f"{label}_start_s"] = marks[0] - start - per_generation  # until generation 1 begins
                out[f"{label}_rollouts"] = result.evaluations
                out[f"{label}_fitness"] = result.fitness
                out["backend"] = result.backend  # type: ignore[assignment]
        finally:
            os.environ.pop("SOFTPRIO_CACHE", None)
    return out


def _pinned(core: int = 0) -> set[int]:
    """Pin this process to one core (returns the previous set, for restoring)."""
    import os

    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {core})
    return before


def one_rollout(repeats: int, cache: Path, anchor: str | None, anchor_model: str | None) -> dict[str, object]:
    """us per step of one rollout at a time on one core (jaco-wall, obstacles removed): the
    compiled uf / uf-qp / ghc / hqp and the C++ anchor, interleaved rounds (the median of each)."""
    import os
    import subprocess

    free = scenarios.make("jaco-wall")
    free.obstacles = []
    engines = {}
    for ctrl in ("uf", "uf-qp", "ghc", "hqp"):
        controller = controllers.for_scenario(free, ctrl)
        compiled = CasadiRollout(Problem.of(free, controller, stop_on_violation=False), threads=1, cache=cache)
        theta = _start(free, ctrl, compiled.n_params)
        compiled.evaluate([theta])
        engines[ctrl] = (compiled, theta)
    before = _pinned(0)
    samples: dict[str, list[float]] = {name: [] for name in (*engines, "anchor_cpp")}
    try:
        for _ in range(repeats):
            for ctrl, (compiled, theta) in engines.items():
                seconds = median_time(lambda c=compiled, t=theta: c.evaluate([t]), 5)
                samples[ctrl].append(seconds / free.n_steps * 1e6)
            if anchor and anchor_model:
                out = subprocess.run(["taskset", "-c", "0", anchor, anchor_model], capture_output=True, text=True)
                samples["anchor_cpp"].append(json.loads(out.stdout)["floor_cpp_uf_step_us_median"])
    finally:
        os.sched_setaffinity(0, before)
    result: dict[str, object] = {k: (float(np.median(v)) if v else None) for k, v in samples.items()}
    result["ghc_over_uf_qp"] = result["ghc"] / result["uf-qp"]  # type: ignore[operator]
    result["hqp_over_ghc"] = result["hqp"] / result["ghc"]  # type: ignore[operator]
    if result["anchor_cpp"] is not None:
        result["uf_over_anchor"] = result["uf"] / result["anchor_cpp"]  # type: ignore[operator]
    result["rounds"] = samples
    return result


def icub_ghc(repeats: int, generations: int) -> dict[str, object]:
    """icub-table (12 tasks, 20 joints): compiled ghc and uf per robot-step (16 candidates on 2
    threads, interleaved), quiet and with a second process loading a core (a busy loop), the
    compile time of ghc, and a whole ghc learning run (cache filled)."""
    scenario = scenarios.make("icub-table")
    engines, compile_s = {}, {}
    for ctrl in ("uf", "ghc"):
        controller = controllers.for_scenario(scenario, ctrl)
        start = time.perf_counter()
        compiled = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), threads=2)
        compile_s[ctrl] = compiled.compile_seconds if not compiled.cached else time.perf_counter() - start
        population = candidates(_start(scenario, ctrl, compiled.n_params), 16)
        compiled.evaluate(population)
        engines[ctrl] = (compiled, population)
    quiet = _interleaved(engines, repeats, scenario.n_steps)
    with _busy_core():
        loaded = _interleaved(engines, repeats, scenario.n_steps)
    run = learn_wall("icub-table", "ghc", generations)
    return {
        "us_per_robot_step": quiet,
        "ghc_over_uf": quiet["ghc"] / quiet["uf"],
        "loaded_us_per_robot_step": loaded,
        "loaded_ghc_over_uf": loaded["ghc"] / loaded["uf"],
        "compile_s": compile_s,
        "learn_generations": generations,
        "learn": run,
    }


def _interleaved(engines: dict, repeats: int, n_steps: int) -> dict[str, float]:
    """us per robot-step of each engine's population, the median of interleaved rounds."""
    samples: dict[str, list[float]] = {c: [] for c in engines}
    for _ in range(repeats):
        for ctrl, (compiled, population) in engines.items():
            seconds = median_time(lambda c=compiled, p=population: c.evaluate(p), 1)
            samples[ctrl].append(seconds / n_steps / len(population) * 1e6)
    return {c: float(np.median(v)) for c, v in samples.items()}


@contextlib.contextmanager
def _busy_core():
    """A second process spinning on one core for as long as the block runs."""
    import subprocess
    import sys

    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        yield
    finally:
        spinner.kill()
        spinner.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--generations", type=int, default=80)
    parser.add_argument(
        "--json",
        default="runs/benchmarks/compiled.json",
        help="where to write the figures (benchmarks/compiled.json is the committed record: pass it to refresh)",
    )
    parser.add_argument("--anchor", help="the C++ uf loop's binary (shared/anchors/cpp_loop), for the one-rollout row")
    parser.add_argument("--anchor-model", default="jaco.txt", help="the model file the anchor reads")
    parser.add_argument("--icub", action="store_true", help="also the icub-table ghc rows (compiles for minutes)")
    parser.add_argument("--only", choices=("one-rollout", "icub"), help="run only this section")
    args = parser.parse_args()
    if args.only:
        report_only: dict[str, object] = {}
        with tempfile.TemporaryDirectory() as tmp:
            if args.only == "one-rollout":
                report_only["one_rollout_us_per_step"] = one_rollout(
                    args.repeats, Path(tmp), args.anchor, args.anchor_model
                )
            else:
                report_only["icub_ghc"] = icub_ghc(args.repeats, args.generations)
        print(json.dumps(report_only, indent=2))
        _merge(args.json, report_only)
        return
    report: dict[str, object] = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()}
    }
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp)
        uf = {name: uf_speed(scenarios.make(name), args.repeats, cache) for name in ("jaco-wall", "kuka-table")}
        report["uf_us_per_robot_step"] = uf
        print("uf, us per robot-step (medians):")
        for name, row in uf.items():
            print(
                f"  {name:<11s} numpy {row['numpy_us']:6.1f} | casadi 1 cand. 1 thread "
                f"{row['casadi_1_candidate_1_thread_us']:5.2f} | casadi 15 cand. 2 threads "
                f"{row['casadi_15_candidates_2_threads_us']:5.2f} | speed-up {row['speedup_mapped_vs_numpy']:.0f}x"
            )
        ctrl = {name: controllers_speed(name, args.repeats, cache) for name in ("jaco-wall", "kuka-table")}
        report["controllers_us_per_step"] = ctrl
        print("controllers, us per step: numpy one rollout | casadi per robot-step, 15 candidates, 2 threads:")
        for name, rows in ctrl.items():
            for c, row in rows.items():
                print(
                    f"  {name:<11s} {c:<6s} numpy {row['numpy_us']:6.1f} | casadi "
                    f"{row['casadi_15_candidates_2_threads_us']:5.2f} ({row['ratio_to_uf']:.2f}x uf)"
                )
        stop = early_stop(args.repeats, cache)
        report["early_stop_jaco_wall_random"] = stop
        print(
            f"early stop, jaco-wall, 15 random candidates: horizon {stop['horizon_s'] * 1e3:.1f} ms, early stop "
            f"{stop['early_stop_s'] * 1e3:.1f} ms = {stop['ratio']:.2f}x ({stop['feasible']} feasible, "
            f"{stop['mean_steps_run']:.0f} of {stop['horizon_steps']} steps run on average)"
        )
        tasks = task_scaling(args.repeats, cache)
        report["casadi_uf_tasks_us_per_robot_step"] = tasks
        print(
            "casadi uf, jaco, 15 candidates on 2 threads, by number of tasks: "
            + ", ".join(f"{n}: {v:.2f}" for n, v in tasks.items())
        )
        horizons = horizon_scaling(args.repeats, cache)
        report["casadi_uf_horizon_us_per_robot_step"] = horizons
        print("casadi uf, jaco-wall, by horizon [steps]: " + ", ".join(f"{n}: {v:.2f}" for n, v in horizons.items()))
        single = one_rollout(args.repeats, cache, args.anchor, args.anchor_model)
        report["one_rollout_us_per_step"] = single
        print(
            "one rollout on one core, us per step: "
            + ", ".join(f"{k} {v:.2f}" for k, v in single.items() if isinstance(v, float))
        )
    if args.icub:
        report["icub_ghc"] = icub_ghc(args.repeats, args.generations)
        print(f"icub-table: {json.dumps(report['icub_ghc'])}")
    ghc = learn_wall("kuka-table", "ghc", args.generations)
    report["learn_kuka_table_ghc"] = {"generations": args.generations, **ghc}
    print(
        f"softprio learn kuka-table --controller ghc --generations {args.generations}: {ghc['wall_s']:.1f} s "
        f"({ghc['backend']}), fitness {ghc['fitness']:.4f}"
    )
    run = learning_run(args.generations)
    report["learn_jaco_wall"] = {"generations": args.generations, **run}
    print(
        f"softprio learn jaco-wall --generations {args.generations}: fresh cache {run['fresh_cache_wall_s']:.1f} s "
        f"(learning starts after {run['fresh_cache_start_s']:.1f} s), cached {run['cached_wall_s']:.1f} s "
        f"(starts after {run['cached_start_s']:.2f} s); fitness {run['cached_fitness']:.4f}"
    )
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


def _merge(path: str, part: dict[str, object]) -> None:
    """Write ``part`` into the JSON record at ``path``, keeping its other sections."""
    target = Path(path)
    record = json.loads(target.read_text()) if target.is_file() else {}
    record.update(part)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
