import numpy as np
import pinocchio as pin
import pytest

from softprio_qp import Kinematics, SimulationDiverged
from softprio_qp.simulators import PinocchioSimulator

from .conftest import random_state


def test_gravity_compensation_holds_the_arm_still(jaco):
    sim = PinocchioSimulator(jaco, 0.01)
    kin = Kinematics(jaco)
    q0 = jaco.configuration([0.0, 2.9, 1.3, -2.07, 1.4, 0.0])
    q, qd = sim.reset(q0, np.zeros(6))
    for k in range(200):
        kin.update(q, qd)
        q, qd = sim.step(kin.bias.copy(), kin, k)  # u = f: qdd = 0
    np.testing.assert_allclose(pin.difference(jaco.model, q0, q), 0.0, atol=1e-9)


def test_one_step_matches_aba_semi_implicit_euler(jaco, rng):
    dt = 0.01
    q, qd = random_state(jaco, rng)
    u = rng.normal(size=6)
    sim = PinocchioSimulator(jaco, dt)
    kin = Kinematics(jaco)
    sim.reset(q, qd)
    kin.update(q, qd)
    q1, qd1 = sim.step(u, kin)
    qdd = pin.aba(jaco.model, jaco.model.createData(), q, qd, u)
    np.testing.assert_allclose(qd1, qd + dt * qdd, atol=1e-10)
    np.testing.assert_allclose(q1, pin.integrate(jaco.model, q, dt * qd1), atol=1e-12)
    # substeps without reusing kinematics give the same first-order scheme
    sub = PinocchioSimulator(jaco, dt, substeps=1)
    sub.reset(q, qd)
    q2, qd2 = sub.step(u)
    np.testing.assert_allclose(qd2, qd1, atol=1e-10)


def test_viscous_friction_dissipates_energy(jaco):
    sim = PinocchioSimulator(jaco, 0.01, damping=2.0)
    kin = Kinematics(jaco)
    data = jaco.model.createData()
    q, qd = sim.reset(jaco.configuration([0.0, 2.9, 1.3, -2.07, 1.4, 0.0]), np.full(6, 0.5))
    energies = []
    for k in range(300):
        kin.update(q, qd)
        energies.append(0.5 * qd @ kin.inertia @ qd)
        q, qd = sim.step(kin.bias.copy(), kin, k)  # gravity compensated: only friction acts
    assert energies[-1] < 1e-3 * energies[0]
    assert np.all(np.diff(energies) < 1e-12)
    assert pin.computeKineticEnergy(jaco.model, data, q, qd) == pytest.approx(0.5 * qd @ kin.inertia @ qd, rel=0.05)


def test_divergence_is_detected(jaco):
    sim = PinocchioSimulator(jaco, 0.01, max_speed=50.0)
    sim.reset(jaco.configuration([0.0, 2.9, 1.3, -2.07, 1.4, 0.0]), np.zeros(6))
    with pytest.raises(SimulationDiverged, match="exceeds 50"):
        sim.step(np.full(6, 1e6), step=3)
    sim.reset(jaco.configuration([0.0, 2.9, 1.3, -2.07, 1.4, 0.0]), np.zeros(6))
    with pytest.raises(SimulationDiverged, match="non-finite"):
        sim.step(np.full(6, np.nan))


def test_pybullet_prints_nothing_into_the_output(tmp_path):
    """pybullet prints its build time on import and warnings on loading a URDF, straight to the
    file descriptors: a replay's table or a pipe would get them."""
    import subprocess
    import sys

    code = (
        "from softprio_qp import robots\n"
        "from softprio_qp.simulators.pybullet_sim import PybulletSimulator\n"
        "PybulletSimulator(robots.load('icub'), 0.01).close()\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "" and "b3Warning" not in result.stderr and "build time" not in result.stderr
