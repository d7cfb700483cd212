"""The C export of learned jaco-wall runs: torque agreement and per-call cost, plain ``gcc -O2``.

For ``uf``, ``uf-qp``, ``ghc`` and ``hqp`` (the QP ones on DAQP, linked statically), and each
again with the disturbance observer (``--observer-gain``, 0 for none), learn jaco-wall (seed 0,
``--generations``), export the controller (:func:`softprio_qp.export.export_c`), build it with
plain ``-O2`` and run its harness: the largest torque difference to the run's ``rollout.npz``
over all its logged states, the same against the Python controller at ``--random`` random states
(:func:`softprio_qp.export_check.check_random_states`), and the cost of one call over
``--calls`` calls (median, mean, 99.9th percentile and worst; the worst on a shared,
non-real-time machine is the scheduler's, not the controller's). The harness runs ``--repeats``
times: the medians are their median, the worst their worst.

    python benchmarks/export_c.py --calls 1000000 --repeats 3 --json benchmarks/export_c.json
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
from softprio_qp.export_check import check_random_states
from softprio_qp.problem import Problem
from softprio_qp.run_config import Keep

CONTROLLERS = {"uf": None, "uf-qp": {"qp_solver": "daqp"}, "ghc": {"qp_solver": "daqp"}, "hqp": None}


def rows(gain: float) -> dict[str, tuple[str, dict[str, object]]]:
    """Each row's controller and options: the four, then (``gain`` > 0) the four with the observer."""
    table = {name: (name, dict(options or {})) for name, options in CONTROLLERS.items()}
    if gain > 0:
        for name, options in CONTROLLERS.items():
            table[f"{name} + observer"] = (name, {**(options or {}), "observer_gain": gain})
    return table


def measure(
    generations: int, repeats: int, calls: int, random: int, gain: float, root: Path
) -> dict[str, dict[str, float]]:
    """Per row: the harness's figures over ``repeats`` runs and the random states' check."""
    out = {}
    for row, (name, options) in rows(gain).items():
        run = root / f"jaco-wall-{row.replace(' + ', '-')}"
        result = learn(
            Problem.of("jaco-wall", name, controller_options=options or None),
            generations=generations,
            seed=0,
            keep=Keep(out=run),
        )
        report = export_c(run, root / f"c-{row.replace(' + ', '-')}", calls=calls)
        checks = [report.check] + [run_harness(report.folder, calls=calls) for _ in range(repeats - 1)]
        randomly = check_random_states(report.folder, run, random, 1e-9)
        out[row] = {
            "fitness": float(result.fitness),
            "states": int(checks[0]["states"]),
            "max_abs_error_Nm": max(float(c["max_abs_error_Nm"]) for c in checks),
            "random_states": random,
            "random_max_abs_error_Nm": float(randomly.max_abs_error_Nm),
            "random_statuses": randomly.statuses,
            "qp_failed": int(checks[0]["qp_failed"]),
            "calls": calls,
            "median_us": float(np.median([c["median_us"] for c in checks])),
            "mean_us": float(np.median([c["mean_us"] for c in checks])),
            "p999_us": float(np.median([c["p999_us"] for c in checks])),
            "max_us": max(float(c["max_us"]) for c in checks),
        }
        print(row, out[row], flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=80)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--calls", type=int, default=100_000)
    parser.add_argument("--random", type=int, default=1000, help="random states compared with the Python controller")
    parser.add_argument("--observer-gain", type=float, default=20.0, help="the observer rows' K [1/s] (0: none)")
    parser.add_argument("--json", default="runs/benchmarks/export_c.json", help="where to write the figures")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        table = measure(args.generations, args.repeats, args.calls, args.random, args.observer_gain, Path(tmp))
    print("| controller | logged states | max torque error [N.m] | random states, max error [N.m] |", end="")
    print(" median us | mean us | 99.9 % us | worst us |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, row in table.items():
        print(
            f"| {name} | {row['states']} | {row['max_abs_error_Nm']:.1e} | {row['random_states']}, "
            f"{row['random_max_abs_error_Nm']:.1e} | {row['median_us']:.2f} | {row['mean_us']:.2f} | "
            f"{row['p999_us']:.2f} | {row['max_us']:.0f} |"
        )
    report = {
        "machine": {"cpu": platform.processor() or platform.machine(), "python": platform.python_version()},
        "generations": args.generations,
        "repeats": args.repeats,
        "calls": args.calls,
        "observer_gain": args.observer_gain,
        "controllers": table,
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
