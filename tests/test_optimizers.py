"""Every optimiser behind the same contract; checkpoints; Dask fault tolerance."""

from __future__ import annotations

import os
import signal
from concurrent.futures import Executor
from pathlib import Path

import numpy as np
import pytest

from softprio_qp import ConfigurationError, UnknownNameError, learn, optimizers
from softprio_qp.learn import load_checkpoint
from softprio_qp.optimizers import Optimizer, Searcher
from softprio_qp.optimizers.gradient import CasadiGradient
from softprio_qp.records import Evaluation
from softprio_qp.run_config import Execution, Keep

OPTIMUM = np.array([1.0, -0.5, 0.25, 2.0, 0.0, -1.5])
POPULATION = ["cmaes", "cmaes-constrained", "nevergrad:NGOpt", "nevergrad:TBPSA", "nevergrad:DE"]


def loss(x: np.ndarray) -> float:
    """A shifted, mildly ill-conditioned quadratic with its minimum 0 at OPTIMUM."""
    d = np.asarray(x) - OPTIMUM
    return float(np.sum(np.arange(1, 7) * d**2))


def as_evaluation(value: float) -> Evaluation:
    margins = {"collision": 1.0, "joint-limit": 1.0, "torque-limit": 1.0, "velocity-limit": 1.0}
    return Evaluation(-value, -value, True, None, margins, 1)


def test_every_packaged_optimizer_is_in_the_contract():
    packaged = {n for n in optimizers.REGISTRY.names() if optimizers.resolve(n).__module__.startswith("softprio_qp.")}
    assert packaged == {
        "cmaes",
        "cmaes-constrained",
        "cmaes-1p1-constrained",
        "casadi-gradient",
        "cmaes+gradient",
        "cmaes-1p1-constrained+gradient",
    }
    assert "nevergrad:<Name>" in optimizers.names()


@pytest.mark.parametrize("name", POPULATION)
def test_population_optimizer_finds_the_optimum_of_a_quadratic(name):
    generations, popsize = 150, 10
    opt = optimizers.make(name, x0=np.zeros(6), sigma0=0.5, seed=1, popsize=popsize, budget=generations * popsize)
    assert opt.popsize == popsize
    for _ in range(generations):
        candidates = opt.ask()
        assert len(candidates) == popsize
        opt.tell(candidates, [as_evaluation(loss(c)) for c in candidates])
    x, value = opt.best
    assert value == pytest.approx(loss(x))
    # 1500 evaluations: CMA-ES converges to machine-level loss, TBPSA (built for noise) and
    # DE more slowly
    tolerance = {"nevergrad:TBPSA": 0.01, "nevergrad:DE": 0.05}.get(name, 1e-6)
    assert value < tolerance
    assert np.abs(x - OPTIMUM).max() < 10 * np.sqrt(tolerance)


def test_gradient_optimizer_finds_the_optimum_of_a_quadratic():
    opt = CasadiGradient(optimizers.Start(np.zeros(6), 0.5, 0))

    def problem(x):
        value = loss(x)
        return value, 2 * np.arange(1, 7) * (x - OPTIMUM), as_evaluation(value)

    iterations = []
    opt.run(problem, 50, lambda points, evaluations: iterations.append(len(evaluations)))
    x, value = opt.best
    np.testing.assert_allclose(x, OPTIMUM, atol=1e-5)
    assert sum(iterations) == opt.forward_passes == opt.backward_passes
    assert not hasattr(opt, "ask") and not hasattr(opt, "tell")  # self-driven: no ask/tell to misuse
    assert isinstance(opt, Searcher) and not isinstance(opt, Optimizer)


@pytest.mark.parametrize("name", [*POPULATION, "casadi-gradient"])
def test_every_optimizer_improves_a_short_jaco_wall_run(jaco_wall, name):
    short = jaco_wall.with_horizon(3.0)
    result = learn(short, optimizer=name, generations=8, popsize=8, sigma0=0.5, seed=0)
    assert result.fitness > result.initial_fitness, name
    assert result.feasible
    # no optimiser writes into the folder it runs in (pycma's loggers would make outcmaes/)
    assert not list(Path.cwd().iterdir()), f"{name} wrote {sorted(p.name for p in Path.cwd().iterdir())}"


def test_unknown_nevergrad_name_lists_close_ones():
    with pytest.raises(UnknownNameError, match="Did you mean 'NGOpt'"):
        optimizers.make("nevergrad:NGOptt", x0=np.zeros(3), sigma0=0.5, seed=0)


def test_constrained_cmaes_needs_an_evaluation_per_candidate():
    opt = optimizers.make("cmaes-constrained", x0=np.zeros(4), sigma0=0.5, seed=0)
    candidates = opt.ask()
    with pytest.raises(ConfigurationError, match="margins"):
        opt.tell(candidates, [as_evaluation(0.0)])


