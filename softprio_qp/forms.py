"""The two forms of one definition: whether a part has a symbolic form, and whether a value is
a symbolic one — the checks every part uses, written once."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca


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
