import contextlib
import json
import socket
import warnings

import numpy as np
import pytest

from softprio_qp import (
    ConfigurationError,
    FramePositionTask,
    ReachingFitness,
    Scenario,
    UnknownNameError,
    learn,
    robots,
)
from softprio_qp.problem import Problem
from softprio_qp.run_config import Execution, Keep

REQUIRED_KEYS = {
    "scenario",
    "controller",
    "optimizer",
    "seed",
    "generations",
    "evaluations",
    "fitness",
    "feasible",
    "manual_fitness",
    "wall_time_s",
    "history",
    "params",
}


@pytest.fixture(scope="module")
def short(jaco_wall):
    return jaco_wall.with_horizon(4.0)


def test_short_learning_run_improves_and_writes_its_files(short, tmp_path):
    result = learn(short, generations=6, popsize=8, sigma0=0.5, seed=3, keep=Keep(out=tmp_path))
    assert result.feasible
    assert result.fitness > result.initial_fitness  # strictly better than where it started
    assert result.manual_fitness == pytest.approx(result.initial_fitness)  # init="manual"
    assert result.evaluations == 1 + 6 * 8
    content = json.loads((tmp_path / "result.json").read_text())
    assert REQUIRED_KEYS <= set(content)
    assert len(content["history"]) == 6 and {"best", "mean"} <= set(content["history"][0])
    assert content["fitness"] == pytest.approx(result.fitness)
    saved = np.load(tmp_path / "rollout.npz")
    np.testing.assert_allclose(saved["params"], content["params"])
    assert saved["q"].shape == (short.n_steps + 1, 9)
    best_of_history = max(h["best_so_far"] for h in content["history"])
    assert result.fitness == pytest.approx(max(best_of_history, result.initial_fitness))


def test_a_seed_fixes_the_run(short):
    tiny = short.with_horizon(1.0)
    a = learn(tiny, generations=3, popsize=6, seed=11, init="random", execution=Execution(backend="numpy"))
    b = learn(tiny, generations=3, popsize=6, seed=11, init="random", execution=Execution(backend="numpy"))
    c = learn(tiny, generations=3, popsize=6, seed=12, init="random", execution=Execution(backend="numpy"))
    np.testing.assert_array_equal(a.params, b.params)
    assert a.history == [dict(h, elapsed_s=a.history[i]["elapsed_s"]) for i, h in enumerate(b.history)]
    assert not np.array_equal(a.params, c.params)


def test_serial_process_pool_and_dask_give_the_same_run(short):
    """Same seed, three executors (serial, 2-process pool, real 2-worker Dask LocalCluster)."""
    tiny = short.with_horizon(1.0)
    kwargs = dict(generations=2, popsize=6, seed=5, init="random")
    serial = learn(tiny, **kwargs, execution=Execution(backend="numpy"))
    pooled = learn(tiny, **kwargs, execution=Execution(backend="numpy", workers=2, executor="process"))
    with socket.socket() as taken, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with contextlib.suppress(OSError):  # Dask's default port, held (another cluster): no warning
            taken.bind(("127.0.0.1", 8787))
            taken.listen()
        dask = learn(tiny, **kwargs, execution=Execution(backend="numpy", workers=2, executor="dask"))
    assert not [w for w in caught if "already in use" in str(w.message)]
    for other in (pooled, dask):
        np.testing.assert_array_equal(serial.params, other.params)
        assert serial.fitness == other.fitness
        assert [h["best"] for h in serial.history] == [h["best"] for h in other.history]
        assert serial.evaluations == other.evaluations == 1 + 2 * 6


def test_ctrl_c_keeps_the_best_so_far(short, tmp_path):
    def interrupt(report):
        if report.generation == 2:
            raise KeyboardInterrupt

    result = learn(
        short.with_horizon(1.0), generations=10, popsize=6, seed=1, callback=interrupt, keep=Keep(out=tmp_path)
    )
    assert result.interrupted and result.generations == 2
    content = json.loads((tmp_path / "result.json").read_text())
    assert content["interrupted"] is True and len(content["history"]) == 2


@pytest.mark.parametrize("backend", ["numpy", "casadi"])
def test_diverging_candidates_do_not_stop_learning(backend):
    jaco = robots.load("jaco")
    wild = FramePositionTask("j2s6s200_end_effector", [0.0, -0.63, 0.7], kp=1e6)
    scenario = Scenario(
        name="wild",
        robot=jaco,
        tasks=[wild],
        q0=[0.0, 2.9, 1.3, -2.07, 1.4, 0.0],
        horizon=0.5,
        end_effector="j2s6s200_end_effector",
        fitness=ReachingFitness([0, -0.63, 0.7], 100.0, 1e5),
        constraints=(),
        n_basis=3,
        controller_options={"uf": {"metric": "minimum-torque", "lam": 1e6}},
    )
    result = learn(scenario, generations=2, popsize=4, seed=0, init="random", execution=Execution(backend=backend))
    assert result.backend == backend
    assert result.generations == 2 and result.evaluations == 9
    assert result.fitness == -1.0 and result.reason == "diverged"