def test_constrained_cmaes_moves_towards_feasibility():
    """With g(x) = 1 - x0 <= 0 (margin x0 - 1) and loss |x|^2 / 10 the optimum is x = (1, 0, ...)."""
    opt = optimizers.make("cmaes-constrained", x0=np.zeros(4), sigma0=0.5, seed=2, constraints=("collision",))
    for _ in range(150):
        candidates = opt.ask()
        opt.tell(candidates, [_constrained_quadratic(c) for c in candidates])
    x, value = opt.best
    assert x[0] >= 1.0 and value == pytest.approx(0.1, abs=0.002)


def _constrained_quadratic(c: np.ndarray) -> Evaluation:
    """Loss |x|^2 / 10 under g(x) = 1 - x0 <= 0 (margin x0 - 1, in cm): optimum (1, 0, ...)."""
    margin = (c[0] - 1.0) * 0.01  # in metres: the collision scale is 1 cm
    value = float(np.sum(c**2)) / 10
    feasible = bool(margin >= 0)
    return Evaluation(-value if feasible else -1.0, -value, feasible, None, {"collision": margin}, 1)


def test_one_plus_one_constrained_finds_the_constrained_optimum_from_an_infeasible_start():
    opt = optimizers.make("cmaes-1p1-constrained", x0=np.zeros(4), sigma0=0.5, seed=3, constraints=("collision",))
    assert opt.popsize == 1
    parents = []
    for _ in range(1500):
        candidates = opt.ask()
        assert len(candidates) == 1
        opt.tell(candidates, [_constrained_quadratic(candidates[0])])
        parents.append((opt.feasible, opt.x.copy()))
    # the start is infeasible: it searched for feasibility first, then never left it
    assert not parents[0][0]
    became = next(i for i, (feasible, _) in enumerate(parents) if feasible)
    assert all(feasible and x[0] >= 1.0 for feasible, x in parents[became:])
    x, value = opt.best
    assert x[0] >= 1.0 and value == pytest.approx(0.1, abs=1e-4)
    np.testing.assert_allclose(x, [1.0, 0.0, 0.0, 0.0], atol=0.03)


def test_one_plus_one_shrinks_its_steps_along_a_violated_constraint():
    """Offspring that cross the constraint shrink the covariance along its normal (the first
    axis), not across it: the search learns the constraint instead of stepping into it."""
    opt = optimizers.make("cmaes-1p1-constrained", x0=np.array([1.0, 0, 0, 0]), sigma0=0.5, seed=0,
                          constraints=("collision",))  # fmt: skip
    rejected = 0
    for _ in range(200):
        candidates = opt.ask()
        evaluation = _constrained_quadratic(candidates[0])
        rejected += not evaluation.feasible
        opt.tell(candidates, [evaluation])
    covariance = opt.factor @ opt.factor.T
    assert rejected > 20
    assert covariance[0, 0] < 0.5 * np.median(np.diag(covariance)[1:])


def test_one_plus_one_adapts_its_step_on_the_smoothed_success_rate():
    """Arnold & Hansen 2012: P_succ <- (1 - c_P) P_succ + c_P 1[success] (c_P = 1/12, from the
    target 2/11), sigma <- sigma exp((P_succ - P) / (d (1 - P))), d = 1 + n/2. Derived by hand for
    n = 4 (d = 3): one success from the target rate multiplies sigma by exp(c_P / d) = 1.0282
    (the raw indicator would give exp(1/d) = 1.3956); then a failure fades the rate by 11/12 and
    multiplies sigma by exp((P_2 - P) / (d (1 - P))), P_2 below the target."""
    opt = optimizers.make("cmaes-1p1-constrained", x0=np.array([3.0, 0, 0, 0]), sigma0=0.5, seed=0)
    opt.tell(opt.ask(), [_constrained_quadratic(np.array([3.0, 0, 0, 0]))])  # the start, feasible
    sigma = opt.sigma
    assert sigma == 0.5  # the start's evaluation adapts nothing
    opt.ask()
    opt.tell([np.array([2.0, 0, 0, 0])], [_constrained_quadratic(np.array([2.0, 0, 0, 0]))])  # better
    p, c, d = 2.0 / 11.0, 1.0 / 12.0, 3.0
    rate = (1 - c) * p + c
    assert opt.success_rate == pytest.approx(rate, rel=1e-12)
    assert opt.sigma == pytest.approx(sigma * np.exp(c / d), rel=1e-12)
    sigma = opt.sigma
    opt.ask()
    opt.tell([np.array([2.5, 0, 0, 0])], [_constrained_quadratic(np.array([2.5, 0, 0, 0]))])  # worse
    rate = (1 - c) * rate
    assert opt.sigma == pytest.approx(sigma * np.exp((rate - p) / (d * (1 - p))), rel=1e-12)


