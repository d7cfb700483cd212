"""Weight functions: parameters ``theta`` to priority profiles ``alpha(t)`` (paper eq. 9).

A ``Priorities`` object maps a flat parameter vector to an array of profiles over the whole
time grid at once, ``profile(theta, times) -> (len(times), n_profiles)``, computed once per
rollout and then indexed per step. The symbolic form gives the profile values of one step
from the parameters and that step's row of ``step_data(times)`` (the normalised basis for RBF),
which the compiled engine feeds per step.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, cast

import casadi as ca
import numpy as np
from scipy.special import expit

from .errors import ConfigurationError, InvalidParametersError, float_array
from .forms import missing_symbolic


class Priorities(ABC):
    """Base class: ``n_profiles`` weight functions with ``n_params`` parameters in all."""

    n_profiles: int

    @property
    @abstractmethod
    def n_params(self) -> int:
        """Length of the parameter vector."""

    @abstractmethod
    def _profile(self, theta: np.ndarray, times: np.ndarray) -> np.ndarray: ...

    def check(self, theta: np.ndarray) -> np.ndarray:
        """``theta`` as a float vector of ``n_params`` finite entries.

        Raises:
            InvalidParametersError: On a wrong size or a non-finite entry.
        """
        theta = float_array(theta, "priority parameters")
        if theta.ndim != 1 or theta.size != self.n_params:
            raise InvalidParametersError(
                f"priority parameters must be a vector of {self.n_params} values "
                f"({self.describe()}), got shape {theta.shape}"
            )
        if not np.all(np.isfinite(theta)):
            bad = np.flatnonzero(~np.isfinite(theta)).tolist()
            raise InvalidParametersError(f"priority parameters must be finite; entries {bad} are not")
        return theta

    def profile(self, theta: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Priorities over ``times``, shape (len(times), n_profiles), each in [0, 1]."""
        return self._profile(self.check(theta), np.asarray(times, dtype=float))

    def describe(self) -> str:
        """One line saying how the parameters are laid out."""
        return f"{self.n_profiles} profiles"

    def step_data(self, times: np.ndarray) -> np.ndarray:
        """What the symbolic form reads per step, shape (len(times), k)."""
        return np.zeros((len(times), 0))

    def symbolic_profile(self, theta: Any, data: Any) -> Any:
        """Priority values (n_profiles,) of one step as a CasADi expression of the parameters
        ``theta`` and the step's row of :meth:`step_data`."""
        raise NotImplementedError(f"{type(self).__name__} has no symbolic form")

    def symbolic_form(self) -> str | None:
        """Why these priorities cannot be compiled (``None`` when they can)."""
        return missing_symbolic(self, Priorities, ["symbolic_profile"], type(self).__name__)


