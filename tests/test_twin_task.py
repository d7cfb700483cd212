"""A task in two methods (TwinTask): its rows are those of the same task written in full."""

from __future__ import annotations

import numpy as np
import pytest

from softprio_qp.errors import ConfigurationError, UnknownNameError
from softprio_qp.kinematics import Kinematics
from softprio_qp.tasks import FrameOrientationTask, TwinTask, log3, matrix3
from softprio_qp.testing import check_task, random_state

FRAME = "j2s6s200_end_effector"


class Attitude(TwinTask):
    dim = 3

    def twin_error(self, kin, x_ref):
        return log3(matrix3(x_ref) @ kin.frame_rotation(self.frame_id).T)

    def twin_jacobian(self, kin, x_ref):
        return kin.frame_jacobian(self.frame_id)[3:, :]


def test_two_methods_give_the_rows_of_the_task_written_in_full(jaco, rng) -> None:
    """The derived drift (automatic differentiation of J along qd) is the frame's closed-form
    Jdot qd; the rows are FrameOrientationTask's at the same held target."""
    target = np.eye(3)
    twin = Attitude(target, kp=7.0, name="twin", frame=FRAME, space="rotation")
    full = FrameOrientationTask(FRAME, target, kp=7.0)
    twin.bind(jaco)
    full.bind(jaco)
    kin = Kinematics(jaco)
    times = np.arange(3) * 0.01
    for _ in range(4):
        kin.update(*random_state(jaco, rng))
        twin.reset(kin, times)
        full.reset(kin, times)
        assert np.allclose(twin.drift(kin), full.drift(kin), atol=1e-10)
        assert np.allclose(twin.jacobian(kin), full.jacobian(kin), atol=1e-12)
        assert np.allclose(twin.error(kin), full.error(kin), atol=1e-10)
        (a_twin, b_twin), (a_full, b_full) = twin.terms(kin, 1), full.terms(kin, 1)
        assert np.allclose(a_twin, a_full) and np.allclose(b_twin, b_full, atol=1e-8 * (1 + np.abs(b_full).max()))


def test_a_two_method_task_passes_the_checker_where_its_error_is_zero(jaco) -> None:
    report = check_task(Attitude(np.eye(3), name="attitude", frame=FRAME, space="rotation"), jaco)
    assert report.ok and report.worst["rows"] < 1e-5 and report.worst["symbolic rows"] < 1e-10
    # without its space, its value is unknown: a log3 error is checked at the target, where its rows do not hold
    unknown = Attitude(np.eye(3), name="attitude", frame=FRAME, space=None)
    assert not check_task(unknown, jaco, raise_on_failure=False).ok


def test_a_two_method_task_that_misstates_its_size_is_refused(jaco) -> None:
    class Wrong(Attitude):
        dim = 2

    with pytest.raises(ConfigurationError, match="twin_jacobian must give"):
        Wrong(np.eye(3), name="wrong", frame=FRAME).bind(jaco)
    with pytest.raises(UnknownNameError, match="j2s6s200_end_effector"):
        Attitude(np.eye(3), name="nowhere", frame="no_such_frame").bind(jaco)
