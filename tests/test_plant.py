"""The plant: a robot and loop other than the controller's model (inertias, armature, friction,
delay, torque noise), in the three simulators and the compiled library."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import scenarios
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.contexts import ContextLearning, learning_base, space_of
from softprio_qp.controllers import for_scenario
from softprio_qp.errors import ConfigurationError
from softprio_qp.plant import Plant, hold_torque
from softprio_qp.problem import Problem
from softprio_qp.randomisation import dynamics_space
from softprio_qp.rollout import RolloutEngine
from softprio_qp.symbolic import SymbolicRobot
from softprio_qp.testing import random_state


def _with(scenario: scenarios.Scenario, **plant: object) -> scenarios.Scenario:
    return dataclasses.replace(scenario, plant=Plant.of(scenario.robot, **plant))  # type: ignore[arg-type]


def _inertia(model: pin.Model, q: np.ndarray) -> np.ndarray:
    m = pin.crba(model, model.createData(), q)
    return np.triu(m) + np.triu(m, 1).T


def test_zero_perturbation_reproduces_the_nominal_rollout_bit_for_bit(jaco_wall: scenarios.Scenario) -> None:
    nominal = RolloutEngine(Problem.of(jaco_wall, "uf")).run("manual")
    zero = RolloutEngine(Problem.of(_with(jaco_wall, max_delay=2), "uf")).run("manual")
    for name in ("q", "qd", "u", "end_effector"):
        assert np.array_equal(getattr(zero, name), getattr(nominal, name)), name
    assert zero.fitness == nominal.fitness


def test_a_delay_of_k_steps_delays_the_applied_torques_by_exactly_k(jaco_wall: scenarios.Scenario) -> None:
    for k in (1, 3):
        engine = RolloutEngine(Problem.of(_with(jaco_wall, delay=k), "uf"))
        rollout = engine.run("manual")
        assert engine.simulator.channel is not None
        applied = np.array(engine.simulator.channel.applied)
        assert len(applied) == rollout.steps
        assert np.array_equal(applied[k:], rollout.u[: rollout.steps - k])
        hold = hold_torque(jaco_wall.robot, jaco_wall.q0, jaco_wall.qd0)
        assert np.array_equal(applied[:k], np.tile(hold, (k, 1)))


def test_scaling_every_body_and_drive_scales_the_inertia_and_gravity(jaco: object, rng: np.random.Generator) -> None:
    """M and g are linear in the inertial parameters: every body and armature times s gives s M, s g
    (an identity independent of how the plant builds its model)."""
    robot = jaco
    s = 1.37
    plant = Plant.of(robot, mass_scale=s, armature=(s - 1.0) * robot.model.armature)
    model = plant.model(robot.model)
    q = random_state(robot, rng)[0]
    assert np.allclose(_inertia(model, q), s * _inertia(robot.model, q), rtol=1e-12, atol=1e-12)
    g_plant = pin.computeGeneralizedGravity(model, model.createData(), q)
    g_model = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
    assert np.allclose(g_plant, s * g_model, rtol=1e-12, atol=1e-12)


def test_the_symbolic_plant_is_pinocchios_plant_model(jaco: object, rng: np.random.Generator) -> None:
    import casadi as ca

    robot = jaco
    scales = rng.uniform(0.7, 1.3, robot.model.njoints - 1)
    plant = Plant.of(robot, mass_scale=scales, armature=rng.uniform(0.0, 0.02, robot.nv))
    model = plant.model(robot.model)
    s_sym, a_sym = ca.SX.sym("s", scales.size), ca.SX.sym("a", robot.nv)
    theta, qd = ca.SX.sym("theta", robot.nv), ca.SX.sym("qd", robot.nv)
    sym = SymbolicRobot(robot).scaled(s_sym, a_sym)
    fn = ca.Function("plant", [theta, qd, s_sym, a_sym], [sym.inertia(theta), sym.bias(theta, qd)])
    q, v = random_state(robot, rng)
    m, f = fn(robot.joint_angles(q), v, scales, model.armature)
    assert np.allclose(np.asarray(m), _inertia(model, q), atol=1e-10)
    assert np.allclose(np.asarray(f).ravel(), pin.nonLinearEffects(model, model.createData(), q, v), atol=1e-10)


def test_one_compiled_library_serves_every_plant(jaco_wall: scenarios.Scenario) -> None:
    """Five plants (bodies, drives, friction, delays, noise) on the nominal plant's library: no new
    compilation, and each episode is the numpy backend's on that plant."""
    space = space_of(jaco_wall, "dynamics")
    base = learning_base(jaco_wall, "dynamics")
    controller = for_scenario(jaco_wall, "uf")
    compiled = CasadiRollout(Problem.of(base, controller, stop_on_violation=False), threads=1)
    library, seconds = compiled.library, compiled.compile_seconds
    manual = RolloutEngine(Problem.of(jaco_wall, "uf")).resolve_params("manual")
    plants = [space.variant(jaco_wall, c) for c in space.held_out()[:5]]
    assert len({v.plant.delay for v in plants}) > 1 and all(np.any(v.plant.torque_noise) for v in plants)
    evaluations = compiled.evaluate([manual] * 5, [compiled.inputs_for(v) for v in plants])
    assert compiled.library == library and compiled.compile_seconds == seconds
    for variant, compiled_eval in zip(plants, evaluations):
        numpy_eval = RolloutEngine(Problem.of(variant, "uf", stop_on_violation=False)).run(manual)
        assert compiled_eval.feasible == numpy_eval.feasible
        assert compiled_eval.raw_fitness == pytest.approx(numpy_eval.raw_fitness, rel=1e-8, abs=1e-10)


