"""The compiled backend on a Dask cluster: the same learning run on 1 and 2 local workers.

``learn(jaco-wall, executor="dask", workers=N)`` starts a LocalCluster of N worker processes on
loopback; each loads the compiled library once (this process compiled it first, into the
shared cache) and evaluates its share of every generation on one thread. Printed: wall time of
each run (cluster start included and excluded), the speed-up, and whether the parameters equal
the serial compiled run's.

    python benchmarks/dask_compiled.py [--generations 40]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import time

import numpy as np

from softprio_qp import learn, scenarios
from softprio_qp.executors import dask_executor
from softprio_qp.run_config import Execution


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=40)
    args = parser.parse_args()
    scenario = scenarios.make("jaco-wall")
    kwargs = dict(generations=args.generations, seed=0)
    with contextlib.redirect_stdout(io.StringIO()):
        serial = learn(scenario, **kwargs, execution=Execution(backend="casadi", workers=1))
    print(f"serial (threads of this process): {serial.wall_time_s:.1f} s, fitness {serial.fitness:.4f}")
    walls = {}
    for workers in (1, 2):
        start = time.perf_counter()
        executor, client = dask_executor(workers=workers)
        started = time.perf_counter() - start
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                run = learn(
                    scenario, **kwargs, execution=Execution(backend="casadi", workers=workers, executor=executor)
                )
        finally:
            client.close()
            if client.cluster is not None:
                client.cluster.close()
        walls[workers] = run.wall_time_s
        same = np.array_equal(run.params, serial.params)
        print(
            f"dask, {workers} worker(s): {run.wall_time_s:.1f} s learning (+ {started:.1f} s to start the cluster), "
            f"fitness {run.fitness:.4f}, same parameters as serial: {same}"
        )
    print(f"speed-up 2 workers / 1 worker: {walls[1] / walls[2]:.2f}x")


if __name__ == "__main__":
    main()
