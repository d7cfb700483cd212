"""Elementary tasks ``A_i(q, qd, t) qdd = b_i(q, qd, t)`` (paper eq. 2, SPEC section 1), one per module.

A task is its error and its Jacobian, each written once for both forms on a
:class:`~softprio_qp.twins.StepKinematics` (``twin_error``, ``twin_jacobian``, and where it is known
in closed form ``twin_drift``, ``Jdot qd``); :class:`~softprio_qp.tasks.base.Task` derives the
numeric and symbolic rows ``A = J``, ``b = xdd* + Kd (xd* - J qd) + Kp e - Jdot qd``
(:func:`~softprio_qp.tasks.base.pd_law`), the drift when none is given, and the rest. Its
reference (:mod:`softprio_qp.references`) is sampled once per rollout over the horizon: the
numeric form indexes it per step and the compiled engine feeds it to the symbolic form as
per-step data. A target with a ``duration`` is approached along a minimum-jerk path from the
initial value; ``duration=None`` gives a step target (regulation).
"""

from .angular_momentum import AngularMomentumTask
from .base import Task, TaskError, TaskTerms, gain, pd_law
from .com import CentreOfMassTask
from .frame_orientation import FrameOrientationTask
from .frame_pose import FramePoseTask
from .frame_position import FramePositionTask
from .gaze import GazeTask
from .joint import JointTask
from .posture import PostureTask
from .repeller import RepellerTask
from .rotations import log3, matrix3, symbolic_log3
from .twin import TwinTask

__all__ = [
    "AngularMomentumTask",
    "CentreOfMassTask",
    "FrameOrientationTask",
    "FramePoseTask",
    "FramePositionTask",
    "GazeTask",
    "JointTask",
    "PostureTask",
    "RepellerTask",
    "Task",
    "TaskError",
    "TaskTerms",
    "TwinTask",
    "gain",
    "log3",
    "matrix3",
    "pd_law",
    "symbolic_log3",
]
