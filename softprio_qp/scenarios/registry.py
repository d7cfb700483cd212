"""The registry of scenarios by name."""

from __future__ import annotations

from ..registry import Registry
from .base import Scenario

REGISTRY: Registry[Scenario] = Registry("scenario", "softprio_qp.scenarios")
register = REGISTRY.register


def make(name: str) -> Scenario:
    """Build the scenario registered as ``name``.

    Raises:
        UnknownNameError: Listing the registered scenarios.
    """
    return REGISTRY.make(name)


def names() -> list[str]:
    """Names of the registered scenarios."""
    return REGISTRY.names()
