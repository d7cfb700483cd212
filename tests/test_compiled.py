"""The casadi backend: symbolic dynamics against Pinocchio, compiled rollouts against numpy."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import ConfigurationError, controllers, learn, robots, scenarios
from softprio_qp.compiled.gradient import value_and_gradient
from softprio_qp.compiled.rollout import CasadiRollout, compiler
from softprio_qp.evaluation import CandidateEvaluator, resolve_backend
from softprio_qp.problem import Problem
from softprio_qp.rollout import RolloutEngine
from softprio_qp.run_config import Execution
from softprio_qp.symbolic import SymbolicRobot, cholesky_solve

pytestmark = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")


@pytest.mark.parametrize("name", ["jaco", "kuka_lwr", "panda", "ur5", "iiwa", "icub"])
def test_symbolic_dynamics_match_pinocchio(name):
    robot = robots.load(name)
    sym = SymbolicRobot(robot)
    nv = robot.nv
    theta, qd = ca.SX.sym("theta", nv), ca.SX.sym("qd", nv)
    frame = robot.model.nframes - 1
    placements = sym.joint_placements(theta)
    position = sym.frame_position(theta, frame, placements)
    jac = sym.frame_jacobian(theta, frame, placements)
    rotation = sym.frame_rotation(theta, frame, placements)
    fn = ca.Function(
        "f",
        [theta, qd],
        [sym.inertia(theta), sym.bias(theta, qd), position, jac, ca.jtimes(jac @ qd, theta, qd), rotation],
    )
    rng = np.random.default_rng(7)
    model, data = robot.model, robot.model.createData()
    for _ in range(5):
        t, v = rng.uniform(-3, 3, nv), rng.uniform(-2, 2, nv)
        m, f, p, j, a, r = (np.asarray(x) for x in fn(t, v))
        pin.computeAllTerms(model, data, robot.configuration(t), v)
        pin.updateFramePlacements(model, data)
        np.testing.assert_allclose(m, np.triu(data.M) + np.triu(data.M, 1).T, atol=1e-10)
        np.testing.assert_allclose(f.ravel(), data.nle, atol=1e-10)
        np.testing.assert_allclose(p.ravel(), data.oMf[frame].translation, atol=1e-10)
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        np.testing.assert_allclose(r, data.oMf[frame].rotation, atol=1e-10)
        np.testing.assert_allclose(j, pin.getFrameJacobian(model, data, frame, lwa), atol=1e-10)
        acc = pin.getFrameClassicalAcceleration(model, data, frame, lwa).vector
        np.testing.assert_allclose(a.ravel(), acc, atol=1e-10)


def test_unrolled_cholesky_solves_spd_systems():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 5))
    spd = a @ a.T + 5 * np.eye(5)
    rhs = rng.normal(size=(5, 3))
    x = ca.SX.sym("x", 5, 5)
    solve = ca.Function("s", [x], [cholesky_solve(x, ca.SX(rhs))])
    np.testing.assert_allclose(np.asarray(solve(spd)), np.linalg.solve(spd, rhs), atol=1e-12)


@pytest.fixture(scope="module", params=["jaco-wall", "kuka-table"])
def pair(request):
    scenario = scenarios.make(request.param)
    controller = controllers.for_scenario(scenario, "uf")
    return (
        scenario,
        CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False)),
        RolloutEngine(Problem.of(scenario, controller)),
    )


def test_backends_agree_on_trajectories_and_fitness(pair):
    scenario, compiled, engine = pair
    manual = scenario.manual_for("uf")
    reference = engine.run(manual, detail=True)
    traj = compiled.trajectory(manual)
    angles = np.unwrap(scenario.robot.joint_angles_trajectory(reference.q), axis=0)
    np.testing.assert_allclose(traj["angles"], angles, atol=1e-6)
    np.testing.assert_allclose(traj["qd"], reference.qd, atol=1e-6)
    np.testing.assert_allclose(traj["u"], reference.u, atol=1e-6)
    np.testing.assert_allclose(traj["end_effector"], reference.end_effector, atol=1e-6)
    [evaluation] = compiled.evaluate([manual])
    assert reference.feasible and evaluation.feasible
    assert abs(evaluation.fitness - reference.fitness) < 1e-9
    for name, value in reference.margins.items():
        assert evaluation.margins[name] == pytest.approx(value, abs=1e-9)


def test_backends_agree_on_a_population_feasible_or_not(pair):
    scenario, compiled, engine = pair
    rng = np.random.default_rng(3)
    manual = scenario.manual_for("uf")
    candidates = [manual + rng.normal(0.0, 1.5, manual.size) for _ in range(10)]
    evaluations = compiled.evaluate(candidates)
    reasons = set()
    for candidate, evaluation in zip(candidates, evaluations):
        reference = engine.run(candidate)
        assert evaluation.feasible == reference.feasible
        assert evaluation.reason == reference.reason
        assert abs(evaluation.fitness - reference.fitness) < 1e-9
        reasons.add(reference.reason)
    assert len(reasons) >= 1


def test_backends_agree_on_violations_over_whole_episodes(pair):
    # what cmaes-constrained and casadi-gradient see: sum over time and over joints or cover
    # spheres of the squared violations, episodes run to the horizon on both backends
    scenario, compiled, _ = pair
    controller = controllers.for_scenario(scenario, "uf")
    engine = RolloutEngine(Problem.of(scenario, controller, stop_on_violation=False))
    rng = np.random.default_rng(5)
    manual = scenario.manual_for("uf")
    violated = 0
    for candidate in [manual + rng.normal(0.0, 2.0, manual.size) for _ in range(6)]:
        reference = engine.run(candidate)
        [evaluation] = compiled.evaluate([candidate])
        if reference.reason == "diverged":
            continue
        for name, value in reference.violations.items():
            assert evaluation.violations[name] == pytest.approx(value, rel=1e-7, abs=1e-12), name
        violated += any(v > 0 for v in reference.violations.values())
    assert violated >= 1  # the check saw real violations, not only zeros


def test_compiled_library_is_cached_on_disk(tmp_path):
    scenario = scenarios.make("kuka-table").with_horizon(0.5)
    controller = controllers.for_scenario(scenario, "uf")
    first = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), cache=tmp_path)
    assert not first.cached and first.compile_seconds > 0 and first.library.is_file()
    second = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), cache=tmp_path)
    assert second.cached and second.compile_seconds == 0 and second.library == first.library
    # gains and targets are parameters: another posture gain needs no new compilation
    other = scenarios.make("kuka-table").with_horizon(0.5)
    other.tasks[1].kp = other.tasks[1].kp * 2
    third = CasadiRollout(Problem.of(other, controller, stop_on_violation=False), cache=tmp_path)
    assert third.cached and third.library == first.library
    assert not np.array_equal(third.param_values, first.param_values)


class _NoSymbolicForm(controllers.Controller):
    """A user's controller with a numeric form only: gravity compensation."""

    def torques(self, kin, terms, alpha):
        return kin.bias


