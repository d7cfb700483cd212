"""The types the numeric and the symbolic twin of a control step share.

Every part of a control step has two forms: a numeric one on NumPy arrays (what the Pinocchio
loop runs) and a symbolic one on CasADi ``SX`` (what the compiled library is generated from).
A formula written once for both forms takes and returns a :data:`Matrix`. What a step exposes
to the tasks and the controllers is :class:`StepKinematics`, generic in the form's matrix type:
:class:`~softprio_qp.kinematics.Kinematics` is a ``StepKinematics[np.ndarray]`` and
:class:`~softprio_qp.symbolic.SymbolicKinematics` a ``StepKinematics[ca.SX]`` (mypy holds both
to it: :mod:`softprio_qp.twin_checks`).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import Protocol, TypeVar, Union, cast

import casadi as ca
import numpy as np

#: A matrix of either form: a NumPy array (numeric) or a CasADi ``SX`` (symbolic). The
#: implementation of a formula that branches on the form takes it; its overloads say that a form
#: goes in and the same form comes out.
Matrix = Union[np.ndarray, ca.SX]  # noqa: UP007  (an alias evaluated at run time)

#: The matrix type of one form.
M = TypeVar("M")
#: What a memoised computation gives.
T = TypeVar("T")

#: A scalar of either form, for a formula written once over scalars.
Scalar = TypeVar("Scalar", float, ca.SX)

#: A formula written once for both forms: its arguments and its result are all NumPy arrays, or
#: all CasADi ``SX``.
Twin = TypeVar("Twin", np.ndarray, ca.SX)


class StepKinematics(Protocol[M]):
    """What one control step exposes about its state, in one form (``M``: its matrix type)."""

    @property
    def qd(self) -> M:
        """Joint velocities (nv,) [rad/s]."""

    @property
    def inertia(self) -> M:
        """Joint-space inertia ``M(q)`` (nv, nv)."""

    @property
    def bias(self) -> M:
        """``f = C(q, qd) qd + g(q)`` (nv,) [N.m]."""

    @property
    def cholesky(self) -> M:
        """Upper Cholesky factor ``R`` of ``M = R^T R``."""

    def inertia_times(self, x: M) -> M:
        """``M x``."""

    def solve_inertia(self, rhs: M) -> M:
        """``M^-1 rhs``."""

    @property
    def joint_angles(self) -> M:
        """Joint angles (nv,) [rad or m] (``atan2(sin, cos)`` of a continuous joint's ``q``)."""

    def joint_selection(self, index: Sequence[int] | None = None) -> M:
        """Rows of the identity (k, nv): the Jacobian of the joint angles ``index`` (all: ``None``)."""

    def memo(self, key: Hashable, make: Callable[[], T]) -> T:
        """``make()`` computed once for this state (what several methods of a task share)."""

    def frame_position(self, frame_id: int) -> M:
        """World position of a frame (3,) [m]."""

    def frame_rotation(self, frame_id: int) -> M:
        """World orientation of a frame (3, 3)."""

    def frame_jacobian(self, frame_id: int) -> M:
        """World-aligned frame Jacobian (6, nv): linear rows, then angular."""

    def frame_bias_acceleration(self, frame_id: int) -> M:
        """``Jdot qd`` of the frame (6,)."""

    def frame_local_jacobian(self, frame_id: int) -> M:
        """The frame's Jacobian in its own frame (6, nv), linear rows first."""

    def frame_local_drift(self, frame_id: int, classical: bool) -> M:
        """The frame's spatial (or ``classical``) acceleration at ``qdd = 0``, in its own frame (6,)."""


class WholeBody(StepKinematics[M], Protocol[M]):
    """A step's kinematics that also knows the whole body: its centre of mass and centroidal
    momentum (both forms)."""

    def com_position(self) -> M:
        """World position of the centre of mass (3,) [m]."""

    def com_jacobian(self) -> M:
        """Jacobian of the centre of mass (3, nv)."""

    def com_bias_acceleration(self) -> M:
        """``Jdot_com qd`` (3,)."""

    def centroidal_map(self) -> M:
        """The centroidal momentum matrix ``A_g`` (6, nv)."""

    def centroidal_bias(self) -> M:
        """``Adot_g qd`` (6,)."""


def whole_body(kin: StepKinematics[M], task: str) -> WholeBody[M]:
    """``kin`` as a :class:`WholeBody`, or a :class:`~softprio_qp.errors.ConfigurationError`
    naming ``task`` when this form of the kinematics has no centre of mass (the compiled one)."""
    if not hasattr(kin, "com_jacobian"):
        from .errors import ConfigurationError

        raise ConfigurationError(f"{task}: this form of the kinematics has no whole-body terms (use backend='numpy')")
    return cast("WholeBody[M]", kin)


class Compilable(Protocol):
    """A part of a scenario that may have a symbolic form: every task, controller, fitness,
    obstacle and priority family answers with the same signature."""

    def symbolic_form(self) -> str | None:
        """Why this part cannot be compiled (``None`` when it can)."""