@pytest.mark.parametrize(
    ("name", "option", "message"),
    [
        ("cmaes", {"smooth_effort": 0.1}, "its options are pycma's"),
        ("cmaes-constrained", {"tolfunn": 1e-3}, "no option 'tolfunn'"),
        ("casadi-gradient", {"foo": 1}, "L-BFGS-B options maxcor"),
        ("cmaes+gradient", {"maxiter": 3}, "its options: population, penalty, smooth_effort, span"),
        ("nevergrad:NGOpt", {"foo": 1}, "does not take the options"),
    ],
)
def test_an_option_an_optimizer_has_not_got_is_refused(name, option, message):
    with pytest.raises(ConfigurationError, match=message):
        optimizers.make(name, x0=np.zeros(3), sigma0=0.5, seed=0, **option)


def test_one_plus_one_is_told_one_candidate():
    opt = optimizers.make("cmaes-1p1-constrained", x0=np.zeros(3), sigma0=0.5, seed=0)
    with pytest.raises(ConfigurationError, match="one evaluation"):
        opt.tell([np.zeros(3)], [as_evaluation(0.0)])  # not asked


@pytest.mark.parametrize("name", ["cmaes", "nevergrad:TBPSA", "cmaes-constrained", "cmaes-1p1-constrained"])
def test_resumed_run_ends_where_the_uninterrupted_run_ends(jaco_wall, tmp_path, name):
    short = jaco_wall.with_horizon(1.0)
    kwargs = dict(optimizer=name, generations=6, popsize=6, seed=4, init="random")
    whole = learn(short, **kwargs, execution=Execution(backend="numpy"))

    def stop_at_3(report):
        return report.generation < 3

    first = learn(
        short, callback=stop_at_3, **kwargs, keep=Keep(checkpoint=tmp_path), execution=Execution(backend="numpy")
    )
    assert first.generations == 3 and load_checkpoint(tmp_path).done == 3
    resumed = learn(keep=Keep(resume=tmp_path))
    assert resumed.generations == 6 and resumed.evaluations == whole.evaluations
    np.testing.assert_array_equal(resumed.params, whole.params)
    assert [h["best"] for h in resumed.history] == [h["best"] for h in whole.history]
    with pytest.raises(ConfigurationError, match="no checkpoint"):
        learn(keep=Keep(resume=tmp_path / "missing"))


class _KillingExecutor(Executor):
    """Passes work to a Dask executor and kills one worker process in the middle of a
    generation: after the first chunk of the ``kill_at``-th generation is submitted."""

    def __init__(self, inner, client, chunks_per_generation, kill_at=2):
        self.inner, self.client = inner, client
        self.calls = 0
        self.kill_after = chunks_per_generation * (kill_at - 1) + 1
        self.killed = None

    def submit(self, fn, /, *args, **kwargs):
        future = self.inner.submit(fn, *args, **kwargs)
        self.calls += 1
        if self.calls == self.kill_after:
            pids = self.client.run(os.getpid)
            address, pid = sorted(pids.items())[0]
            os.kill(pid, signal.SIGKILL)
            self.killed = address
        return future


def test_a_killed_dask_worker_does_not_lose_evaluations(jaco_wall):
    pytest.importorskip("distributed")
    from softprio_qp.executors import dask_executor

    short = jaco_wall.with_horizon(1.0)
    kwargs = dict(generations=4, popsize=8, seed=9, init="random")
    serial = learn(short, **kwargs, execution=Execution(backend="numpy"))
    executor, client = dask_executor(workers=2)
    try:
        killing = _KillingExecutor(executor, client, chunks_per_generation=8)  # one candidate per chunk
        result = learn(short, **kwargs, execution=Execution(backend="numpy", executor=killing, workers=2))
    finally:
        client.close()
        client.cluster.close() if client.cluster is not None else None
    assert killing.killed is not None
    assert result.generations == 4 and result.evaluations == 1 + 4 * 8 and len(result.history) == 4
    np.testing.assert_array_equal(result.params, serial.params)
    assert [h["best"] for h in result.history] == [h["best"] for h in serial.history]


class _Planted:
    """What an attacker pickles: unpickling it would create a file."""

    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (Path.touch, (Path(self.target),))


def _checkpointed_run(jaco_wall, folder):
    short = jaco_wall.with_horizon(0.5)
    learn(
        short,
        generations=2,
        popsize=4,
        seed=1,
        init="random",
        execution=Execution(backend="numpy"),
        keep=Keep(checkpoint=folder),
    )
    return short


