"""``softprio bench SUITE --scheduler ADDRESS``: a suite's restarts on a Dask cluster of 1 and 2
workers, against the local process pool of 1 and 2 workers (this 2-core machine).

Each restart is one learning run (one Dask task, on the compiled backend with one thread per
worker); the cluster is a ``LocalCluster`` on loopback, started before the timing. Printed: wall
time of each bench, the 2-vs-1 ratios, and whether every run's fitness equals the local serial
bench's (``--no-replay``: the pybullet replays are not what is measured).

    python benchmarks/dask_bench.py [--suite paper-kuka] [--restarts 4] [--generations 40]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
import time
from pathlib import Path

from softprio_qp.cli import main as softprio


def bench(suite: str, restarts: int, generations: int, extra: list[str]) -> tuple[float, list[float]]:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            argv = ["bench", suite, "--restarts", str(restarts), "--generations", str(generations), "--out", out]
            argv += ["--no-replay", "--quiet", *extra]
            code = softprio(argv)
        wall = time.perf_counter() - start
        assert code == 0, code
        files = sorted(Path(out).glob("*/seed*/result.json"))
        fitness = [json.loads(f.read_text())["fitness"] for f in files]
    assert fitness, "no run results written"
    return wall, fitness


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="paper-kuka")
    parser.add_argument("--restarts", type=int, default=4)
    parser.add_argument("--generations", type=int, default=40)
    args = parser.parse_args()
    from distributed import LocalCluster

    walls = {}
    reference = None
    for workers in (1, 2):
        wall, fitness = bench(args.suite, args.restarts, args.generations, ["--workers", str(workers)])
        reference = fitness if reference is None else reference
        walls[("local", workers)] = wall
        print(f"local pool, {workers} worker(s): {wall:.1f} s, same fitness: {fitness == reference}", flush=True)
    for workers in (1, 2):
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            address = ["--scheduler", cluster.scheduler_address]
            wall, fitness = bench(args.suite, args.restarts, args.generations, address)
        walls[("dask", workers)] = wall
        print(f"dask scheduler, {workers} worker(s): {wall:.1f} s, same fitness: {fitness == reference}", flush=True)
    for kind in ("local", "dask"):
        print(f"{kind}: 2 workers / 1 worker speed-up {walls[(kind, 1)] / walls[(kind, 2)]:.2f}x")


if __name__ == "__main__":
    main()
