"""Reference trajectories for tasks: constant targets and minimum-jerk transitions.

Each reference is sampled once per rollout over the whole time grid.
"""

from __future__ import annotations

from typing import Any, cast

import casadi as ca
import numpy as np


def minimum_jerk(times: np.ndarray, duration: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk phase ``s(t)`` from 0 to 1 over ``duration`` and its derivatives.

    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` with ``tau = t / duration`` clipped to [0, 1]
    (Flash & Hogan 1985). A ``duration`` of ``None`` or 0 gives a step (``s = 1`` throughout).

    Returns:
        ``(s, sd, sdd)``, each of shape ``times.shape`` [1, 1/s, 1/s^2].
    """
    times = np.asarray(times, dtype=float)
    if duration is None or duration <= 0.0:
        return np.ones_like(times), np.zeros_like(times), np.zeros_like(times)
    tau = np.clip(times / duration, 0.0, 1.0)
    active = (times >= 0.0) & (times <= duration)
    s = _phase(tau)
    sd = np.where(active, 30.0 * tau**2 * (1.0 - tau) ** 2 / duration, 0.0)
    sdd = np.where(active, 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / duration**2, 0.0)
    return s, sd, sdd


def minimum_jerk_path(
    start: np.ndarray, delta: np.ndarray, times: np.ndarray, duration: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The straight minimum-jerk path from ``start`` by ``delta`` over ``duration``: the value,
    rate and acceleration at each of ``times``, shapes ``(T, n)`` (:func:`minimum_jerk`)."""
    s, sd, sdd = minimum_jerk(times, duration)
    return start + s[:, None] * delta, sd[:, None] * delta, sdd[:, None] * delta


def symbolic_minimum_jerk_phase(t: ca.SX, duration: ca.SX) -> ca.SX:
    """The phase ``s(t)`` of :func:`minimum_jerk` as a CasADi expression (``duration > 0``)."""
    return cast("ca.SX", _phase(ca.fmin(ca.fmax(t / duration, 0.0), 1.0)))


def _phase(tau: Any) -> Any:
    """``10 tau^3 - 15 tau^4 + 6 tau^5``, plain arithmetic for both forms."""
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
