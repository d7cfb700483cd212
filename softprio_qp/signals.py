"""Ctrl-C and SIGTERM held while a block runs, then delivered or dropped.

Two places need it: a compiled evaluation (SWIG turns an exception raised inside a CasADi call
into an unrelated error, so a signal is held and delivered between two calls) and the end of a
learning run (once the run is ending with what it found, a further interrupt must not lose the
result being written). Only the main thread receives signals; elsewhere it does nothing.
"""

from __future__ import annotations

import os
import signal
import threading
from typing import Any

#: Held: Ctrl-C, SIGTERM and SIGHUP (a closed terminal or a dropped ssh session ends a run like
#: SIGTERM: with the best result written).
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class HeldSignals:
    """Holds Ctrl-C and SIGTERM from :meth:`arm` (or from entering the block) to its end.

    Args:
        deliver: Deliver a held signal at :meth:`check` and at the end of the block, through the
            handler that was in place (``KeyboardInterrupt`` for Ctrl-C, the command line's for
            SIGTERM, the default action otherwise); ``False`` drops it.
        armed: Hold from entering the block; ``False`` waits for :meth:`arm`.
    """

    def __init__(self, deliver: bool = True, armed: bool = True) -> None:
        self.deliver = deliver
        self.armed = armed
        self.pending: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> HeldSignals:
        if self.armed:
            self.arm()
        return self

    def arm(self) -> None:
        """Start holding (once; a no-op outside the main thread)."""
        if self._previous or threading.current_thread() is not threading.main_thread():
            return
        self._previous = {signum: signal.signal(signum, self._hold) for signum in SIGNALS}

    def _hold(self, signum: int, frame: Any) -> None:
        if self.pending is None:
            self.pending = signum

    def check(self) -> None:
        """Deliver (or drop) a signal held so far."""
        signum, self.pending = self.pending, None
        if signum is None or not self.deliver:
            return
        handler = self._previous.get(signum, signal.SIG_DFL)
        if handler == signal.SIG_IGN:
            return  # the process ignores it
        if callable(handler):
            handler(signum, None)  # raises (KeyboardInterrupt, the CLI's Terminated, ...)
        if signum in (signal.SIGTERM, signal.SIGHUP):  # the default action: end the process
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        raise KeyboardInterrupt

    def __exit__(self, *exc: object) -> None:
        previous = self._previous
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        try:
            self.check()  # through the handlers now back in place
        finally:
            self._previous = {}


#: prctl's request that the kernel signal this process when its parent dies (Linux).
_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Ask the kernel to kill this process when its parent dies (``kill -9`` included): the
    ``preexec_fn`` of every child the package starts (compilers, the export's harness). Linux's
    ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; elsewhere nothing (the child then outlives a killed
    parent, as any child does)."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return
