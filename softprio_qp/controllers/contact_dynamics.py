"""The joint accelerations of a robot on rigid contacts as an affine map of its actuated torques.

On contacts with Jacobian ``J_c`` (n_f, nv) and drift ``Jdot_c qd`` that do not move::

    M qdd + h = S^T tau + J_c^T f,        J_c qdd + Jdot_c qd = 0

(``S`` selects the actuated joints; ``tau`` their torques). Eliminating the wrenches with the
contacts' inverse inertia ``Lambda = (J_c M^-1 J_c^T)^-1`` (Aghili, "A unified approach for
inverse and direct dynamics of constrained multibody systems", Multibody System Dynamics 2005;
the same elimination as Pinocchio's constraint dynamics without its drift correction)::

    f   = F tau + f_0,    F = -Lambda J_c M^-1 S^T,    f_0 = Lambda (J_c M^-1 h - Jdot_c qd)
    qdd = B tau + c,      B = M^-1 (S^T + J_c^T F),    c = M^-1 (J_c^T f_0 - h)

``B = P M^-1 S^T`` with ``P = I - M^-1 J_c^T Lambda J_c`` the projector onto the motions the
contacts allow (``J_c B = 0``, ``J_c c = -Jdot_c qd``). A task ``A_i qdd = b_i`` reads
``A_i B tau = b_i - A_i c`` in the actuated torques: the Unified Framework's closed form
(:mod:`softprio_qp.controllers.uf`) then runs on ``M_i = A_i B`` in place of ``A_i M^-1``.
The map needs ``J_c`` of full row rank (independent contacts), which holds for two flat soles.

The torque that holds the robot still (``uf``'s ``bias="once"``), the least-norm ``tau`` of least
``|qdd|``, is ``B^+ (-c)``. ``B``'s range is the contacts' null space (when the contacts' wrenches
span the base's, ``J_c``'s base columns of rank 6), so the least ``|qdd|`` is the least-norm
acceleration the contacts allow, ``qdd* = -J_c^+ Jdot_c qd``, and the least-norm torque that gives
it solves a small equality-constrained least-squares problem in the wrenches
(:func:`holding_torque`): two Cholesky solves of the contacts' size instead of a pseudo-inverse of
``B``, whose normal equations would square its condition (~1e8 on the Talos).

Both functions are written once for the two forms: ``kin`` a
:class:`~softprio_qp.kinematics.Kinematics` (NumPy) or a
:class:`~softprio_qp.symbolic.SymbolicKinematics` (CasADi, the compiled step).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Generic, TypeVar, cast

import casadi as ca
import numpy as np
from scipy.linalg import cho_factor, cho_solve

from ..errors import SimulationDiverged
from ..forms import is_symbolic
from ..symbolic_linalg import cholesky_solve
from ..twins import StepKinematics

M = TypeVar("M", np.ndarray, ca.SX)


@dataclass(frozen=True)
class ContactDynamics(Generic[M]):
    """One step's accelerations and wrenches as affine maps of the actuated torques.

    Attributes:
        B: ``d qdd / d tau`` (nv, n_act).
        c: ``qdd`` at zero torque (nv,).
        F: ``d f / d tau`` (n_f, n_act).
        f0: The wrenches at zero torque (n_f,).
        select: ``S^T`` (nv, n_act): the actuated joints' columns of the identity (NumPy in
            both forms).
        minv_select: ``M^-1 S^T`` (nv, n_act), from the same solve (the UF metrics read it).
    """

    B: M
    c: M
    F: M
    f0: M
    select: np.ndarray
    minv_select: M

    def torques(self, tau: M) -> M:
        """The generalized torques ``S^T tau`` (nv,) of actuated torques ``tau``."""
        select: Any = ca.DM(self.select) if is_symbolic(tau) else self.select
        return cast("M", select @ tau)


def contact_dynamics(kin: StepKinematics[M], jacobian: M, drift: M) -> ContactDynamics[M]:
    """The step's :class:`ContactDynamics` from its one pass (``kin``: ``M``'s factor and ``h``)
    and the contacts' ``J_c`` and ``Jdot_c qd``, in their form.

    Raises:
        SimulationDiverged: When ``J_c M^-1 J_c^T`` is singular (contacts that are not
            independent), naming it (numeric form).
    """
    robot = kin.robot  # type: ignore[attr-defined]
    select = np.eye(robot.nv)[:, robot.actuated]
    n_act = select.shape[1]
    selected = ca.DM(select) if is_symbolic(jacobian) else select
    solved = kin.solve_inertia(_columns(selected, jacobian.T, kin.bias))  # M^-1 [S^T | J_c^T | h]
    minv_s, minv_jt, minv_h = solved[:, :n_act], solved[:, n_act:-1], solved[:, -1]
    inverse_inertia = jacobian @ minv_jt  # Lambda^-1 = J_c M^-1 J_c^T
    right = _columns(jacobian @ minv_s, jacobian @ minv_h - drift)
    both = _solve_pd(inverse_inertia, right, "the contacts' inverse inertia J_c M^-1 J_c^T")
    F, f0 = -both[:, :n_act], both[:, n_act]
    return ContactDynamics(minv_s + minv_jt @ F, minv_jt @ f0 - minv_h, F, f0, select, minv_s)


def holding_torque(kin: StepKinematics[M], jacobian: M, drift: M) -> M:
    """The least-norm actuated torque (n_act,) of least ``|qdd|`` on the contacts, ``B^+ (-c)``
    (module text), in the form of ``kin``.

    The least ``|qdd|`` is ``qdd* = -J_c^T (J_c J_c^T)^-1 Jdot_c qd``. With ``r = M qdd* + h``, the
    torques that give it are ``tau = r_a - J_a^T f`` for the wrenches with ``J_b^T f = r_b``
    (``J_a``, ``J_b``: the actuated and the base columns of ``J_c``); the least-norm one has
    ``G f = J_a r_a - J_b mu``, ``G = J_a J_a^T``, ``(J_b^T G^-1 J_b) mu = J_b^T G^-1 J_a r_a - r_b``.

    Raises:
        SimulationDiverged: When the actuated joints cannot move the contacts independently
            (``G`` singular) or the contacts cannot hold the base (``J_b`` of rank below 6),
            naming it (numeric form).
    """
    robot = kin.robot  # type: ignore[attr-defined]
    act = [int(i) for i in np.flatnonzero(robot.actuated)]
    base = [int(i) for i in np.flatnonzero(~robot.actuated)]
    still = -(jacobian.T @ _solve_pd(jacobian @ jacobian.T, drift, "the contacts' J_c J_c^T"))
    r = kin.inertia_times(still) + kin.bias
    j_a, r_a = jacobian[:, act], r[act]
    gram = j_a @ j_a.T  # G: how the actuated joints move the contacts
    if not base:  # fixed base: the least-norm torque of r's part the wrenches cannot carry
        return cast("M", r_a - j_a.T @ _solve_pd(gram, j_a @ r_a, "the actuated joints' contact Gram J_a J_a^T"))
    j_b = jacobian[:, base]
    solved = _solve_pd(gram, _columns(j_a @ r_a, j_b), "the actuated joints' contact Gram J_a J_a^T")
    g_inv_m, g_inv_jb = solved[:, 0], solved[:, 1:]  # G^-1 J_a r_a, G^-1 J_b
    hold = j_b.T @ g_inv_jb  # J_b^T G^-1 J_b
    mu = _solve_pd(hold, j_b.T @ g_inv_m - r[base], "J_b^T G^-1 J_b (the contacts holding the base)")
    return cast("M", r_a - j_a.T @ (g_inv_m - g_inv_jb @ mu))


def _columns(*parts: Any) -> Any:
    """Matrices (or vectors, as columns) side by side, in their form."""
    if is_symbolic(*parts):
        return ca.horzcat(*parts)
    return np.column_stack(parts)


def _solve_pd(matrix: Any, rhs: Any, what: str) -> Any:
    """``matrix^-1 rhs`` for a symmetric positive definite ``matrix`` in its form; a numeric one
    that is not raises :class:`SimulationDiverged` naming ``what``."""
    if is_symbolic(matrix, rhs):
        return cholesky_solve(matrix, rhs)
    try:
        return cho_solve(cho_factor(matrix), rhs)
    except np.linalg.LinAlgError:
        raise SimulationDiverged(f"{what} is singular", step=-1) from None
