"""Write the fitted covers of the shipped robots into the package (``robots/data/covers``).

Every shipped robot whose cover is fitted to its meshes loads these fits instead of fitting at
its first load (the Talos' 31 links take minutes). Run after a change to the fit, the meshes or
:data:`~softprio_qp.robots.COVER_TOLERANCE`; files no shipped robot reads are removed.

    python benchmarks/ship_cover_fits.py
"""

from __future__ import annotations

import shutil

from softprio_qp import robots
from softprio_qp.cache import cache_dir
from softprio_qp.robots.cover import link_triangles
from softprio_qp.robots.cover_fit import SHIPPED_FITS, cached_fit, fit_key

MAX_EDGE = 0.02  # build_fitted_cover's default


def main() -> None:
    SHIPPED_FITS.mkdir(parents=True, exist_ok=True)
    kept = set()
    for name in robots.names():
        robot = robots.load(name)
        if robot.cover_segments is not None or robot.geometry_model is None:
            continue
        for geometry in link_triangles(robot.geometry_model).values():
            cached_fit(geometry, robots.COVER_TOLERANCE, MAX_EDGE)
            file = f"{fit_key(geometry, robots.COVER_TOLERANCE, MAX_EDGE)}.npz"
            if not (SHIPPED_FITS / file).exists():
                shutil.copyfile(cache_dir() / "covers" / file, SHIPPED_FITS / file)
            kept.add(file)
        print(f"{name}: {len(robot.cover.sphere_radius)} balls")
    for stale in set(p.name for p in SHIPPED_FITS.glob("*.npz")) - kept:
        (SHIPPED_FITS / stale).unlink()
    print(f"{len(kept)} fits in {SHIPPED_FITS}")


if __name__ == "__main__":
    main()
