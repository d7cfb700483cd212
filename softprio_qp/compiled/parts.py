"""The compiled engine's bookkeeping: the state layout, the parameter vector, Ctrl-C in CasADi.

No formula lives here: the layout names the accumulators the engine folds the parts' margins
and the fitness into; :func:`first_index` keeps the first step at which something happened.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..constraints import BIG, CONSTRAINTS


class Layout:
    """Names and slices of the flat state ``[theta, qd, accumulators]`` and parameter vector."""

    def __init__(self, nv: int, fitness_accumulators: Sequence[str]) -> None:
        names = [f"fitness-{a}" for a in fitness_accumulators]
        for c in CONSTRAINTS:
            names += [f"margin-{c}", f"first-{c}", f"penalty-{c}"]
        names += ["first-qp-failed", "first-diverged"]
        self.names = names
        self.nv = nv
        self.index = {name: 2 * nv + i for i, name in enumerate(names)}
        self.n_x = 2 * nv + len(names)
        self.n_fitness = len(fitness_accumulators)

    def initial(self, fitness_initial: np.ndarray) -> np.ndarray:
        acc = np.zeros(len(self.names))
        acc[: self.n_fitness] = fitness_initial
        for c in CONSTRAINTS:
            acc[self.index[f"margin-{c}"] - 2 * self.nv] = BIG
        for name in self.names:
            if name.startswith("first-"):
                acc[self.index[name] - 2 * self.nv] = -1.0
        return acc


class Packer:
    """Slices of one flat parameter symbol, with their values."""

    def __init__(self) -> None:
        self.values: list[np.ndarray] = []
        self.size = 0
        self.symbol = ca.SX.sym("p", 0)
        self._parts: list[tuple[int, int]] = []

    def add(self, value: np.ndarray | float) -> tuple[int, int]:
        value = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
        part = (self.size, self.size + value.size)
        self.size += value.size
        self.values.append(value)
        return part

    def finish(self) -> tuple[ca.SX, np.ndarray]:
        self.symbol = ca.SX.sym("p", self.size)
        return self.symbol, (np.concatenate(self.values) if self.values else np.zeros(0))


class DeferredInterrupt:
    """Holds a Ctrl-C or SIGTERM that arrives while CasADi runs (SWIG would turn the exception
    into an unrelated error mid-conversion) and delivers it at the next :meth:`check`, between
    two calls, through the handler that was in place (``KeyboardInterrupt`` for Ctrl-C, the
    command line's for SIGTERM). Only the main thread receives signals; elsewhere it does
    nothing."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.pending: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = {signum: signal.signal(signum, self._hold) for signum in self.SIGNALS}
        return self

    def _hold(self, signum: int, frame: Any) -> None:
        if self.pending is None:
            self.pending = signum

    def check(self) -> None:
        signum, self.pending = self.pending, None
        if signum is None:
            return
        handler = self._previous.get(signum, signal.SIG_DFL)
        if handler == signal.SIG_IGN:
            return  # the process ignores it
        if callable(handler):
            handler(signum, None)  # raises (KeyboardInterrupt, the CLI's Terminated, ...)
        if signum == signal.SIGTERM:  # the default action: end the process
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        raise KeyboardInterrupt

    def __exit__(self, *exc: object) -> None:
        previous, self._previous = self._previous, {}
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        self._previous = previous  # check() still delivers through them
        try:
            self.check()
        finally:
            self._previous = {}


def call(fn: ca.Function, *args: Any) -> np.ndarray:
    """``fn(*args)`` as a float array."""
    return np.asarray(fn(*args), dtype=float)


def first_index(previous: ca.SX, happened: ca.SX, index: ca.SX) -> ca.SX:
    return ca.if_else(previous < 0, ca.if_else(happened, index, -1), previous)