def test_backend_choice_and_clear_errors():
    scenario = scenarios.make("kuka-table")
    for name in ("uf", "uf-qp", "ghc"):
        controller = controllers.for_scenario(scenario, name)
        assert resolve_backend("auto", Problem.of(scenario, controller)) == ("casadi", None)
    numeric_only = _NoSymbolicForm()
    backend, notice = resolve_backend("auto", Problem.of(scenario, numeric_only))
    assert backend == "numpy" and "has no symbolic torques" in notice
    with pytest.raises(ConfigurationError, match="has no symbolic torques"):
        CandidateEvaluator(Problem.of(scenario, numeric_only), backend="casadi")
    with pytest.raises(ConfigurationError, match="unknown backend"):
        resolve_backend("cuda", Problem.of(scenario, numeric_only))
    adaptive = controllers.make("uf", adaptive=True)
    assert resolve_backend("auto", Problem.of(scenario, adaptive))[0] == "casadi"


def test_learning_is_the_same_on_both_backends(jaco_wall):
    short = jaco_wall.with_horizon(2.0)
    kwargs = dict(generations=4, popsize=6, seed=2, init="random", sigma0=1.0)
    a = learn(short, **kwargs, execution=Execution(backend="numpy"))
    b = learn(short, **kwargs, execution=Execution(backend="casadi"))
    assert (a.backend, b.backend) == ("numpy", "casadi")
    np.testing.assert_array_equal(a.params, b.params)
    assert abs(a.fitness - b.fitness) < 1e-9


