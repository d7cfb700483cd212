"""The rows of all tasks of one step: ``TaskStack`` (numeric, preallocated arrays) and
``SymbolicTaskStack`` (CasADi expressions, the same attribute names)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .kinematics import Kinematics
from .tasks import Task, TaskTerms


class TaskStack:
    """Stacked ``A = [A_1; ...; A_nt]`` (m, nv) and ``b`` (m,) of a task list.

    The arrays are allocated once and overwritten every step by :meth:`update`; controllers
    read ``A``, ``b``, ``slices`` (rows of each task) and ``row_task`` (task of each row).
    """

    def __init__(self, tasks: Sequence[Task], nv: int) -> None:
        self.tasks = list(tasks)
        self.dims = [t.dim for t in self.tasks]
        offsets = np.concatenate([[0], np.cumsum(self.dims)]).astype(int)
        self.slices = [slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:])]
        self.rows = int(offsets[-1])
        self.row_task = np.repeat(np.arange(len(self.tasks)), self.dims)
        self.A = np.zeros((self.rows, nv))
        self.b = np.zeros(self.rows)
        self._views = [(self.A[s], self.b[s]) for s in self.slices]

    def __len__(self) -> int:
        return len(self.tasks)

    def __getitem__(self, i: int) -> TaskTerms:
        s = self.slices[i]
        return TaskTerms(self.A[s], self.b[s])

    def update(self, kin: Kinematics, step: int) -> None:
        """Fill ``A`` and ``b`` with every task's rows at control step ``step``."""
        for task, (A, b) in zip(self.tasks, self._views):
            task.write_terms(kin, step, A, b)


class SymbolicTaskStack:
    """The symbolic rows of a task list: ``A`` (m, nv), ``b`` (m,), ``slices`` and ``row_task``
    as in :class:`TaskStack`, and ``blocks``, the ``(A_i, b_i)`` of each task."""

    def __init__(self, blocks: Sequence[tuple[Any, Any]]) -> None:
        import casadi as ca

        self.blocks = list(blocks)
        self.dims = [int(a.shape[0]) for a, _ in self.blocks]
        offsets = np.concatenate([[0], np.cumsum(self.dims)]).astype(int)
        self.slices = [slice(int(a), int(b)) for a, b in zip(offsets[:-1], offsets[1:])]
        self.rows = int(offsets[-1])
        self.row_task = np.repeat(np.arange(len(self.blocks)), self.dims)
        self.A = ca.vertcat(*[a for a, _ in self.blocks])
        self.b = ca.vertcat(*[b for _, b in self.blocks])

    def __len__(self) -> int:
        return len(self.blocks)
