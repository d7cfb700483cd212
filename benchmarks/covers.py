"""What a tight collision cover costs: the capsule cover against balls fitted to the meshes.

Per shipped robot (``--robots``): its capsule cover's spheres and largest excess over a link's
hull, and the same for balls fitted at 9 mm with the fit's time (an empty cache). For each arm
of :data:`MISSIONS` (the iCub's icub-table: 12 self-collision link pairs besides the table):
the spheres of each cover, how far each reaches past
its links (the largest excess over a link's hull), and on a mission of that arm one episode's
wall time with either cover, numeric (Pinocchio) and compiled (one thread), medians over
repeats; the compiled library's build time too (an empty cache per cover). The missions are
the shipped ones with only their robot's cover changed.

    python benchmarks/covers.py --json benchmarks/covers.json
    python benchmarks/covers.py --robots --json benchmarks/covers_robots.json
    python benchmarks/covers.py --only icub --repeats 5
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from speed import median_time  # benchmarks/ is on the path when this script runs

from softprio_qp import RolloutEngine, controllers, robots, scenarios
from softprio_qp.compiled.rollout import CasadiRollout
from softprio_qp.cover_check import cover_excess
from softprio_qp.problem import Problem

MISSIONS = {"jaco": "jaco-wall", "ur5": "ur5-via", "panda": "panda-shelf", "icub": "icub-table"}
TOLERANCE = robots.COVER_TOLERANCE  # [m]


def episode_times(scenario: scenarios.Scenario, repeats: int) -> dict[str, float]:
    controller = controllers.for_scenario(scenario, "uf")
    problem = Problem.of(scenario, controller, stop_on_violation=False)
    theta = scenario.manual_for("uf")
    theta = np.zeros(RolloutEngine(problem).n_params) if theta is None else theta
    engine = RolloutEngine(problem)
    engine.run(theta)
    with tempfile.TemporaryDirectory() as cache:
        start = time.perf_counter()
        compiled = CasadiRollout(problem, threads=1, cache=cache)
        compiled.evaluate([theta])
        build = time.perf_counter() - start
        return {
            "numeric_episode_s": median_time(lambda: engine.run(theta), repeats),
            "compiled_episode_s": median_time(lambda: compiled.evaluate([theta]), repeats),
            "compiled_build_s": build,
        }


def row(name: str, repeats: int) -> dict[str, object]:
    tight = robots.load(name)  # the shipped cover: fitted at robots.COVER_TOLERANCE
    capsule = robots.with_capsule_cover(tight)
    scenario = scenarios.make(MISSIONS[name])
    out: dict[str, object] = {"robot": name, "mission": MISSIONS[name]}
    for label, robot in (("capsule", capsule), ("fitted", tight)):
        excess = cover_excess(robot)
        out[label] = {
            "spheres": len(robot.cover.sphere_radius),
            "largest_excess_mm": 1e3 * max(r.excess for r in excess),
            **episode_times(dataclasses.replace(scenario, robot=robot), repeats),
        }
    return out


#: The shipped robots (all covered from their URDF's meshes).
MESH_COVERED = ["jaco", "panda", "ur5", "iiwa", "kuka_lwr", "icub", "icub-standing", "talos"]


def robot_rows(names: list[str]) -> list[dict[str, object]]:
    """Per shipped robot: the capsule cover and the fitted one, spheres and largest excess."""
    import os
    from unittest import mock

    from softprio_qp.robots import cover_fit

    rows = []
    with (
        tempfile.TemporaryDirectory() as cache,
        mock.patch.dict(os.environ, {"SOFTPRIO_CACHE": cache}),
        mock.patch.object(cover_fit, "SHIPPED_FITS", Path(cache) / "none"),  # fitted, not read
    ):
        for name in names:
            capsule = robots.with_capsule_cover(robots.load(name))
            start = time.perf_counter()
            tight = robots.with_fitted_cover(capsule, TOLERANCE)  # an empty cache: fitted, not the shipped fit
            seconds = time.perf_counter() - start
            worst = {label: max(r.excess for r in cover_excess(r_)) for label, r_ in (("c", capsule), ("f", tight))}
            rows.append({
                "robot": name, "links": len(capsule.cover.capsules),
                "capsule_spheres": len(capsule.cover.sphere_radius), "capsule_excess_mm": 1e3 * worst["c"],
                "fitted_spheres": len(tight.cover.sphere_radius), "fitted_excess_mm": 1e3 * worst["f"],
                "fit_s": seconds,
            })  # fmt: skip
            r = rows[-1]
            print(
                f"| {name} | {r['links']} | {r['capsule_spheres']} | {r['capsule_excess_mm']:.1f} | "
                f"{r['fitted_spheres']} | {r['fitted_excess_mm']:.1f} | {seconds:.0f} |"
            )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--robots", action="store_true", help="the covers of every shipped robot instead")
    parser.add_argument(
        "--only",
        nargs="+",
        choices=MESH_COVERED,
        help="these robots only (an existing --json file keeps the others' rows)",
    )
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    if args.robots:
        table = robot_rows(args.only or MESH_COVERED)
        if args.json:
            _write(args.json, table)
        return
    rows = [row(name, args.repeats) for name in args.only or MISSIONS if name in MISSIONS]
    for r in rows:
        c, f = r["capsule"], r["fitted"]
        print(
            f"{r['robot']:6s} {r['mission']:12s} spheres {c['spheres']:4d} -> {f['spheres']:4d}, excess "
            f"{c['largest_excess_mm']:5.1f} -> {f['largest_excess_mm']:4.1f} mm, numeric episode x"
            f"{f['numeric_episode_s'] / c['numeric_episode_s']:.2f}, compiled x"
            f"{f['compiled_episode_s'] / c['compiled_episode_s']:.2f}, build {c['compiled_build_s']:.0f} -> "
            f"{f['compiled_build_s']:.0f} s"
        )
    if args.json:
        _write(args.json, rows)


def _write(path: Path, rows: list[dict[str, object]]) -> None:
    """Write ``rows`` to ``path``, keeping the rows of other robots an existing file holds."""
    if path.exists():
        done = {r["robot"] for r in rows}
        rows = [r for r in json.loads(path.read_text())["rows"] if r["robot"] not in done] + rows
    path.write_text(json.dumps({"tolerance_m": TOLERANCE, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
