"""The ``softprio export`` command: a learned run's controller as plain C."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any


def add_export_command(command: Callable[[str, str], argparse.ArgumentParser]) -> None:
    """Add ``export`` to the parser (``command(name, text)`` makes a subcommand)."""
    p = command("export", "write a learned run's controller as plain C, build it and check it against the run")
    p.add_argument("folder", help="a 'softprio learn' output folder")
    p.add_argument("--c", required=True, metavar="DIR", dest="c_dir", help="folder to write the C sources into")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier export in DIR")
    p.add_argument(
        "--no-build", action="store_true", help="only write the sources (no compiler needed; build with 'make')"
    )
    p.add_argument("--calls", type=int, default=100_000, help="calls the harness times (default: 100000)")
    p.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help="torque agreement the harness checks [N.m] (default: 1e-9; 1e-6 for a run whose QPs another solver "
        "than DAQP solved)",
    )
    p.add_argument(
        "--check-random",
        type=int,
        default=0,
        metavar="N",
        help="also compare the built C with the Python controller at N random states (seeded; default: none)",
    )
    p.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    """Write, build and check the C export of a learned run."""
    from .cli_support import console
    from .errors import SoftPrioError
    from .export import export_c

    if args.calls < 1:
        raise SoftPrioError(f"--calls must be >= 1, got {args.calls}")
    if args.check_random < 0 or (args.check_random and args.no_build):
        raise SoftPrioError(f"--check-random takes N >= 0 states of a built export, got {args.check_random}")
    if not (Path(args.folder) / "result.json").is_file():
        raise SoftPrioError(f"{args.folder} holds no learning run (expected {Path(args.folder) / 'result.json'})")
    report = export_c(
        args.folder, args.c_dir, overwrite=args.overwrite, build=not args.no_build, calls=args.calls,
        tolerance=args.tolerance,
    )  # fmt: skip
    out = console()
    out.print(f"wrote the {report.controller} controller of {report.scenario} as C into {args.c_dir}")
    for note in report.notes:
        out.print(f"note: {note}")
    if report.check is None:
        out.print("not built (--no-build): run 'make check' there")
        return 0
    check = report.check
    out.print(
        f"harness: {check['states']} logged states, largest torque difference {check['max_abs_error_Nm']:.2e} N.m "
        f"(tolerance {check['tolerance_Nm']:.0e}), {check['qp_failed']} QP failures"
    )
    out.print(
        f"per call over {check['calls']} calls: median {check['median_us']:.2f} us, mean {check['mean_us']:.2f} us, "
        f"99.9 % {check['p999_us']:.2f} us, worst {check['max_us']:.2f} us"
    )
    if not report.passed:
        raise SoftPrioError(
            f"the exported controller does not reproduce the run's torques to {check['tolerance_Nm']:.0e} N.m"
        )
    return _check_random(args, report, out)


def _check_random(args: argparse.Namespace, report: Any, out: Any) -> int:
    """``--check-random N``: the built C against the Python controller at N random states."""
    from .errors import SoftPrioError
    from .export_check import check_random_states

    if not args.check_random:
        return 0
    random = check_random_states(report.folder, args.folder, args.check_random, report.tolerance)
    statuses = ", ".join(f"{n} with status {s}" for s, n in random.statuses.items())
    out.print(
        f"random states: {random.states} (seed {random.seed}; {statuses}), largest torque difference "
        f"{random.max_abs_error_Nm:.2e} N.m (tolerance {random.tolerance_Nm:.0e})"
    )
    if not random.passed:
        raise SoftPrioError(
            f"at random states the exported controller differs from the Python one by {random.max_abs_error_Nm:.2e} "
            f"N.m (t = {random.worst_state[0]:.3f} s), or refused some: {random.statuses}"
        )
    return 0
