"""Contexts: the space and its held-out set, variants on one compiled library, the aggregates,
the contextual map, and learning runs over contexts (API and command line)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from softprio_qp import learn, scenarios
from softprio_qp.cli import main
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.contexts import ContextLearning, ContextPolicy, aggregate, combine, retarget_tasks
from softprio_qp.controllers import for_scenario
from softprio_qp.errors import ConfigurationError, ShapeError
from softprio_qp.evaluation import CandidateEvaluator, ContextEvaluator, evaluate_contexts
from softprio_qp.problem import Problem
from softprio_qp.records import Evaluation
from softprio_qp.rollout import RolloutEngine
from softprio_qp.run_config import Keep
from softprio_qp.scenarios import jaco_wall as jw


@pytest.fixture(scope="module")
def short():
    return scenarios.make("jaco-wall").with_horizon(2.0)


def test_the_held_out_set_is_fixed_inside_the_box_and_never_a_training_draw(jaco_wall):
    space = jaco_wall.contexts
    held = space.held_out()
    assert held.shape == (20, 4)
    np.testing.assert_array_equal(held, scenarios.make("jaco-wall").contexts.held_out())  # fixed
    assert np.all(held >= space.low) and np.all(held <= space.high)
    # the box the issue asks for: goals in 20 x 20 x 10 cm around p*, the wall +-5 cm
    np.testing.assert_allclose(space.high - space.low, [0.2, 0.2, 0.1, 0.1])
    for seed in range(10):
        train = space.sample(8, seed)
        assert np.all(train >= space.low) and np.all(train <= space.high)
        assert not any(np.allclose(t, h) for t in train for h in held)
    np.testing.assert_array_equal(space.sample(8, 3), space.sample(8, 3))
    assert not np.array_equal(space.sample(8, 3), space.sample(8, 4))


def test_a_variant_moves_the_goal_the_wall_and_the_link_4_target_and_leaves_the_nominal_alone(jaco_wall):
    c = np.array([0.05, -0.03, 0.02, 0.04])
    v = jaco_wall.contexts.variant(jaco_wall, c)
    np.testing.assert_allclose(v.tasks[0].target, jw.GOAL + c[:3])
    np.testing.assert_allclose(v.fitness.goal, jw.GOAL + c[:3])
    np.testing.assert_allclose(v.tasks[1].target, jw.LINK4_TARGET + [0, 0.04, 0])
    wall = [o for o in v.obstacles if o.name == "wall"][0]
    np.testing.assert_allclose(wall.center, jw.WALL.center + [0, 0.04, 0])
    np.testing.assert_allclose(jaco_wall.tasks[0].target, jw.GOAL)
    np.testing.assert_allclose(jaco_wall.fitness.goal, jw.GOAL)
    with pytest.raises(ShapeError, match=r"wall dy \[m\] = 0.09 is outside \[-0.05, 0.05\]"):
        jaco_wall.contexts.variant(jaco_wall, [0, 0, 0, 0.09])
    with pytest.raises(ShapeError, match="needs 4 entries"):
        jaco_wall.contexts.variant(jaco_wall, [0, 0])
    # tasks by name, not by position: the posture is left as it is, an unknown name is refused
    moved = retarget_tasks(jaco_wall, {"link 4": jw.LINK4_TARGET + 0.01})
    assert [t.name for t in moved] == [t.name for t in jaco_wall.tasks] and moved[2] is jaco_wall.tasks[2]
    np.testing.assert_allclose(moved[1].target, jw.LINK4_TARGET + 0.01)
    with pytest.raises(ConfigurationError, match="has no task named 'elbow'; its tasks: 'end-effector', 'link 4'"):
        retarget_tasks(jaco_wall, {"elbow": np.zeros(3)})


def test_variants_run_on_the_nominal_library_as_on_their_own_and_on_numpy(short):
    controller = for_scenario(short, "uf")
    nominal = CasadiRollout(Problem.of(short, controller, stop_on_violation=False), threads=2)
    contexts = short.contexts.held_out()[:3]
    variants = [short.contexts.variant(short, c) for c in contexts]
    rng = np.random.default_rng(5)
    params = [short.manual_for("uf") + rng.normal(0, 0.3, 15) for _ in variants]
    shared = nominal.evaluate(params, [nominal.inputs_for(v) for v in variants])
    for v, p, e in zip(variants, params, shared):
        own = CasadiRollout(Problem.of(v, controller, stop_on_violation=False), threads=1).evaluate([p])[0]
        numpy = RolloutEngine(Problem.of(v, controller, stop_on_violation=False)).run(p)
        assert e.raw_fitness == pytest.approx(own.raw_fitness, abs=1e-12)
        assert e.raw_fitness == pytest.approx(numpy.raw_fitness, abs=1e-9)
        assert e.feasible == numpy.feasible
    # different goals give different fitness: the inputs really changed
    assert len({round(e.raw_fitness, 9) for e in shared}) == 3


def test_a_variant_of_another_structure_is_refused(short, kuka_table):
    controller = for_scenario(short, "uf")
    nominal = CasadiRollout(Problem.of(short, controller, stop_on_violation=False), threads=1)
    with pytest.raises(ConfigurationError, match="cannot run on 'jaco-wall'.s library: its robot differ"):
        nominal.inputs_for(kuka_table)
    with pytest.raises(ConfigurationError, match="its steps differ"):
        nominal.inputs_for(scenarios.make("jaco-wall").with_horizon(1.0))


def test_aggregates_and_the_combined_evaluation():
    values = [-0.1, -0.3, -1.0, -0.2]
    assert aggregate(values, "mean") == pytest.approx(-0.4)
    assert aggregate(values, "worst") == -1.0
    assert aggregate(values, "cvar", 0.5) == pytest.approx((-1.0 - 0.3) / 2)
    assert aggregate(values, "cvar", 0.1) == -1.0  # at least one context
    ok = Evaluation(-0.1, -0.1, True, None, {"collision": 0.02}, 10, {"collision": 0.0})
    bad = Evaluation(-1.0, -0.15, False, "collision", {"collision": -0.01}, 4, {"collision": 1e-4})
    e = combine([ok, bad, ok], "mean")
    assert e.fitness == pytest.approx(-0.4) and e.raw_fitness == pytest.approx(-0.35 / 3)
    assert not e.feasible and e.reason == "context 1: collision"
    assert e.margins["collision"] == -0.01 and e.steps == 24 and e.violations["collision"] == 1e-4


def test_the_contextual_map_is_theta0_plus_w_times_the_normalised_context(jaco_wall):
    space = jaco_wall.contexts
    policy = ContextPolicy(space, 15, "contextual")
    assert policy.n_outer == 15 * 5
    np.testing.assert_allclose(space.features(space.low), -1.0)
    np.testing.assert_allclose(space.features(space.high), 1.0)
    theta0 = np.arange(15.0)
    w = np.random.default_rng(0).normal(size=(15, 4))
    x = np.concatenate([theta0, w.ravel()])
    c = np.array([0.1, -0.05, 0.0, 0.025])  # features [1, -0.5, 0, 0.5]
    np.testing.assert_allclose(policy.theta(x, c), theta0 + w @ np.array([1.0, -0.5, 0.0, 0.5]))
    np.testing.assert_allclose(policy.theta(policy.start(theta0), c), theta0)  # W starts at zero
    with pytest.raises(ShapeError, match="need 75 entries"):
        policy.theta(theta0, c)


def test_a_robust_run_scores_the_aggregate_of_its_training_contexts_and_reports_the_held_out(short, tmp_path):
    spec = ContextLearning(3, "robust", "cvar", 0.5)
    result = learn(short, "uf", generations=2, seed=4, contexts=spec, keep=Keep(out=tmp_path))
    again = learn(short, "uf", generations=2, seed=4, contexts=spec)
    np.testing.assert_array_equal(result.params, again.params)  # a seed fixes the run
    ctx = result.contexts
    train = np.asarray(ctx["training"])
    np.testing.assert_array_equal(train, short.contexts.sample(3, 4))
    # independently: score the result on its training contexts (numpy backend) and aggregate
    per = evaluate_contexts(Problem.of(short, "uf"), result.params, train, backend="numpy")
    np.testing.assert_allclose(ctx["fitness"], [e.fitness for e in per], atol=1e-9)
    assert result.fitness == pytest.approx(aggregate([e.fitness for e in per], "cvar", 0.5), abs=1e-9)
    held = evaluate_contexts(Problem.of(short, "uf"), result.params, backend="numpy")
    np.testing.assert_allclose(ctx["held_out"]["fitness"], [e.fitness for e in held], atol=1e-9)
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["contexts"]["mode"] == "robust" and len(saved["contexts"]["held_out"]["fitness"]) == 20


def test_a_contextual_run_learns_theta0_and_w_and_numpy_and_compiled_agree(short):
    spec = ContextLearning(2, "contextual")
    result = learn(short, "uf", generations=1, seed=0, contexts=spec)
    assert result.params.shape == (75,) and result.contexts["n_profile_params"] == 15
    controller = for_scenario(short, "uf")
    contexts = short.contexts.held_out()[:2]
    policy = ContextPolicy(short.contexts, 15, "contextual")
    compiled = CandidateEvaluator(Problem.of(short, controller), backend="casadi")
    numpy = CandidateEvaluator(Problem.of(short, controller), backend="numpy")
    a = ContextEvaluator(compiled, contexts, policy).map([result.params])[0]
    b = ContextEvaluator(numpy, contexts, policy).map([result.params])[0]
    assert a.fitness == pytest.approx(b.fitness, abs=1e-9) and a.feasible == b.feasible


def test_bad_context_options_are_refused(short, kuka_table):
    with pytest.raises(ConfigurationError, match="declares no contexts"):
        learn(kuka_table, generations=1, contexts=2)
    with pytest.raises(ConfigurationError, match="K must be a whole number from 1"):
        ContextLearning(0)
    with pytest.raises(Exception, match="context aggregate"):
        ContextLearning(2, aggregate="median")
    with pytest.raises(ConfigurationError, match="gradient"):
        learn(short, optimizer="casadi-gradient", generations=1, contexts=2)


def test_the_command_line_learns_over_contexts_and_scores_the_held_out_set(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "ctx"
    code = main(["learn", "jaco-wall", "--contexts", "2", "--aggregate", "worst", "--generations", "1",
                 "--out", str(out), "--quiet"])  # fmt: skip
    text = capsys.readouterr().out
    assert code == 0 and "the worst over 2 training contexts" in text and "held-out (20 contexts" in text
    assert main(["evaluate", "jaco-wall", "--params", str(out / "result.json"), "--held-out"]) == 0
    text = capsys.readouterr().out
    assert "held-out: feasible on" in text and "goal dx [m]" in text
    contextual = tmp_path / "ctxc"
    assert main(["learn", "jaco-wall", "--contexts", "2", "--context-mode", "contextual", "--generations", "1",
                 "--out", str(contextual), "--quiet"]) == 0  # fmt: skip
    capsys.readouterr()
    # a contextual result (75 numbers) evaluates as its profile at the nominal context
    assert main(["evaluate", "jaco-wall", "--params", str(contextual / "result.json")]) == 0
    assert "fitness" in capsys.readouterr().out
    assert main(["learn", "jaco-wall", "--context-mode", "contextual", "--generations", "1"]) == 2
    assert "--context-mode needs --contexts K" in capsys.readouterr().err
    assert main(["learn", "kuka-table", "--contexts", "2", "--generations", "1", "--out", str(tmp_path / "k")]) == 2
    assert "declares no contexts" in capsys.readouterr().err


def test_a_context_runs_result_replays_its_own_problem(jaco_wall):
    from softprio_qp.contexts import replayed_problem

    space = jaco_wall.contexts
    x = np.random.default_rng(2).normal(size=75)
    record = {"mode": "contextual", "n_profile_params": 15}
    same, theta = replayed_problem(jaco_wall, x, record, "r.json")
    assert same is jaco_wall
    np.testing.assert_allclose(theta, x[:15] + x[15:].reshape(15, 4) @ space.features(space.nominal))
    c = [0.05, 0.0, -0.02, 0.01]
    variant, p = replayed_problem(jaco_wall, x[:15], {"mode": "per-context", "context": c}, "r.json")
    np.testing.assert_allclose(variant.fitness.goal, jw.GOAL + c[:3])
    assert replayed_problem(jaco_wall, x[:15], None, "r.json")[1] is not None
    with pytest.raises(ConfigurationError, match="r.json: 'contexts' must hold a 'mode'"):
        replayed_problem(jaco_wall, x, {"mode": "other"}, "r.json")
    with pytest.raises(ConfigurationError, match="'contexts.context' must be a list of numbers"):
        replayed_problem(jaco_wall, x, {"mode": "per-context", "context": "x"}, "r.json")


def test_a_checkpointed_run_over_contexts_resumes_with_its_contexts(short, tmp_path):
    from softprio_qp.learn import load_checkpoint

    spec = ContextLearning(2, "robust", "worst")
    whole = learn(short, "uf", generations=3, seed=1, contexts=spec)
    learn(
        short,
        "uf",
        generations=3,
        seed=1,
        contexts=spec,
        callback=lambda r: r.generation < 2,
        keep=Keep(checkpoint=tmp_path),
    )
    assert load_checkpoint(tmp_path, short).config.contexts == spec
    resumed = learn(short, keep=Keep(resume=tmp_path))
    np.testing.assert_array_equal(resumed.params, whole.params)
    assert resumed.contexts["aggregate"] == "worst"


def test_a_start_posture_variant_runs_on_the_nominal_library_too(short):
    # contexts may move the start: x0 is an input of the compiled library like goals and obstacles
    from softprio_qp.contexts import variant

    controller = for_scenario(short, "uf")
    nominal = CasadiRollout(Problem.of(short, controller, stop_on_violation=False), threads=1)
    moved = variant(short, q0=short.robot.configuration(short.robot.joint_angles(short.q0) + 0.05))
    params = short.manual_for("uf")
    shared = nominal.evaluate([params], [nominal.inputs_for(moved)])[0]
    numpy = RolloutEngine(Problem.of(moved, controller, stop_on_violation=False)).run(params)
    assert shared.raw_fitness == pytest.approx(numpy.raw_fitness, abs=1e-9)
    assert shared.raw_fitness != pytest.approx(nominal.evaluate([params])[0].raw_fitness, abs=1e-6)