def test_a_compiled_delay_is_the_numpy_delay(kuka_table: scenarios.Scenario) -> None:
    controller = for_scenario(kuka_table, "uf")
    compiled = CasadiRollout(
        Problem.of(_with(kuka_table, max_delay=2), controller, stop_on_violation=False), threads=1
    )  # the dynamics space's library
    manual = RolloutEngine(Problem.of(kuka_table, "uf")).resolve_params("manual")
    delayed = _with(kuka_table, delay=2, max_delay=2)
    got = compiled.evaluate([manual], [compiled.inputs_for(delayed)])[0]
    want = RolloutEngine(Problem.of(delayed, "uf", stop_on_violation=False)).run(manual)
    undelayed = compiled.evaluate([manual])[0]
    assert got.raw_fitness == pytest.approx(want.raw_fitness, rel=1e-9)
    assert abs(got.raw_fitness - undelayed.raw_fitness) > 1e-6


def test_the_noise_is_the_seeds_and_the_channels(jaco: object) -> None:
    plant = Plant.of(jaco, torque_noise=[0.1, 0.2, 0.3, 0.0, 0.1, 0.1], noise_seed=4)
    noise = plant.noise(500)
    assert np.array_equal(noise, Plant.of(jaco, torque_noise=plant.torque_noise, noise_seed=4).noise(500))
    assert not np.array_equal(noise, Plant.of(jaco, torque_noise=plant.torque_noise, noise_seed=5).noise(500))
    assert np.all(noise[:, 3] == 0.0)
    assert np.allclose(noise.std(axis=0), plant.torque_noise, rtol=0.15)
    stream = plant.noise_stream()
    assert np.array_equal(np.array([next(stream) for _ in range(500)]), noise)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"mass_scale": [1.0, 1.0, 0.0, 1.0, 1.0, 1.0]}, "mass_scale of j2s6s200_joint_3 must be > 0"),
        ({"mass_scale": [1.0, 1.0]}, "one value or 6"),
        ({"delay": 3, "max_delay": 2}, "delay <= max_delay"),
        ({"delay": -1}, "whole number >= 0"),
        ({"armature": -1.0}, "would be negative"),
        ({"torque_noise": -0.1}, "torque_noise must be >= 0"),
    ],
)
def test_a_plant_the_robot_cannot_take_is_refused(jaco: object, options: dict, message: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ConfigurationError, match=message):
        Plant.of(jaco, **options)


