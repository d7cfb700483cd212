"""Whether a part of a scenario has a symbolic form: the one check every kind of part uses."""

from __future__ import annotations

from collections.abc import Sequence


def missing_symbolic(part: object, base: type, methods: Sequence[str], label: str) -> str | None:
    """Why ``part`` cannot be compiled: the first of ``methods`` its class leaves to ``base``
    (whose version only raises), named in a sentence about ``label``; ``None`` when none is."""
    for method in methods:
        if getattr(type(part), method) is getattr(base, method):
            return f"{label} has no {method.replace('_', ' ')}"
    return None
