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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from ..errors import SimulationDiverged
from ..kinematics import Kinematics


@dataclass(frozen=True)
class ContactDynamics:
    """One step's accelerations and wrenches as affine maps of the actuated torques.

    Attributes:
        B: ``d qdd / d tau`` (nv, n_act).
        c: ``qdd`` at zero torque (nv,).
        F: ``d f / d tau`` (n_f, n_act).
        f0: The wrenches at zero torque (n_f,).
        select: ``S^T`` (nv, n_act): the actuated joints' columns of the identity.
        minv_select: ``M^-1 S^T`` (nv, n_act), from the same solve (the UF metrics read it).
    """

    B: np.ndarray
    c: np.ndarray
    F: np.ndarray
    f0: np.ndarray
    select: np.ndarray
    minv_select: np.ndarray

    def torques(self, tau: np.ndarray) -> np.ndarray:
        """The generalized torques ``S^T tau`` (nv,) of actuated torques ``tau``."""
        return np.asarray(self.select @ tau)


def contact_dynamics(kin: Kinematics, jacobian: np.ndarray, drift: np.ndarray) -> ContactDynamics:
    """The step's :class:`ContactDynamics` from its one pass (``kin``: ``M``'s factor and ``h``)
    and the contacts' ``J_c`` and ``Jdot_c qd``.

    Raises:
        SimulationDiverged: When ``J_c M^-1 J_c^T`` is singular (contacts that are not
            independent), naming it.
    """
    robot = kin.robot
    select = np.eye(robot.nv)[:, robot.actuated]
    n_act = select.shape[1]
    solved = kin.solve_inertia(np.column_stack([select, jacobian.T, kin.bias]))  # M^-1 [S^T | J_c^T | h]
    minv_s, minv_jt, minv_h = solved[:, :n_act], solved[:, n_act:-1], solved[:, -1]
    try:
        factor = cho_factor(jacobian @ minv_jt)  # Lambda^-1 = J_c M^-1 J_c^T
    except np.linalg.LinAlgError:
        raise SimulationDiverged("the contacts' inverse inertia J_c M^-1 J_c^T is singular", step=-1) from None
    F = -cho_solve(factor, jacobian @ minv_s)
    f0 = cho_solve(factor, jacobian @ minv_h - drift)
    return ContactDynamics(minv_s + minv_jt @ F, minv_jt @ f0 - minv_h, F, f0, select, minv_s)
