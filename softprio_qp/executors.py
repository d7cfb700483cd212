"""Where candidates are evaluated: spawn process pools, Dask clusters, a user's executor.

Every executor is a :class:`concurrent.futures.Executor`; Dask's ``Client.get_executor()``
fits as it is. Worker processes ignore Ctrl-C (the parent stops the run and keeps the best
result), run their BLAS / OpenMP on one thread, and end when their parent does (even a parent
killed with SIGKILL).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import re
import signal
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any

from .errors import ConfigurationError, check_choice, check_number

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """Processes spawned inside start their BLAS / OpenMP with one thread (unless the user set
    the variables); the parent's environment is restored after."""
    saved = {name: os.environ.get(name) for name in _THREAD_VARIABLES}
    for name, value in saved.items():
        if value is None:
            os.environ[name] = "1"
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity, e.g. under ``taskset`` or a pinned
    pool worker), else the machine's."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def _one_core(counter: Any) -> None:
    """Pool initializer: pin this worker to a core of its own (the k-th worker to the k-th of
    the parent's cores, round robin), and leave Ctrl-C to the parent."""
    _init_worker()
    with counter.get_lock():
        k = counter.value
        counter.value += 1
    with contextlib.suppress(AttributeError, OSError):
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[k % len(cores)]})


def one_core_pool(workers: int) -> ProcessPoolExecutor:
    """A spawn pool of ``workers`` processes each pinned to one core: a learning run per worker,
    its compiled population map on that core alone (no two runs' threads compete)."""
    counter = multiprocessing.get_context("spawn").Value("i", 0)
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_one_core, initargs=(counter,)
    )


#: The most workers a run asks for (processes or threads).
MAX_WORKERS = 1024


def check_workers(workers: object) -> int:
    """``workers`` as a whole number in ``1 .. MAX_WORKERS`` (one check, whatever the route).

    Raises:
        ConfigurationError: Naming the value and the range.
    """
    return int(check_number("workers", workers, 1, MAX_WORKERS, whole=True))


#: How often a pool worker looks whether its parent is still there [s].
PARENT_POLL_S = 0.5


def _init_worker() -> None:
    # Ctrl-C is the parent's business: it stops the run and keeps the best result so far.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _end_with_parent(os.getppid())


def _end_with_parent(parent: int) -> None:
    """Watch the parent from a daemon thread and end this process once it is gone (a killed
    parent's spawn workers would otherwise live on, asleep, holding their memory): the worker
    is then adopted by another process, and its parent id changes."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="softprio-parent-watch", daemon=True).start()


def spawn_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes started by ``spawn`` (pybullet and forked Pinocchio data
    do not survive a fork) that ignore Ctrl-C."""
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker
    )


#: How long to wait for a Dask scheduler to answer [s].
SCHEDULER_TIMEOUT_S = 5.0


def dask_executor(scheduler: str | None = None, workers: int = 2) -> tuple[Executor, Any]:
    """A ``concurrent.futures`` executor on a Dask cluster.

    Args:
        scheduler: Address of a running scheduler (``tcp://host:8786``); ``None`` starts a
            ``LocalCluster`` of ``workers`` single-threaded worker processes on loopback.
        workers: Workers of the local cluster.

    Returns:
        ``(executor, client)``; close the client when done.

    Raises:
        ConfigurationError: If ``distributed`` is not installed (``pip install softprio_qp[dask]``).
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - depends on the environment
        raise ConfigurationError("the dask executor needs 'distributed': pip install 'softprio_qp[dask]'") from None
    if scheduler is None:
        cluster = LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=":0",  # any free port: the default 8787 warns when another cluster holds it
        )
        client = Client(cluster)  # type: ignore[no-untyped-call]
    else:
        check_scheduler_address(scheduler)
        try:  # fail fast on an address nobody answers at (distributed waits 30 s by default)
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)  # type: ignore[no-untyped-call]
        except (OSError, TimeoutError) as exc:
            raise ConfigurationError(
                f"no Dask scheduler answered at {scheduler} within {SCHEDULER_TIMEOUT_S:g} s: {exc}"
            ) from None
    return client.get_executor(), client  # type: ignore[no-untyped-call]


def resolve_executor(executor: Any, workers: int, scheduler: str | None) -> tuple[Any, Any]:
    """``(concurrent.futures executor or None, thing to close or None)`` for a learning run.

    ``None``, ``"serial"`` and ``"process"`` leave the choice to the evaluator (a process pool
    when ``workers > 1``); ``"dask"`` connects to ``scheduler`` (or starts a local cluster); an
    ``Executor`` is used as it is.
    """
    if scheduler is not None and executor != "dask":
        raise ConfigurationError("a scheduler address applies only to executor 'dask' (--executor dask)")
    if executor is None or executor in ("serial", "process"):
        if executor == "serial" and workers > 1:
            raise ConfigurationError("executor 'serial' takes workers=1")
        return None, None
    if executor == "dask":  # which checks the scheduler's address
        return dask_executor(scheduler, workers=max(workers, 1))
    if isinstance(executor, str):
        check_choice("executor", executor, ("serial", "process", "dask"))
    if not isinstance(executor, Executor):
        raise ConfigurationError(
            f"executor must be 'serial', 'process', 'dask' or a concurrent.futures.Executor, got {executor!r}"
        )
    return executor, None


#: What a scheduler address looks like: ``tcp://host:port`` (or ``tls://``, ``inproc://``...).
SCHEDULER_ADDRESS = re.compile(r"(tcp|tls|ucx|inproc|ws|wss)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)(:\d{1,5})?/?")


def check_scheduler_address(address: str) -> None:
    """Refuse a scheduler address that is not ``scheme://host[:port]`` (Dask would raise an
    unrelated error, or read a file path as a scheduler file)."""
    if not isinstance(address, str) or not SCHEDULER_ADDRESS.fullmatch(address):
        raise ConfigurationError(
            f"{address!r} is not a Dask scheduler address: expected scheme://host:port, e.g. tcp://127.0.0.1:8786"
        )
