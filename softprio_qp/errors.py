"""Exceptions of softprio_qp: one root, subclasses that also inherit the builtin that fits."""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


class SoftPrioError(Exception):
    """Root of every error raised on purpose by softprio_qp."""


class UnknownNameError(KeyError, SoftPrioError):
    """A name (robot, scenario, controller, optimiser, frame, ...) that is not known.

    Attributes:
        kind: What was looked up, e.g. ``"frame"``.
        name: The name that was asked for.
        choices: The valid names.
    """

    def __init__(self, kind: str, name: str, choices: Iterable[str], max_listed: int | None = None) -> None:
        self.kind = kind
        self.name = name
        self.choices = sorted(choices)
        close = difflib.get_close_matches(str(name), self.choices, n=3, cutoff=0.5)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        listing = ", ".join(self.choices) if self.choices else "(none)"
        if max_listed is not None and len(self.choices) > max_listed:
            listing = f"{len(self.choices)} names, e.g. {', '.join(self.choices[:max_listed])}, ..."
        super().__init__(f"unknown {kind} {name!r}.{hint} Valid {kind}s: {listing}")

    def __str__(self) -> str:  # KeyError would otherwise print the repr of the message
        return str(self.args[0])


class InvalidParametersError(ValueError, SoftPrioError):
    """A priority parameter vector of the wrong size or with non-finite values."""


class ShapeError(ValueError, SoftPrioError):
    """An array (target, gain, state) whose shape does not fit the robot or the task."""


class ConfigurationError(ValueError, SoftPrioError):
    """An option or a combination of options that is not allowed."""


class SimulationDiverged(SoftPrioError):
    """The simulated state became non-finite or ran away.

    Attributes:
        step: The control step at which divergence was detected.
    """

    def __init__(self, message: str, step: int) -> None:
        super().__init__(message)
        self.step = step


class Fall(SimulationDiverged):
    """A contact could not hold: the robot falls (a contact's own condition failed).

    Attributes:
        contact: The contact's name (its frame).
        condition: Which condition failed: ``"normal force"``, ``"friction"``,
            ``"centre of pressure"`` or ``"yaw torque"``.
    """

    def __init__(self, contact: str, condition: str, detail: str, step: int) -> None:
        super().__init__(f"{contact}: {condition} ({detail})", step)
        self.contact = contact
        self.condition = condition


class UnknownChoiceError(UnknownNameError, ConfigurationError):
    """An option value that is not one of its choices (a backend, a metric, a QP solver, ...)."""


def check_choice(kind: str, value: str, choices: Iterable[str]) -> str:
    """``value`` when it is one of ``choices``, else an error listing them with close matches.

    Raises:
        UnknownChoiceError: Naming ``kind`` (a :class:`ConfigurationError` and an
            :class:`UnknownNameError`).
    """
    choices = list(choices)
    if value not in choices:
        raise UnknownChoiceError(kind, value, choices)
    return value


def check_flag(name: str, value: object) -> bool:
    """``value`` as a bool when it is one (``True``/``False``, NumPy's too), else an error: an
    option like ``adaptive="no"`` must not silently mean True.

    Raises:
        ConfigurationError: Naming the option.
    """
    import numpy as np

    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ConfigurationError(f"{name} must be true or false, got {value!r}")


class MissingFileError(ConfigurationError, FileNotFoundError):
    """A file the user named is not there (a URDF, a mesh folder)."""


def check_number(
    name: str,
    value: object,
    low: float = float("-inf"),
    high: float = float("inf"),
    *,
    low_open: bool = False,
    whole: bool = False,
) -> float:
    """``value`` as a float if it is a number (not a bool, not text) in the range ``[low, high]``
    (``(low, high]`` with ``low_open``; a whole number with ``whole``); else a
    :class:`ConfigurationError` that names the option, the value and the range. One check for an
    option, whatever route it comes in by (a flag, ``--option``, a file, the Python API).

    Raises:
        ConfigurationError: Naming ``name``, the value and the range allowed.
    """
    import numbers

    bracket = "(" if low_open else "["
    allowed = f"{'a whole number' if whole else 'a number'} in {bracket}{low:g}, {high:g}]"
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    number = float(value) if isinstance(value, numbers.Real) and ok else float("nan")
    inside = (number > low if low_open else number >= low) and number <= high and number == number
    if not ok or not inside or (whole and number != int(number)) or abs(number) == float("inf"):
        raise ConfigurationError(f"{name} must be {allowed}, got {value!r}")
    return number


def float_array(value: object, what: str) -> np.ndarray:
    """``value`` as a NumPy float array, or a :class:`ShapeError` naming ``what`` (text, a
    mapping, a ragged list: anything NumPy cannot read as numbers)."""
    import numpy as np

    if isinstance(value, (str, bytes, dict)):
        raise ShapeError(f"{what} must be numbers, got {value!r}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ShapeError(f"{what} must be numbers, got {value!r}") from None