def test_a_checkpoint_is_data_and_a_planted_pickle_never_runs(jaco_wall, tmp_path):
    import pickle

    planted = tmp_path / "planted"
    (tmp_path / "checkpoint.pkl").write_bytes(pickle.dumps(_Planted(tmp_path / "executed")))
    with pytest.raises(ConfigurationError, match="no checkpoint"):
        learn(keep=Keep(resume=tmp_path))
    assert not (tmp_path / "executed").exists()
    # the npz of a real checkpoint holds only arrays: a pickled object in it is refused
    _checkpointed_run(jaco_wall, planted)
    arrays = dict(np.load(planted / "checkpoint.npz"))
    arrays["generation0"] = np.array([_Planted(tmp_path / "executed")], dtype=object)
    np.savez(planted / "checkpoint.npz", **arrays)
    with pytest.raises(ConfigurationError, match="not a readable softprio_qp checkpoint"):
        learn(keep=Keep(resume=planted))
    assert not (tmp_path / "executed").exists()


def test_a_tampered_or_malformed_checkpoint_is_refused_naming_what(jaco_wall, tmp_path):
    import json

    _checkpointed_run(jaco_wall, tmp_path)
    assert load_checkpoint(tmp_path).done == 2
    arrays = dict(np.load(tmp_path / "checkpoint.npz"))
    arrays["generation1"] = arrays["generation1"] + 1e-12  # candidates the optimiser never asked
    np.savez(tmp_path / "checkpoint.npz", **arrays)
    with pytest.raises(ConfigurationError, match="checkpoint.npz is not the one checkpoint.json was written with"):
        load_checkpoint(tmp_path)  # the pair no longer matches
    import hashlib

    content = json.loads((tmp_path / "checkpoint.json").read_text())
    content["arrays_sha256"] = hashlib.sha256((tmp_path / "checkpoint.npz").read_bytes()).hexdigest()
    (tmp_path / "checkpoint.json").write_text(json.dumps(content))
    with pytest.raises(ConfigurationError, match="generation 2 does not replay"):
        load_checkpoint(tmp_path)  # a matched pair of other candidates: they do not replay
    content = json.loads((tmp_path / "checkpoint.json").read_text())
    content["config"]["seed"] = "four"
    (tmp_path / "checkpoint.json").write_text(json.dumps(content))
    with pytest.raises(ConfigurationError, match="'seed' has the wrong type"):
        load_checkpoint(tmp_path)
    del content["config"]
    (tmp_path / "checkpoint.json").write_text(json.dumps(content))
    with pytest.raises(ConfigurationError, match="no 'config'"):
        load_checkpoint(tmp_path)


def test_a_resumed_run_writes_its_result_where_the_run_did(jaco_wall, tmp_path):
    import json

    short = jaco_wall.with_horizon(0.5)
    kwargs = dict(generations=4, popsize=4, seed=2, init="random")
    learn(
        short,
        callback=lambda r: r.generation < 2,
        **kwargs,
        keep=Keep(checkpoint=tmp_path / "ck", out=tmp_path / "run"),
        execution=Execution(backend="numpy"),
    )
    assert json.loads((tmp_path / "run" / "result.json").read_text())["generations"] == 2
    learn(keep=Keep(resume=tmp_path / "ck"))
    assert json.loads((tmp_path / "run" / "result.json").read_text())["generations"] == 4
    assert not (tmp_path / "ck" / "result.json").exists()


def test_an_unreachable_dask_scheduler_fails_fast(monkeypatch):
    import time

    from softprio_qp import executors

    monkeypatch.setattr(executors, "SCHEDULER_TIMEOUT_S", 1.0)
    start = time.monotonic()
    with pytest.raises(ConfigurationError, match="no Dask scheduler answered at tcp://127.0.0.1:9"):
        executors.dask_executor("tcp://127.0.0.1:9")
    assert time.monotonic() - start < 10.0


def test_cmaes_then_gradient_searches_first_and_finishes_on_the_gradient(jaco_wall):
    short = jaco_wall.with_horizon(2.0)
    result = learn(short, optimizer="cmaes+gradient", generations=8, popsize=6, seed=1, init="random",
                   sigma0=0.5, optimizer_options={"population": 2})  # fmt: skip
    steps = np.diff([h["evaluations"] for h in result.history])  # the first also counts the start
    # two CMA-ES generations of 6 rollouts, then gradient iterations (2 rollouts per point)
    assert steps[0] == 6 and len(steps) > 1 and all(s % 2 == 0 and s > 0 for s in steps[1:])
    phase_one = result.history[1]["best_so_far"]
    # (the gradient's library is compiled apart, at -O1: the same rollout to the last bits or so)
    assert result.fitness >= phase_one - 1e-12
    assert result.history[-1]["best_so_far"] == pytest.approx(result.fitness, rel=1e-12)
    with pytest.raises(ConfigurationError, match="population"):
        optimizers.make("cmaes+gradient", x0=np.zeros(3), sigma0=0.5, seed=0, population=0)
