"""Model-error compensation: a disturbance observer that estimates the torque the model misses.

Every controller computes its torques on the nominal model. On a robot whose bodies are 20 %
lighter, whose drives have friction the model lacks or whose commands arrive late, the robot
obeys ``M qdd + f = u + d``, where ``d`` is the torque the nominal ``M`` and ``f`` miss. The
tasks' PD springs then hold the error at an offset that no priority profile removes.

The observer is the generalized-momentum residual of De Luca and Mattone (ICRA 2003; De Luca
et al., IROS 2006). With ``p = M qd`` the generalized momentum,
``pdot = u + C^T qd - g + d``, and the residual ``r = K (p(t) - p(0) - int (u + C^T qd - g + r))``
obeys ``rdot = K (d - r)``: a first-order filter of ``d`` at bandwidth ``K`` [1/s] that needs no
acceleration. In discrete time, over one control period ``[t_{k-1}, t_k]`` with the torque held,
``Mdot qd + C^T qd - g`` is ``-f`` to first order (``Mdot = C + C^T``), so the momentum balance
of the period is ``M_{k-1} (qd_k - qd_{k-1}) = (u_{k-1} - f_{k-1} + d) dt`` and::

    s_{k-1} = M_{k-1} qd_{k-1} + (u_{k-1} - f_{k-1}) dt                # recorded after command k-1
    r_k     = r_{k-1} + K ((M_{k-1} + D dt) qd_k - s_{k-1} - r_{k-1} dt)  # at state k

The model includes the joint friction the mission states (``Scenario.joint_damping``, ``D``):
the simulator integrates it implicitly, ``M (qd_k - qd_{k-1}) = (u - f - D qd_k) dt``, hence
the ``D dt`` above, and only friction beyond the stated one is model error. It reads only the
step's ``M`` and ``f`` (the one dynamics pass), and on the nominal model under the semi-implicit
Euler simulator with one substep it is zero to rounding: the observer then changes nothing, and a
profile tuned without it behaves the same on the nominal robot. ``K dt = 1`` is the per-period
estimate itself (no filtering); ``K dt`` must lie in ``(0, 1]``. The estimate is fed forward:
the torque sent is ``clip(u - r)`` to the effort limits, so that the robot moves as the model
says the controller's ``u`` moves it.

The state carried from one step to the next is ``(r, M_{k-1} + D dt, s_{k-1})``; before the
first command ``r = 0``. :class:`MomentumObserver` is the numeric form and
:func:`symbolic_compensate` the CasADi form; :func:`residual` and :func:`balance` hold the two
lines once, for both.

When it is right, and when integral action would be: the observer estimates a *torque*, whatever
its source (masses, friction, a payload, a late or noisy drive), and cancels it before any task
sees it, so every task and every priority profile keeps the behaviour it has on the model; it
needs the torque actually applied, which on a real robot is the command (or a joint torque
sensor's reading). Its bandwidth ``K`` is bounded by the loop's delay: with ``tau`` of delay
between command and torque the estimate's loop is ``rdot = K (d - r(t - tau))``, stable only for
``K tau < pi / 2`` (20 ms of delay: ``K < 78``; this package's default for the arms is 20).
Integral action on the task errors (not built here) removes an offset only in the directions the
tasks measure, with a gain per task that the priorities then weigh; it is the choice when the
torque is not known (a position-controlled robot) or when the error is in the task's own
measurement (a camera's bias), not in the dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from scipy.special import expit

from .errors import ConfigurationError


def residual(r: Any, mass_prev: Any, s_prev: Any, qd: Any, gain: Any, dt: float) -> Any:
    """``r_k = r_{k-1} + K (M_{k-1} qd_k - s_{k-1} - r_{k-1} dt)``, on numpy arrays or CasADi
    expressions alike (``@`` is the matrix product of both)."""
    return r + gain * (mass_prev @ qd - s_prev - r * dt)


def balance(mass: Any, qd: Any, u: Any, bias: Any, dt: float) -> Any:
    """``s_k = M_k qd_k + (u_k - f_k) dt``: what the model says the momentum is one period on."""
    return mass @ qd + (u - bias) * dt


def check_gain(gain: float, dt: float) -> float:
    """``gain`` [1/s] as a float, checked against the control period ``dt`` [s].

    Raises:
        ConfigurationError: Unless ``0 <= gain`` and ``gain * dt <= 1`` (0 is off).
    """
    try:
        gain = float(gain)
    except (TypeError, ValueError):
        raise ConfigurationError(f"observer_gain must be a number [1/s], got {gain!r}") from None
    if not (np.isfinite(gain) and gain >= 0.0):
        raise ConfigurationError(f"observer_gain must be finite and >= 0 [1/s] (0 is off), got {gain}")
    if gain * dt > 1.0 + 1e-12:
        raise ConfigurationError(
            f"observer_gain {gain} [1/s] is above 1/dt = {1.0 / dt:g} for a control period of {dt} s "
            f"(the discrete observer needs gain * dt <= 1)"
        )
    return gain


#: The lowest gain a learned observer gain can take [1/s]; the highest is ``1 / dt``.
LEARNED_GAIN_LOW = 1.0


def learned_gain(z: Any, dt: float) -> Any:
    """The observer gain [1/s] a learned parameter ``z`` stands for, in either form (a float or
    a CasADi expression)::

        K = K_lo (K_hi / K_lo)^S(z),   K_lo = LEARNED_GAIN_LOW,  K_hi = 1 / dt,  S the logistic

    Every ``z`` gives a gain the discrete observer takes (``K dt <= 1``), log-uniform in ``S``:
    at ``z = 0`` the geometric mean (10 1/s at 10 ms), the optimiser's steps alike at every scale.
    """
    low, high = _log_range(dt)
    if isinstance(z, (ca.SX, ca.MX, ca.DM)):
        return ca.exp(low + (high - low) / (1 + ca.exp(-z)))
    return float(np.exp(low + (high - low) * expit(float(z))))


def _log_range(dt: float) -> tuple[float, float]:
    """``(log K_lo, log K_hi)`` of a learned gain at the control period ``dt`` [s]."""
    return float(np.log(LEARNED_GAIN_LOW)), float(np.log(1.0 / dt))


def gain_logit(gain: float, dt: float) -> float:
    """The parameter ``z`` of :func:`learned_gain` that gives ``gain`` [1/s]: a learned gain's
    starting point.

    Raises:
        ConfigurationError: Unless ``LEARNED_GAIN_LOW < gain < 1 / dt`` (the ends are at infinity).
    """
    gain = check_gain(gain, dt)
    if not LEARNED_GAIN_LOW < gain < 1.0 / dt:
        raise ConfigurationError(
            f"a learned observer_gain starts inside ({LEARNED_GAIN_LOW:g}, 1/dt = {1.0 / dt:g}) [1/s] "
            f"for a control period of {dt} s, got {gain:g}"
        )
    low, high = _log_range(dt)
    share = (np.log(gain) - low) / (high - low)
    return float(np.log(share / (1.0 - share)))


@dataclass
class ObserverState:
    """What the observer carries from one control step to the next.

    Attributes:
        r: The residual: the estimated missing torque ``d`` (nv,) [N.m].
        mass: ``M + D dt`` of the previous step (nv, nv), full.
        s: The previous step's momentum balance ``s`` (nv,).
        started: Whether a command has been recorded (before the first, ``r`` stays 0).
    """

    r: np.ndarray
    mass: np.ndarray
    s: np.ndarray
    started: bool = False

    @classmethod
    def zero(cls, nv: int) -> ObserverState:
        """The state before the first command."""
        return cls(np.zeros(nv), np.zeros((nv, nv)), np.zeros(nv))

    def as_vector(self) -> np.ndarray:
        """``[r, M (row-major), s, started]`` (nv + nv^2 + nv + 1,): the compiled step's layout."""
        return np.concatenate([self.r, self.mass.ravel(), self.s, [float(self.started)]])


