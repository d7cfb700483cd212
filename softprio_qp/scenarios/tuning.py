"""What the standard benchmark's own missions share: their controllers' options and the effort
scale of their fitness."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..robots import Robot


def controller_options(lam: float, orders: Sequence[Sequence[str]]) -> dict[str, dict[str, Any]]:
    """``uf`` and ``uf-qp`` at the resolved-acceleration metric with regularisation ``lam``
    (``uf`` cancelling the bias forces once), and ``hqp`` switching between ``orders``."""
    return {
        "uf": {"metric": "resolved-acceleration", "lam": lam, "bias": "once"},
        "uf-qp": {"metric": "resolved-acceleration", "lam": lam},
        "hqp": {"orders": [list(order) for order in orders]},
    }


def squared_effort(robot: Robot) -> float:
    """``sum_i tau_max,i^2`` [N^2 m^2]: the fitness' effort scale is ``n_steps`` times half of it."""
    return float(np.sum(np.asarray(robot.effort_limit) ** 2))