def test_gradient_matches_finite_differences(jaco_wall):
    short = jaco_wall.with_horizon(1.5)
    controller = controllers.for_scenario(short, "uf")
    compiled = CasadiRollout(Problem.of(short, controller, stop_on_violation=False))
    x = short.manual_for("uf") + 0.3
    weights = [10.0] * 4
    loss, grad, evaluation = value_and_gradient(compiled, x, weights)
    assert np.isfinite(loss) and evaluation.fitness == compiled.evaluate([x])[0].fitness
    for i in (0, 5, 12):
        step = np.zeros_like(x)
        step[i] = 1e-5
        plus = value_and_gradient(compiled, x + step, weights)[0]
        minus = value_and_gradient(compiled, x - step, weights)[0]
        assert grad[i] == pytest.approx((plus - minus) / 2e-5, rel=1e-4, abs=1e-9)


@pytest.fixture(
    scope="module",
    params=[
        ("jaco-wall", "uf-qp"),
        ("kuka-table", "uf-qp"),
        ("jaco-wall", "ghc"),
        ("kuka-table", "ghc"),
        ("jaco-wall", "hqp"),  # two orders: a switch between two cascades of three QPs
        ("kuka-table", "hqp"),
    ],
    ids=lambda pair: "-".join(pair),
)
def qp_pair(request):
    name, controller_name = request.param
    scenario = scenarios.make(name)
    controller = controllers.for_scenario(scenario, controller_name)
    engine = RolloutEngine(Problem.of(scenario, controller))
    manual = scenario.manual_for(controller_name, engine.n_params)
    if manual is None:
        manual = scenario.manual_for("uf", engine.n_params)
    if manual is None:  # ghc on jaco-wall: pair priorities favouring the end-effector
        manual = np.zeros(engine.n_params)
    return scenario, CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False)), engine, manual


def test_compiled_qp_controllers_follow_the_numpy_trajectory(qp_pair):
    scenario, compiled, engine, manual = qp_pair
    reference = engine.run(manual, detail=True)
    traj = compiled.trajectory(manual)
    steps = reference.steps
    angles = np.unwrap(scenario.robot.joint_angles_trajectory(reference.q), axis=0)
    np.testing.assert_allclose(traj["angles"][: steps + 1], angles, atol=1e-6)
    np.testing.assert_allclose(traj["qd"][: steps + 1], reference.qd, atol=1e-6)
    np.testing.assert_allclose(traj["u"][:steps], reference.u, atol=1e-6)
    [evaluation] = compiled.evaluate([manual])
    assert evaluation.reason == reference.reason
    assert abs(evaluation.fitness - reference.fitness) < 1e-9


def test_compiled_qp_controllers_agree_on_a_population(qp_pair):
    _, compiled, engine, manual = qp_pair
    rng = np.random.default_rng(11)
    candidates = [manual + rng.normal(0.0, 1.5, manual.size) for _ in range(6)]
    for candidate, evaluation in zip(candidates, compiled.evaluate(candidates)):
        reference = engine.run(candidate)
        assert (evaluation.feasible, evaluation.reason) == (reference.feasible, reference.reason)
        assert abs(evaluation.fitness - reference.fitness) < 1e-9


def test_early_stop_keeps_every_evaluation_and_drops_failed_candidates(jaco_wall):
    controller = controllers.for_scenario(jaco_wall, "uf")
    full = CasadiRollout(Problem.of(jaco_wall, controller, stop_on_violation=False))
    early = CasadiRollout(Problem.of(jaco_wall, controller), early_stop=True)
    rng = np.random.default_rng(0)
    candidates = [rng.normal(0.0, 2.0, full.n_params) for _ in range(8)]
    _, ran = early.accumulators(candidates)
    for a, b in zip(full.evaluate(candidates), early.evaluate(candidates)):
        assert (a.feasible, a.reason, a.fitness) == (b.feasible, b.reason, b.fitness)
    assert ran.min() < jaco_wall.n_steps  # some candidate stopped early


