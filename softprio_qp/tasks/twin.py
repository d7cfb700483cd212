"""A task toward a held target: the short way to a new task.

Every task is its error and its Jacobian (:class:`~softprio_qp.tasks.Task`); :class:`TwinTask`
adds the commonest reference, a target held from the start (``x* = target``, ``xd* = xdd* = 0``),
so that a new task is its ``dim``, ``twin_error`` and ``twin_jacobian``::

    class HeightTask(TwinTask):
        dim = 1

        def twin_error(self, kin, x_ref):
            return x_ref - kin.frame_position(self.frame_id)[2:3]

        def twin_jacobian(self, kin, x_ref):
            return kin.frame_jacobian(self.frame_id)[2:3, :]

    HeightTask([0.4], kp=20.0, name="tool height", frame="tool0")

The drift ``Jdot qd`` is derived (automatic differentiation of the symbolic Jacobian along
``qd``) unless the class writes ``twin_drift``. Give the target's ``space`` (``"rotation"`` for a
``log3`` error, :data:`~softprio_qp.references.SPACES`) and the task's value at a state is known,
which :func:`~softprio_qp.testing.check_task` holds the reference at.
"""

from __future__ import annotations

import numpy as np

from ..references import Reference
from .base import Task


class TwinTask(Task):
    """A task from its error and its Jacobian toward a held target (see the module).

    Args:
        target: The reference value held, any shape (flattened: ``ref_size`` is its size).
        kp, kd, name: As for :class:`~softprio_qp.tasks.Task`.
        frame: A frame of the robot the task is about, or ``None``; resolved at :meth:`bind`
            into :attr:`frame_id` (an unknown name lists the frames there are).
        space: Where the target lives (``"vector"``, ``"rotation"``, ``"pose"``, ``"joints"``),
            or ``None`` when unknown.
    """

    def __init__(
        self,
        target: np.ndarray,
        kp: float | np.ndarray = 10.0,
        kd: float | np.ndarray | None = None,
        *,
        name: str,
        frame: str | None = None,
        space: str | None = "vector",
    ) -> None:
        super().__init__(Reference(np.asarray(target, dtype=float).ravel(), space), kp, kd, name=name, frame=frame)