class RBFPriorities(Priorities):
    """Normalised Gaussian radial basis functions through a sigmoid (paper eq. 9).

    ``alpha_i(t) = S( sum_k pi_ik psi_k(t) / sum_k psi_k(t) )``,
    ``psi_k(t) = exp(-1/2 ((t - mu_k) / sigma)^2)``, ``S`` the logistic function. The
    parameter vector is ``pi`` row by row: ``theta = [pi_11 .. pi_1nr, pi_21 ..]``.

    Args:
        n_profiles: Number of weight functions (one per task for the UF controller).
        n_basis: Basis functions per profile (``n_r``).
        horizon: Duration the centres are spread over, ``mu_k = k T / (n_r - 1)`` [s].
        width: Standard deviation ``sigma`` of every basis function [s]; by default the
            spacing of the centres, which gives smooth profiles that can still change
            within one spacing.
    """

    def __init__(self, n_profiles: int, n_basis: int, horizon: float, width: float | None = None) -> None:
        if n_profiles < 1 or n_basis < 1:
            raise ConfigurationError(f"need n_profiles >= 1 and n_basis >= 1, got {n_profiles}, {n_basis}")
        if not (np.isfinite(horizon) and horizon > 0.0):
            raise ConfigurationError(f"horizon must be a positive time [s], got {horizon}")
        self.n_profiles = int(n_profiles)
        self.n_basis = int(n_basis)
        self.horizon = float(horizon)
        self.centres = np.linspace(0.0, self.horizon, self.n_basis)
        spacing = self.horizon / max(self.n_basis - 1, 1)
        self.width = float(width) if width is not None else spacing
        if not (self.width > 0.0):
            raise ConfigurationError(f"width must be positive [s], got {width}")

    @property
    def n_params(self) -> int:
        return self.n_profiles * self.n_basis

    def basis(self, times: np.ndarray) -> np.ndarray:
        """Normalised basis ``psi_k(t) / sum_j psi_j(t)``, shape (len(times), n_basis)."""
        z = (np.asarray(times, dtype=float)[:, None] - self.centres[None, :]) / self.width
        log_psi = -0.5 * z**2
        log_psi -= log_psi.max(axis=1, keepdims=True)  # same ratios, no underflow far out
        psi = np.exp(log_psi)
        return cast("np.ndarray", psi / psi.sum(axis=1, keepdims=True))

    def _profile(self, theta: np.ndarray, times: np.ndarray) -> np.ndarray:
        weights = theta.reshape(self.n_profiles, self.n_basis)
        return cast("np.ndarray", expit(self.basis(times) @ weights.T))  # eq. 9

    def step_data(self, times: np.ndarray) -> np.ndarray:
        return self.basis(times)

    def symbolic_profile(self, theta: Any, data: Any) -> Any:
        weights = ca.reshape(theta, self.n_basis, self.n_profiles).T  # row i: weights of profile i
        return 1 / (1 + ca.exp(-(weights @ data)))  # eq. 9

    def describe(self) -> str:
        return f"{self.n_profiles} profiles x {self.n_basis} RBF weights, row by row"


class ConstantPriorities(Priorities):
    """One constant weight per profile, ``alpha_i = S(theta_i)``."""

    def __init__(self, n_profiles: int) -> None:
        if n_profiles < 1:
            raise ConfigurationError(f"need n_profiles >= 1, got {n_profiles}")
        self.n_profiles = int(n_profiles)

    @property
    def n_params(self) -> int:
        return self.n_profiles

    def _profile(self, theta: np.ndarray, times: np.ndarray) -> np.ndarray:
        return cast("np.ndarray", np.broadcast_to(expit(theta), (len(times), self.n_profiles)).copy())

    def symbolic_profile(self, theta: Any, data: Any) -> Any:
        return 1 / (1 + ca.exp(-theta))

    def describe(self) -> str:
        return f"{self.n_profiles} constant weights through the logistic function"


class WithLearned(Priorities):
    """A priority family, and after its parameters more that the controller reads (a learned
    observer gain): one candidate vector holds both, so that one optimiser learns them together.

    Args:
        inner: The priority family (its parameters come first).
        labels: What each trailing parameter is, for messages.
    """

    def __init__(self, inner: Priorities, labels: tuple[str, ...]) -> None:
        if isinstance(inner, WithLearned) or not labels:
            raise ConfigurationError("WithLearned takes a priority family and at least one label")
        self.inner, self.labels = inner, tuple(labels)
        self.n_profiles = inner.n_profiles

    @property
    def n_params(self) -> int:
        return self.inner.n_params + len(self.labels)

    def learned_part(self, theta: Any) -> Any:
        """The trailing parameters of ``theta`` (either form)."""
        return theta[self.inner.n_params :]

    def _profile(self, theta: np.ndarray, times: np.ndarray) -> np.ndarray:
        return self.inner._profile(theta[: self.inner.n_params], times)

    def step_data(self, times: np.ndarray) -> np.ndarray:
        return self.inner.step_data(times)

    def symbolic_profile(self, theta: Any, data: Any) -> Any:
        return self.inner.symbolic_profile(theta[: self.inner.n_params], data)

    def symbolic_form(self) -> str | None:
        return self.inner.symbolic_form()

    def describe(self) -> str:
        return f"{self.inner.describe()}, then {', '.join(self.labels)}"


def logit(alpha: np.ndarray | float) -> np.ndarray:
    """Inverse of the logistic function: the parameter giving priority ``alpha`` in (0, 1)."""
    alpha = np.clip(np.asarray(alpha, dtype=float), 1e-9, 1.0 - 1e-9)
    return cast("np.ndarray", np.log(alpha / (1.0 - alpha)))