def test_a_failed_qp_falls_back_and_is_reported_without_breaking_the_population():
    # every joint starts at 3 rad/s, over its speed limit: braking to the limit in one period
    # needs more torque than the joints have, so the QP is infeasible on the first step
    scenario = scenarios.make("kuka-table").with_horizon(0.2)
    controller = controllers.for_scenario(scenario, "uf-qp")
    scenario.qd0 = np.full(scenario.robot.nv, 3.0)
    engine = RolloutEngine(Problem.of(scenario, controller))
    compiled = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False))
    manual = scenario.manual_for("uf-qp")
    reference = engine.run(manual)
    assert reference.reason == "qp-failed" and reference.failure_step == 0
    evaluations = compiled.evaluate([manual, manual + 1.0, manual - 1.0])
    assert [e.reason for e in evaluations] == ["qp-failed"] * 3
    assert all(e.fitness == -1.0 for e in evaluations)


def test_uf_qp_learning_is_the_same_on_both_backends(kuka_table):
    short = kuka_table.with_horizon(1.0)
    kwargs = dict(controller="uf-qp", generations=5, popsize=6, seed=4, init="random", sigma0=1.0)
    a = learn(short, **kwargs, execution=Execution(backend="numpy"))
    b = learn(short, **kwargs, execution=Execution(backend="casadi"))
    assert (a.backend, b.backend) == ("numpy", "casadi")
    np.testing.assert_array_equal(a.params, b.params)
    assert abs(a.fitness - b.fitness) < 1e-9


def _agree(scenario, controller, params, atol=1e-6):
    reference = RolloutEngine(Problem.of(scenario, controller, stop_on_violation=False)).run(params, detail=True)
    traj = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False)).trajectory(params)
    steps = reference.steps
    angles = np.unwrap(scenario.robot.joint_angles_trajectory(reference.q), axis=0)
    np.testing.assert_allclose(traj["angles"][: steps + 1], angles, atol=atol)
    np.testing.assert_allclose(traj["u"][:steps], reference.u, atol=atol)
    return reference


def test_adaptive_lambda_compiles_and_follows_numpy(jaco_wall):
    # epsilon large enough that the damping rule is active at every step
    short = jaco_wall.with_horizon(3.0)
    controller = controllers.for_scenario(short, "uf", dict(adaptive=True, epsilon=0.5))
    reference = _agree(short, controller, short.manual_for("uf"))
    fixed = controllers.for_scenario(short, "uf")
    plain = RolloutEngine(Problem.of(short, fixed, stop_on_violation=False)).run(short.manual_for("uf"))
    assert np.abs(plain.u - reference.u).max() > 1e-3  # the rule was active: it changed the torques


def test_pose_tasks_compile_and_follow_numpy(kuka_table):
    from scipy.spatial.transform import Rotation

    from softprio_qp.tasks import FramePoseTask

    scenario = kuka_table.with_horizon(2.0)
    position = scenario.tasks[0]
    kin = RolloutEngine(Problem.of(scenario, "uf")).kin
    kin.update(scenario.q0, np.zeros(scenario.robot.nv))
    start = kin.frame_rotation(position.frame_id)
    target = Rotation.from_rotvec([0.3, -0.2, 0.4]).as_matrix() @ start
    pose = FramePoseTask(position.frame, position.target, target, kp=position.kp[0], duration=1.5, name="pose")
    pose.bind(scenario.robot)
    scenario.tasks = [pose, *scenario.tasks[1:]]
    for name in ("uf", "uf-qp"):
        controller = controllers.for_scenario(scenario, name)
        params = np.zeros(CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False)).n_params)
        reference = _agree(scenario, controller, params)
        assert reference.steps == scenario.n_steps


def test_a_damaged_cached_library_is_rebuilt_not_loaded(tmp_path):
    import shutil

    scenario = scenarios.make("kuka-table").with_horizon(0.3)
    controller = controllers.for_scenario(scenario, "uf")
    first = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), cache=tmp_path / "a")
    manual = scenario.manual_for("uf")
    [expected] = first.evaluate([manual])
    # another cache holding the same library, damaged (a file this process has not mapped)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    damaged = tmp_path / "b" / first.library.relative_to(tmp_path / "a")
    data = damaged.read_bytes()
    damaged.write_bytes(data[: len(data) // 2])  # truncated, as by a full disk or a kill
    second = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), cache=tmp_path / "b")
    assert not second.cached and second.library == damaged
    assert second.evaluate([manual])[0].fitness == expected.fitness
    assert CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), cache=tmp_path / "b").cached