def test_dynamics_spaces_and_both(jaco_wall: scenarios.Scenario) -> None:
    plants = space_of(jaco_wall, "dynamics")
    both = space_of(jaco_wall, "both")
    assert both.dim == jaco_wall.contexts.dim + plants.dim
    c = both.held_out()[0]
    variant = both.variant(jaco_wall, c)
    mission_only = jaco_wall.contexts.variant(jaco_wall, c[: jaco_wall.contexts.dim])
    assert np.array_equal(variant.fitness.goal, mission_only.fitness.goal)
    assert variant.plant is not None and variant.plant.max_delay == 2
    with pytest.raises(ConfigurationError, match="declares no dynamics contexts"):
        space_of(scenarios.make("panda-shelf"), "dynamics")
    with pytest.raises(ConfigurationError, match="every spread is zero"):
        dynamics_space(jaco_wall.robot, mass=0.0, armature=0.0, friction=0.0, max_delay=0)
    with pytest.raises(ConfigurationError, match="context space"):
        ContextLearning(2, space="robots")


def test_pybullet_and_mujoco_take_the_plants_bodies(kuka_table: scenarios.Scenario, rng: np.random.Generator) -> None:
    """Their own mass matrices (pybullet's calculateMassMatrix, MuJoCo's qM) are the plant model's."""
    pytest.importorskip("pybullet")
    pytest.importorskip("mujoco")
    import mujoco

    from softprio_qp.simulators.mujoco_sim import MujocoSimulator
    from softprio_qp.simulators.pybullet_sim import PybulletSimulator

    robot = kuka_table.robot
    plant = Plant.of(robot, mass_scale=rng.uniform(0.7, 1.3, robot.nv), armature=0.01)
    model = plant.model(robot.model)
    q = random_state(robot, rng)[0]
    angles = robot.joint_angles(q)
    bullet = PybulletSimulator(robot, 0.01, plant=plant)
    try:
        m_bullet = np.array(bullet.pb.calculateMassMatrix(bullet.body, angles.tolist(), physicsClientId=bullet.client))
    finally:
        bullet.close()
    m_plant = _inertia(model, q)
    armature = np.diag(model.armature)
    assert np.allclose(m_bullet, m_plant - armature, atol=1e-6 * np.abs(m_plant).max())  # pybullet: no armature
    sim = MujocoSimulator(robot, 0.01, plant=plant)
    sim.reset(q, np.zeros(robot.nv))
    full = np.zeros((sim.model.nv, sim.model.nv))
    mujoco.mj_fullM(sim.model, sim.data, full)
    m_mujoco = full[np.ix_(sim._dofs, sim._dofs)]
    assert np.allclose(m_mujoco, m_plant, atol=1e-6 * np.abs(m_plant).max())


def test_the_command_line_learns_over_plants(tmp_path: object) -> None:
    from pathlib import Path

    from softprio_qp.cli import main

    out = Path(str(tmp_path)) / "dyn"
    learn = ["learn", "kuka-table", "--contexts", "2", "--context-space", "dynamics", "--generations", "1"]
    assert main([*learn, "--popsize", "4", "--out", str(out), "--quiet"]) == 0
    result = out / "result.json"
    assert main(["evaluate", "kuka-table", "--params", str(result), "--held-out", "--context-space", "dynamics"]) == 0
    assert main(["evaluate", "kuka-table", "--params", str(result)]) == 0  # on the nominal robot
    assert main(["evaluate", "kuka-table", "--context-space", "dynamics"]) == 2  # without --held-out
    assert main(["learn", "kuka-table", "--context-space", "dynamics", "--generations", "1"]) == 2  # no --contexts
    assert main(["learn", "panda-shelf", "--contexts", "2", "--context-space", "dynamics", "--generations", "1"]) == 2


def test_a_checkpoint_keeps_the_context_space(tmp_path: object) -> None:
    from pathlib import Path

    from softprio_qp.cli import main

    folder = Path(str(tmp_path)) / "ck"
    learn = ["learn", "kuka-table", "--contexts", "2", "--context-space", "dynamics", "--generations", "2"]
    assert main([*learn, "--popsize", "4", "--checkpoint", str(folder), "--quiet"]) == 0
    from softprio_qp.checkpoint import load_checkpoint

    config = load_checkpoint(folder).config
    assert config.contexts is not None and config.contexts.space == "dynamics"
    assert main(["learn", "--resume", str(folder), "--quiet"]) == 0


def test_a_plant_of_another_robot_is_refused(jaco_wall: scenarios.Scenario, kuka_table: scenarios.Scenario) -> None:
    with pytest.raises(ConfigurationError, match="mass_scale has 6 entries, kuka_lwr needs 7"):
        dataclasses.replace(kuka_table, plant=Plant.of(jaco_wall.robot, mass_scale=1.1))
