"""Optimisers by name: the registered ones and the ``nevergrad:<Name>`` family."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import ConfigurationError
from .base import REGISTRY, Method, Start
from .nevergrad import Nevergrad, check_name

NEVERGRAD_PREFIX = "nevergrad:"


def resolve(name: str) -> Callable[..., Method]:
    """The factory of optimiser ``name`` (a registered name or ``nevergrad:<Name>``).

    Raises:
        UnknownNameError: Listing the registered optimisers, or close nevergrad names.
    """
    if name.startswith(NEVERGRAD_PREFIX):
        ng_name = name[len(NEVERGRAD_PREFIX) :]
        check_name(ng_name)

        def factory(start: Start, **options: Any) -> Method:
            return Nevergrad(ng_name, start, **options)

        return factory
    return REGISTRY.get(name)


def build(name: str, start: Start, options: dict[str, Any]) -> Method:
    """The optimiser ``name`` from a :class:`Start` and its options; an option it does not take
    is refused, listing those it does.

    Raises:
        UnknownNameError: Listing the valid names.
        ConfigurationError: For an option the optimiser has not got.
    """
    factory = resolve(name)
    check_options(name, factory, options)
    return factory(start, **options)


def check_options(name: str, factory: Callable[..., Method], options: dict[str, Any]) -> None:
    """Refuse ``options`` an optimiser's constructor does not name (one that passes further
    options on, to pycma or SciPy, checks those itself)."""
    parameters = inspect.signature(factory).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return
    own = [n for n, p in parameters.items() if n != "start" and p.kind is not inspect.Parameter.VAR_POSITIONAL]
    unknown = sorted(set(options) - set(own))
    if unknown:
        raise ConfigurationError(
            f"optimizer {name!r} has no option {', '.join(map(repr, unknown))}; its options: {', '.join(own) or 'none'}"
        )


def make(
    name: str,
    x0: Any,
    sigma0: float,
    seed: int,
    popsize: int | None = None,
    budget: int | None = None,
    constraints: Sequence[str] = (),
    **options: Any,
) -> Method:
    """Build the optimiser ``name`` (a registered name or ``nevergrad:<Name>``) from the fields
    of a :class:`~softprio_qp.optimizers.base.Start` and its own options.

    Raises:
        UnknownNameError: Listing the valid names.
    """
    start = Start(np.asarray(x0, dtype=float), float(sigma0), int(seed), popsize, budget, tuple(constraints))
    return build(name, start, options)


def names() -> list[str]:
    """Names of the registered optimisers, and the ``nevergrad:<Name>`` family."""
    return [*REGISTRY.names(), f"{NEVERGRAD_PREFIX}<Name>"]
