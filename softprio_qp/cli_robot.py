"""The ``softprio check-robot`` command: how far a robot's collision cover reaches past its links."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any


def add_check_robot_command(command: Callable[[str, str], argparse.ArgumentParser]) -> None:
    """Add ``check-robot`` to the parser (``command(name, text)`` makes a subcommand)."""
    p = command("check-robot", "print how far a robot's collision cover reaches past each link, checked with coal")
    p.add_argument("robot", help="a registered robot (see 'softprio list') or a URDF file")
    p.add_argument(
        "--package-dir",
        action="append",
        default=[],
        metavar="DIR",
        help="folder resolving package:// URIs (repeatable)",
    )
    p.add_argument("--floating", action="store_true", help="a URDF's root on a free flyer")
    p.add_argument("--lock", action="append", default=[], metavar="JOINT", help="a URDF joint to lock (repeatable)")
    p.add_argument(
        "--cover-tolerance",
        type=float,
        default=None,
        metavar="M",
        help="the links covered by fitted balls reaching at most M metres past each link's hull "
        "(default: a registered robot's own cover; a URDF's fitted at 0.009)",
    )
    p.add_argument(
        "--capsules", action="store_true", help="the links covered by one capsule each and spheres along it instead"
    )
    p.add_argument(
        "--samples", type=int, default=200, help="random configurations compared with coal (default: 200; 0: none)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the configurations and obstacles (default: 0)")
    p.set_defaults(func=cmd_check_robot)


def cmd_check_robot(args: argparse.Namespace) -> int:
    """Print the cover table; exit 1 if the cover ever claims more clearance than coal finds."""
    from .cli_support import console as new_console
    from .cover_check import compare_with_coal, cover_excess, random_configurations
    from .errors import SoftPrioError

    if args.samples < 0:
        raise SoftPrioError(f"--samples must be >= 0, got {args.samples}")
    robot = _robot(args)
    if robot.geometry_model is None or not robot.cover.capsules:
        raise SoftPrioError(f"{robot.name} has no collision geometry on a moving link: nothing to check")
    excess = cover_excess(robot)
    against = (
        compare_with_coal(robot, random_configurations(robot, args.samples, args.seed), args.seed)
        if args.samples
        else []
    )
    console = new_console()
    console.print(_table(robot.name, excess, against, args.samples))
    if robot.cover_segments is not None:
        console.print(
            f"note: {robot.name}'s cover is its hand-written capsules (cover_segments), measured against themselves"
        )
    overclaims = sum(row.overclaims for row in against)
    worst = max(excess, key=lambda row: row.excess)
    console.print(
        f"{len(robot.cover.sphere_radius)} spheres; the cover reaches at most {1e3 * worst.excess:.1f} mm past "
        f"a link's hull ({worst.link})"
        + (f"; {overclaims} margins above coal's distance: NOT a superset" if overclaims else "")
    )
    return 1 if overclaims else 0


def _robot(args: argparse.Namespace) -> Any:
    """The registered robot, or the URDF loaded with the options given."""
    from . import robots
    from .errors import SoftPrioError

    if args.capsules and args.cover_tolerance is not None:
        raise SoftPrioError("--capsules and --cover-tolerance choose two covers: give one")
    path = Path(args.robot)
    if path.suffix.lower() == ".urdf" or path.is_file():
        tolerance = None if args.capsules else (args.cover_tolerance or robots.COVER_TOLERANCE)
        return robots.from_urdf(
            path, package_dirs=args.package_dir, floating=args.floating, locked_joints=args.lock,
            cover_tolerance=tolerance,
        )  # fmt: skip
    if args.floating or args.lock or args.package_dir:
        raise SoftPrioError(
            f"--floating, --lock and --package-dir apply to a URDF file, not to the registered robot {args.robot!r}"
        )
    robot = robots.load(args.robot)
    if args.capsules:
        return robots.with_capsule_cover(robot)
    return robot if args.cover_tolerance is None else robots.with_fitted_cover(robot, args.cover_tolerance)


def _table(name: str, excess: list[Any], against: list[Any], samples: int) -> Any:
    from rich.table import Table

    table = Table(
        title=f"{name}: the collision cover against the links"
        + (f", and coal at {samples} configurations" if against else "")
    )
    for column in ("link", "spheres", "excess \\[mm]"):
        table.add_column(column, justify="left" if column == "link" else "right")
    if against:
        table.add_column("gap, planes \\[mm]", justify="right")
        table.add_column("gap, boxes \\[mm]", justify="right")
        table.add_column("overclaims", justify="right")
    for k, row in enumerate(excess):
        cells = [row.link, str(row.spheres), f"{1e3 * row.excess:.1f}"]
        if against:
            row_c = against[k]
            cells += [f"{1e3 * row_c.plane_gap:.1f}", f"{1e3 * row_c.box_gap:.1f}", str(row_c.overclaims)]
        table.add_row(*cells)
    return table
