"""Elementary tasks ``A_i(q, qd, t) qdd = b_i(q, qd, t)`` (paper eq. 2, SPEC section 1), one per module.

A new task may be two methods: :class:`~softprio_qp.tasks.twin.TwinTask` derives the rest from
its error and its Jacobian, each written once for both forms. Every task gives its error to a
reference, its Jacobian and its drift ``Jdot qd``, each in a
numeric form (NumPy, from a :class:`~softprio_qp.kinematics.Kinematics`) and a symbolic one
(CasADi, from a :class:`~softprio_qp.symbolic.SymbolicKinematics`, same method names with
``symbolic_``); the rows ``A = J`` and the PD law ``b = xdd* + Kd (xd* - J qd) + Kp e - Jdot qd``
are written once, in :func:`~softprio_qp.tasks.base.pd_law` and the base class, for both forms.
The reference over the horizon is one array (:meth:`Task.reference`) that the numeric form
indexes per step and the compiled engine feeds to the symbolic form as per-step data. A target
with a ``duration`` is approached along a minimum-jerk path from the initial value;
``duration=None`` gives a step target (regulation).
"""

from .base import FrameTask, Task, TaskTerms, gain, pd_law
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
    "FrameOrientationTask",
    "FramePoseTask",
    "FramePositionTask",
    "FrameTask",
    "GazeTask",
    "JointTask",
    "PostureTask",
    "RepellerTask",
    "Task",
    "TaskTerms",
    "TwinTask",
    "gain",
    "log3",
    "matrix3",
    "pd_law",
    "symbolic_log3",
]
