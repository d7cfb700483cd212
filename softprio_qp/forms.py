"""The two forms of one definition: whether a part has a symbolic form, and whether a value is
a symbolic one — the checks every part uses, written once."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, overload

import casadi as ca
import numpy as np


def is_symbolic(*values: Any) -> bool:
    """Whether any of ``values`` is a CasADi expression (``SX`` or ``MX``): the symbolic form of
    a definition written once for both forms takes this branch; a number, a NumPy array or a
    numeric ``DM`` takes the numeric one."""
    return any(isinstance(v, (ca.SX, ca.MX)) for v in values)


def is_casadi(*values: Any) -> bool:
    """Whether any of ``values`` is a CasADi matrix, numeric ``DM`` included (for code whose
    CasADi branch also serves constant matrices, e.g. a task's constant symbolic Jacobian)."""
    return any(isinstance(v, (ca.SX, ca.MX, ca.DM)) for v in values)


def missing_symbolic(part: object, base: type, methods: Sequence[str], label: str) -> str | None:
    """Why ``part`` cannot be compiled: the first of ``methods`` its class leaves to ``base``
    (whose version only raises), named in a sentence about ``label``; ``None`` when none is."""
    for method in methods:
        if getattr(type(part), method) is getattr(base, method):
            return f"{label} has no {method.replace('_', ' ')}"
    return None


# -- arithmetic written once for both forms -------------------------------------------------------
@overload
def dot(a: np.ndarray, b: np.ndarray) -> float: ...
@overload
def dot(a: ca.SX, b: ca.SX) -> ca.SX: ...
def dot(a: Any, b: Any) -> Any:
    """The scalar product of two vectors, in their form."""
    return ca.dot(a, b) if is_symbolic(a, b) else float(a @ b)


@overload
def sqrt(x: float) -> float: ...
@overload
def sqrt(x: ca.SX) -> ca.SX: ...
def sqrt(x: Any) -> Any:
    """The square root, in the form of ``x``."""
    return ca.sqrt(x) if is_symbolic(x) else float(np.sqrt(x))


@overload
def fmax(x: float | np.ndarray, y: float) -> np.ndarray: ...
@overload
def fmax(x: ca.SX, y: float) -> ca.SX: ...
def fmax(x: Any, y: Any) -> Any:
    """The larger of ``x`` and ``y`` entry by entry, as an array (numeric) or an expression."""
    return ca.fmax(x, y) if is_symbolic(x, y) else np.atleast_1d(np.maximum(x, y)).astype(float)


@overload
def stack(*parts: np.ndarray) -> np.ndarray: ...
@overload
def stack(*parts: ca.SX) -> ca.SX: ...
def stack(*parts: Any) -> Any:
    """Vectors one after another (a column), in their form."""
    return ca.vertcat(*parts) if is_symbolic(*parts) else np.concatenate(parts)


@overload
def row(vector: np.ndarray, matrix: np.ndarray) -> np.ndarray: ...
@overload
def row(vector: ca.SX, matrix: ca.SX) -> ca.SX: ...
def row(vector: Any, matrix: Any) -> Any:
    """``vector^T matrix`` as one row (1, n), in their form."""
    return vector.T @ matrix if is_symbolic(vector, matrix) else (vector @ matrix)[None, :]
