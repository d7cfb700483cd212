"""Optimisers by name: the registered ones and the ``nevergrad:<Name>`` family."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .base import REGISTRY, Optimizer, Start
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

        def factory(start: Start, **options: Any) -> Optimizer:
            return Nevergrad(ng_name, start, **options)

        return factory
    return REGISTRY.get(name)


def make(
    name: str,
    x0: Any,
    sigma0: float,
    seed: int,
    popsize: int | None = None,
    budget: int | None = None,
    constraints: Sequence[str] = (),
    **options: Any,
) -> Optimizer:
    """Build the optimiser ``name`` (a registered name or ``nevergrad:<Name>``) from the fields
    of a :class:`~softprio_qp.optimizers.base.Start` and its own options.

    Raises:
        UnknownNameError: Listing the valid names.
    """
    start = Start(np.asarray(x0, dtype=float), float(sigma0), int(seed), popsize, budget, tuple(constraints))
    return resolve(name)(start, **options)


def names() -> list[str]:
    """Names of the registered optimisers, and the ``nevergrad:<Name>`` family."""
    return [*REGISTRY.names(), f"{NEVERGRAD_PREFIX}<Name>"]
