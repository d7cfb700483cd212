"""Optimisers by name: the registered ones and the ``nevergrad:<Name>`` family."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .base import REGISTRY, Optimizer
from .nevergrad import Nevergrad, check_name

NEVERGRAD_PREFIX = "nevergrad:"


def resolve(name: str) -> Callable[..., Optimizer]:
    """The factory of optimiser ``name`` (a registered name or ``nevergrad:<Name>``).

    Raises:
        UnknownNameError: Listing the registered optimisers, or close nevergrad names.
    """
    if name.startswith(NEVERGRAD_PREFIX):
        ng_name = name[len(NEVERGRAD_PREFIX) :]
        check_name(ng_name)

        def factory(**options: Any) -> Optimizer:
            return Nevergrad(ng_name, **options)

        return factory
    return REGISTRY.get(name)


def make(name: str, **options: Any) -> Optimizer:
    """Build the optimiser ``name`` (a registered name or ``nevergrad:<Name>``).

    Raises:
        UnknownNameError: Listing the valid names.
    """
    return resolve(name)(**options)


def names() -> list[str]:
    """Names of the registered optimisers, and the ``nevergrad:<Name>`` family."""
    return [*REGISTRY.names(), f"{NEVERGRAD_PREFIX}<Name>"]
