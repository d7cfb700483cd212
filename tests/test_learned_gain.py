"""The disturbance observer's gain learned with the profile (``learn_observer_gain``): one more
entry of the candidate, mapped into the gains the observer takes, run by every engine as the
observer at that gain — checked against the observer at a fixed gain, the independent route."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from softprio_qp import ConfigurationError, Problem, RolloutEngine, scenarios
from softprio_qp.compensation import check_gain, gain_logit, learned_gain
from softprio_qp.compiled.control import ControlGraph
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.contexts import ContextLearning, learning_base, space_of
from softprio_qp.learn import Execution, learn
from softprio_qp.plant import Plant
from softprio_qp.symbolic import theta_of

LEARN = {"observer_gain": 10.0, "learn_observer_gain": True}


def _scenario(horizon: float, **plant: float) -> scenarios.Scenario:
    scenario = scenarios.make("jaco-wall").with_horizon(horizon)
    return dataclasses.replace(scenario, plant=Plant.of(scenario.robot, **plant))


def _at_gain(problem: Problem, gain: float) -> np.ndarray:
    """The manual candidate of ``problem`` with the learned entry at ``gain``."""
    candidate = problem.manual()
    assert candidate is not None
    candidate[-1] = gain_logit(gain, problem.scenario.dt)
    return candidate


@pytest.mark.parametrize("dt", [0.01, 0.002])
def test_every_parameter_gives_a_gain_the_observer_takes(dt):
    """``K = (1/dt)^S(z)`` from 1 to ``1/dt`` [1/s]: the geometric mean at ``z = 0``, the ends far
    out, increasing, the symbolic form the numeric, and :func:`gain_logit` its inverse."""
    z = ca.SX.sym("z")
    symbolic = ca.Function("k", [z], [learned_gain(z, dt)])
    values = np.linspace(-40.0, 40.0, 81)
    gains = np.array([learned_gain(v, dt) for v in values])
    assert np.all(np.diff(gains) >= 0.0) and np.all(np.diff(gains[30:51]) > 0.0)  # flat only at the ends
    assert gains[0] == pytest.approx(1.0, rel=1e-12) and gains[-1] == pytest.approx(1.0 / dt, rel=1e-12)
    assert learned_gain(0.0, dt) == pytest.approx(np.sqrt(1.0 / dt), rel=1e-12)
    for v, k in zip(values, gains):
        check_gain(k, dt)  # K dt <= 1 everywhere
        assert float(symbolic(v)) == pytest.approx(k, rel=1e-12)
    for k in (1.5, 10.0, 0.9 / dt):
        assert learned_gain(gain_logit(k, dt), dt) == pytest.approx(k, rel=1e-12)


@pytest.mark.parametrize("gain", [0.5, 1.0, 100.0, 150.0])
def test_a_learned_gain_starts_inside_its_range(gain):
    with pytest.raises(ConfigurationError, match=r"observer_gain"):
        Problem.of(scenarios.make("jaco-wall"), "uf", controller_options={**LEARN, "observer_gain": gain})


def test_learning_a_gain_needs_a_start_and_a_flag():
    with pytest.raises(ConfigurationError, match="observer_gain=10"):
        Problem.of(scenarios.make("jaco-wall"), "uf", controller_options={"learn_observer_gain": True})
    with pytest.raises(ConfigurationError, match="learn_observer_gain must be true or false"):
        Problem.of(scenarios.make("jaco-wall"), "uf", controller_options={**LEARN, "learn_observer_gain": "yes"})


def test_the_gain_is_one_more_entry_and_runs_as_the_fixed_gain():
    """The candidate is the profile and the gain's parameter; an episode at the parameter of
    ``K = 30`` is the episode of the observer fixed at 30 (on a lighter plant, where it acts)."""
    scenario = _scenario(2.0, mass_scale=0.8)
    learned = Problem.of(scenario, "uf-qp", stop_on_violation=False, controller_options=LEARN)
    fixed = Problem.of(scenario, "uf-qp", stop_on_violation=False, controller_options={"observer_gain": 30.0})
    assert learned.n_params == fixed.n_params + 1 and learned.learned == ("the observer gain's parameter",)
    manual = learned.manual()
    assert manual is not None and np.array_equal(manual[:-1], fixed.manual()) and manual[-1] == pytest.approx(0.0)
    candidate = _at_gain(learned, 30.0)
    assert learned.learned_values(candidate)["observer_gain"] == pytest.approx(30.0, rel=1e-12)
    a, b = RolloutEngine(learned).run(candidate), RolloutEngine(fixed).run("manual")
    assert np.abs(a.u - b.u).max() < 1e-9 and a.fitness == pytest.approx(b.fitness, abs=1e-12)
    other = RolloutEngine(learned).run(_at_gain(learned, 3.0))  # the gain matters here
    assert np.abs(other.u - a.u).max() > 1e-3
    assert learned.controller.options()["observer_gain"] == 10.0  # the start, what rebuilds the problem


def test_the_compiled_step_reads_the_gain_from_the_candidate():
    """The compiled rollout and the lone control step (what the C export builds) at the
    parameter of ``K = 45``: the torques of the numeric observer fixed at 45."""
    scenario = _scenario(2.0, mass_scale=0.8, delay=1)
    learned = Problem.of(scenario, "uf", stop_on_violation=False, controller_options=LEARN)
    fixed = Problem.of(scenario, "uf", stop_on_violation=False, controller_options={"observer_gain": 45.0})
    candidate = _at_gain(learned, 45.0)
    numeric = RolloutEngine(fixed).run("manual")
    compiled = CasadiRollout(learned).trajectory(candidate)
    assert np.abs(compiled["u"][: numeric.steps] - numeric.u).max() < 1e-9
    graph = ControlGraph(learned)
    function, _ = graph.control_function()
    carried = np.zeros(function.size1_in(4))
    for k in range(20):
        state = np.concatenate([theta_of(scenario.robot, numeric.q[k]), numeric.qd[k]])
        u, _, carried = (
            np.asarray(v).ravel() for v in function(state, graph.data[:, k], candidate, graph.param_values, carried)
        )
        np.testing.assert_allclose(u, numeric.u[k], rtol=0.0, atol=1e-9)


def test_a_robust_run_learns_the_gain_with_the_profile():
    """A small run over two plants (numpy backend): the best candidate holds a gain the observer
    takes, moved from its start, and its fitness on each training plant is the fixed-gain
    observer's at that gain."""
    scenario = scenarios.make("jaco-wall").with_horizon(1.5)
    problem = Problem.of(scenario, "uf", controller_options=LEARN)
    result = learn(
        problem, generations=3, popsize=6, sigma0=1.0, seed=4, contexts=ContextLearning(2, space="dynamics"),
        execution=Execution(backend="numpy"),
    )  # fmt: skip
    assert result.params.shape == (problem.n_params,) and result.controller_options["learn_observer_gain"] is True
    gain = problem.learned_values(result.params)["observer_gain"]
    assert 1.0 < gain < 100.0 and abs(gain - 10.0) > 1e-6
    space = space_of(scenario, "dynamics")
    for context, fitness in zip(result.contexts["training"], result.contexts["fitness"]):
        variant = space.variant(learning_base(scenario, "dynamics"), np.asarray(context))
        fixed = Problem.of(variant, "uf", controller_options={"observer_gain": gain})
        assert RolloutEngine(fixed).run(result.params[:-1]).fitness == pytest.approx(fitness, abs=1e-9)