def test_code_generation_keeps_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scenario = scenarios.make("kuka-table").with_horizon(0.2)
    CasadiRollout(
        Problem.of(scenario, controllers.for_scenario(scenario, "uf"), stop_on_violation=False),
        cache=tmp_path / "cache",
    )
    assert Path.cwd() == tmp_path and sorted(p.name for p in tmp_path.iterdir()) == ["cache"]


def test_a_foreign_or_writable_cache_is_not_used_and_builds_leave_no_orphans(tmp_path):
    import os
    import stat
    import warnings

    from softprio_qp.compiled.build import usable_cache

    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)  # anyone could plant a library here
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        private = usable_cache(shared)
    assert private != shared and "not usable" in str(caught[0].message)
    assert private.stat().st_uid == os.getuid() and not private.stat().st_mode & (stat.S_IWGRP | stat.S_IWOTH)
    # a build killed earlier left its temporary files: the next build removes them
    scenario = scenarios.make("kuka-table").with_horizon(0.2)
    controller = controllers.for_scenario(scenario, "uf")
    first = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), cache=tmp_path / "own")
    orphan = first.library.parent / "softprio_rollout.999999999.1.c"
    orphan.write_text("/* left by a killed build */")
    first.library.unlink()
    CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False), cache=tmp_path / "own")
    assert not orphan.exists()
    assert sorted(p.suffix for p in first.library.parent.iterdir()) == [".c", ".sha256", ".so"]


def test_bias_once_compiles_and_follows_numpy(jaco_wall):
    short = jaco_wall.with_horizon(3.0)
    controller = controllers.for_scenario(short, "uf", dict(bias="once"))
    reference = _agree(short, controller, short.manual_for("uf"))
    plain = RolloutEngine(Problem.of(short, controllers.for_scenario(short, "uf"), stop_on_violation=False))
    assert np.abs(plain.run(short.manual_for("uf")).u - reference.u).max() > 1e-2  # another law


@pytest.mark.slow
def test_compiled_ghc_follows_the_numpy_trajectory_at_a_dozen_tasks():
    """icub-table: 12 tasks on 20 joints, the looped projector form (about 100 s to compile)."""
    scenario = scenarios.make("icub-table")
    controller = controllers.for_scenario(scenario, "ghc")
    engine = RolloutEngine(Problem.of(scenario, controller, stop_on_violation=False))
    compiled = CasadiRollout(Problem.of(scenario, controller, stop_on_violation=False))
    levels = np.random.default_rng(5).normal(0.0, 0.5, engine.n_params)
    reference = engine.run(levels, detail=True)
    traj = compiled.trajectory(levels)
    steps = reference.steps
    angles = np.unwrap(scenario.robot.joint_angles_trajectory(reference.q), axis=0)
    np.testing.assert_allclose(traj["angles"][: steps + 1], angles, atol=1e-6)
    np.testing.assert_allclose(traj["u"][:steps], reference.u, atol=1e-6)


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_the_optimisation_level_changes_the_speed_not_the_numbers(tmp_path, monkeypatch):
    # the suite builds at -O1 (tests/conftest.py), the package at -O3: neither uses fast-math,
    # so both libraries compute the same IEEE arithmetic
    from softprio_qp.compiled.build import default_optimise

    short = scenarios.make("ur5-via").with_horizon(1.0)
    problem = Problem.of(short, controllers.for_scenario(short, "uf"), stop_on_violation=False)
    rng = np.random.default_rng(3)
    candidates = [short.manual_for("uf") + rng.normal(0.0, 0.5, short.manual_for("uf").size) for _ in range(4)]
    rows = {}
    for level in ("-O1", "-O3"):
        monkeypatch.setenv("SOFTPRIO_OPTIMISE", level)
        rows[level] = CasadiRollout(problem, cache=tmp_path).accumulators(candidates)[0]
    np.testing.assert_array_equal(rows["-O1"], rows["-O3"])
    assert len(list((tmp_path / "casadi").iterdir())) == 2  # two libraries, one per level
    monkeypatch.setenv("SOFTPRIO_OPTIMISE", "-Ofast")
    with pytest.raises(ConfigurationError, match=r"'-Ofast'; it may be one of -O0, -O1, -O2, -O3, -Os"):
        default_optimise()