def test_bad_learning_options(short):
    with pytest.raises(UnknownNameError, match="Valid optimizers: casadi-gradient, cmaes"):
        learn(short, optimizer="cma-es", generations=1)
    with pytest.raises(ConfigurationError, match="init"):
        learn(short, init="zeros", generations=1)
    with pytest.raises(ConfigurationError, match="15 entries"):
        learn(short, init=np.zeros(4), generations=1)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(5))
def test_jaco_wall_40_generations_beats_the_manual_profile(jaco_wall, seed):
    """The issue's acceptance run (about a minute each): feasible and better than manual."""
    result = learn(jaco_wall, generations=40, seed=seed)
    assert result.feasible
    assert result.fitness > result.manual_fitness


def test_a_full_disk_leaves_the_previous_result_whole(jaco_wall, tmp_path, monkeypatch):
    import errno
    import json
    import os

    short = jaco_wall.with_horizon(0.5)
    result = learn(
        short,
        generations=1,
        popsize=4,
        seed=0,
        init="random",
        execution=Execution(backend="numpy"),
        keep=Keep(out=tmp_path),
    )
    before = {name: (tmp_path / name).read_bytes() for name in ("result.json", "rollout.npz")}

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left"):
        result.save(tmp_path)
    assert {name: (tmp_path / name).read_bytes() for name in before} == before
    assert json.loads(before["result.json"])["generations"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json", "rollout.npz"]  # no partial file


def test_an_executor_evaluates_compiled_candidates_too(jaco_wall):
    # `--executor dask` on the compiled backend: each worker loads the compiled library once and
    # evaluates its share; same run as the serial compiled one, and the record says who evaluated
    from concurrent.futures import ThreadPoolExecutor

    from softprio_qp.evaluation import CandidateEvaluator

    short = jaco_wall.with_horizon(2.0)
    kwargs = dict(generations=3, popsize=8, seed=4, init="random")
    serial = learn(short, **kwargs, execution=Execution(backend="casadi"))
    assert serial.backend == "casadi" and serial.executor == "threads"
    dask = learn(short, **kwargs, execution=Execution(backend="casadi", workers=2, executor="dask"))
    assert dask.backend == "casadi" and dask.executor == "dask"
    np.testing.assert_array_equal(serial.params, dask.params)
    assert [h["best"] for h in serial.history] == [h["best"] for h in dask.history]
    with ThreadPoolExecutor(2) as pool:
        auto = CandidateEvaluator(Problem.of(short, "uf"), executor=pool, workers=2, backend="auto")
        assert auto.backend == "casadi" and auto.executor_name == "ThreadPoolExecutor"
        candidates = list(np.random.default_rng(0).normal(0.0, 1.0, (4, 15)))
        here = CandidateEvaluator(Problem.of(short, "uf"), backend="casadi").map(candidates)
        assert [e.fitness for e in auto.map(candidates)] == [e.fitness for e in here]


def test_a_killed_pool_worker_is_replaced_and_loses_nothing(jaco_wall, tmp_path):
    import os
    import signal

    from softprio_qp.evaluation import CandidateEvaluator

    short = jaco_wall.with_horizon(0.5)
    kwargs = dict(generations=3, popsize=6, seed=7, init="random")
    serial = learn(short, **kwargs, execution=Execution(backend="numpy"))
    evaluators = []
    original = CandidateEvaluator.__init__

    def remember(self, *args, **kw):
        original(self, *args, **kw)
        evaluators.append(self)

    pools = []

    def kill_a_worker(report):
        pools.append(evaluators[-1]._executor)
        if report.generation == 1:  # before generation 2: one of the pool's processes dies
            os.kill(next(iter(pools[0]._processes)), signal.SIGKILL)

    CandidateEvaluator.__init__ = remember
    try:
        pooled = learn(
            short,
            callback=kill_a_worker,
            **kwargs,
            execution=Execution(backend="numpy", workers=2, executor="process"),
            keep=Keep(out=tmp_path),
        )
    finally:
        CandidateEvaluator.__init__ = original
    np.testing.assert_array_equal(pooled.params, serial.params)
    assert pooled.evaluations == serial.evaluations and pooled.generations == 3
    assert json.loads((tmp_path / "result.json").read_text())["generations"] == 3
    assert pools[1] is not pools[0] and pools[2] is pools[1]  # a fresh pool took over, once


def test_ctrl_c_during_restarts_stops_the_later_seeds_and_counts_only_complete_runs(jaco_wall, monkeypatch):
    from softprio_qp import learn_restarts, restarts

    short = jaco_wall.with_horizon(0.5)

    def ctrl_c_in_seed_1(problem, **job):
        def interrupt(report):
            if job["search"].seed == 1:
                raise KeyboardInterrupt

        return learn(problem, **job, callback=interrupt)

    monkeypatch.setattr(restarts, "learn", ctrl_c_in_seed_1)
    result = learn_restarts(
        short, "uf", restarts=4, seed=0, generations=2, popsize=4, init="random", execution=Execution(backend="numpy")
    )
    assert result.interrupted and [r.seed for r in result.runs] == [0, 1]  # seeds 2 and 3 never started
    assert result.runs[1].interrupted and not result.runs[0].interrupted
    summary = result.summary()
    assert summary["restarts"] == 1 and summary["interrupted_runs"] == 1
    assert summary["fitness_mean"] == result.runs[0].fitness
