"""The C export of learned jaco-wall runs: torque agreement and per-call cost, plain ``gcc -O2``.

For ``uf`` and ``uf-qp`` (DAQP, linked statically), learn jaco-wall (seed 0, 80 generations, the
README's run), export the controller (:func:`softprio_qp.export.export_c`), build it with plain
``-O2`` and run its harness: the largest torque difference to the run's ``rollout.npz`` over all
2000 logged states, and the cost of one call over 1e5 calls (median, mean, 99.9th percentile and
worst; the worst on a shared, non-real-time machine is the scheduler's, not the controller's).
The harness runs ``--repeats`` times: the medians are their median, the worst their worst.

    python benchmarks/export_c.py --json benchmarks/export_c.json
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
from pathlib import Path

import numpy as np

from softprio_qp import learn
from softprio_qp.export import export_c, run_harness
from softprio_qp.problem import Problem
from softprio_qp.run_config import Keep

CONTROLLERS = {"uf": None, "uf-qp": {"qp_solver": "daqp"}}


def measure(generations: int, repeats: int, calls: int, root: Path) -> dict[str, dict[str, float]]:
    """Per controller: the harness's figures over ``repeats`` runs."""
    out = {}
    for name, options in CONTROLLERS.items():
        run = root / f"jaco-wall-{name}"
        result = learn(
            Problem.of("jaco-wall", name, controller_options=options),
            generations=generations,
            seed=0,
            keep=Keep(out=run),
        )
        report = export_c(run, root / f"c-{name}", calls=calls)
        checks = [report.check] + [run_harness(report.folder, calls=calls) for _ in range(repeats - 1)]
        out[name] = {
            "fitness": float(result.fitness),
            "states": int(checks[0]["states"]),
            "max_abs_error_Nm": max(float(c["max_abs_error_Nm"]) for c in checks),
            "qp_failed": int(checks[0]["qp_failed"]),
            "calls": calls,
            "median_us": float(np.median([c["median_us"] for c in checks])),
            "mean_us": float(np.median([c["mean_us"] for c in checks])),
            "p999_us": float(np.median([c["p999_us"] for c in checks])),
            "max_us": max(float(c["max_us"]) for c in checks),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=80)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--calls", type=int, default=100_000)
    parser.add_argument("--json", default="runs/benchmarks/export_c.json", help="where to write the figures")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        table = measure(args.generations, args.repeats, args.calls, Path(tmp))
    print("| controller | states | max torque error [N.m] | median us | mean us | 99.9 % us | worst us |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, row in table.items():
        print(
            f"| {name} | {row['states']} | {row['max_abs_error_Nm']:.1e} | {row['median_us']:.2f} | "
            f"{row['mean_us']:.2f} | {row['p999_us']:.2f} | {row['max_us']:.0f} |"
        )
    report = {
        "machine": {"cpu": platform.processor() or platform.machine(), "python": platform.python_version()},
        "generations": args.generations,
        "repeats": args.repeats,
        "controllers": table,
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