class MomentumObserver:
    """The numeric form: estimate ``d`` at each state, feed it forward, record the command.

    Args:
        gain: ``K`` [1/s], ``0 < K dt <= 1`` (checked at :meth:`reset`).
        friction: The joint friction the model states, ``D`` (nv,) [N.m.s/rad] (none by default).
    """

    def __init__(self, gain: float, friction: np.ndarray | None = None) -> None:
        self.gain = float(gain)
        self.friction = friction
        self.state = ObserverState.zero(0)
        self.dt = 0.0
        self.effort = np.zeros(0)

    def reset(self, nv: int, dt: float, effort: np.ndarray) -> None:
        """Start a rollout: ``r = 0``, nothing recorded.

        Raises:
            ConfigurationError: On a gain outside ``(0, 1/dt]``.
        """
        check_gain(self.gain, dt)
        self.state, self.dt, self.effort = ObserverState.zero(nv), float(dt), np.asarray(effort, float)

    def compensate(self, kin: Any, u: np.ndarray) -> np.ndarray:
        """The torque to send for the controller's ``u`` at ``kin``'s state: ``clip(u - r_k)``,
        ``r_k`` updated from the previous step's record; the sent torque is then recorded."""
        state = self.state
        if state.started:
            state.r = residual(state.r, state.mass, state.s, kin.qd, self.gain, self.dt)
        sent = np.clip(u - state.r, -self.effort, self.effort)
        state.s = balance(kin.inertia, kin.qd, sent, kin.bias, self.dt)
        state.mass = kin.inertia.copy()
        if self.friction is not None:  # the stated friction, implicit in the step: M + D dt
            state.mass[np.diag_indices_from(state.mass)] += self.dt * self.friction
        state.started = True
        return np.asarray(sent)


def symbolic_compensate(
    x: ca.SX,
    u: ca.SX,
    mass: ca.SX,
    qd: ca.SX,
    bias: ca.SX,
    gain: ca.SX,
    dt: float,
    effort: np.ndarray,
    friction: ca.SX | None = None,
) -> tuple[ca.SX, ca.SX]:
    """The CasADi form of :meth:`MomentumObserver.compensate`: ``x`` is the observer's state as
    :meth:`ObserverState.as_vector` lays it out, ``friction`` the stated ``D`` (nv,); returns
    ``(sent torque, next state)``."""
    nv = u.shape[0]
    r, mass_prev = x[:nv], ca.reshape(x[nv : nv + nv * nv], nv, nv).T  # row-major
    s_prev, started = x[nv + nv * nv : 2 * nv + nv * nv], x[2 * nv + nv * nv]
    r = ca.if_else(started > 0.5, residual(r, mass_prev, s_prev, qd, gain, dt), r)
    finite = np.where(np.isfinite(effort), effort, 1e300)
    sent = ca.fmin(ca.fmax(u - r, -finite), finite)
    s = balance(mass, qd, sent, bias, dt)
    if friction is not None:  # the stated friction, implicit in the step: M + D dt
        mass = mass + dt * ca.diag(friction)
    return sent, ca.vertcat(r, ca.reshape(mass.T, nv * nv, 1), s, 1.0)
