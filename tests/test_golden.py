"""Golden files: seeded short learning runs whose numbers are committed.

Each built-in controller and optimiser runs a few generations on a short kuka-table. What the
files hold, and how each is compared:

* **exact, bit for bit** (through ``float.hex``): what involves no rounding that depends on the
  machine — the seeded random start (NumPy's generator), the optimiser's first generation of
  candidates (drawn from its seeded generator around the start with an identity covariance:
  products with 1 and sums with 0 are exact in any BLAS kernel), the number of evaluations and
  the feasibility;
* **to a tolerance** (:data:`TOLERANCE`, absolute plus relative to the value): the learned
  parameters and their fitness, which go through the dynamics, the controllers' linear algebra
  and the optimiser's eigendecompositions, whose last bits depend on the CPU's BLAS/LAPACK
  kernels and libm.

The tolerances come from a measurement: the nine runs were repeated on one machine with NumPy's
OpenBLAS forced onto other kernels (``OPENBLAS_CORETYPE=Haswell`` and ``=Sandybridge``, which
stand for other CPUs) and compared with the files: every exact quantity was equal, the
parameters (size 0.03-4) differed by up to 1.0e-10 and the fitness (about -0.1 to -0.3) by up to
6.1e-13 (the files of 2026-12-15, written on another machine, and those of the rebuilt
kuka-table, 2026-12-17). The tolerances are more than 1000 times those, far below what a real
change moves (a gain changed by 0.1 % moves the fitness by 5e-5; CMA-ES ranks its candidates,
so a change that small can leave the parameters as they were). A change
that is *meant* to move numbers regenerates the files, and says why in its commit:

    SOFTPRIO_REGENERATE_GOLDEN=1 python -m pytest tests/test_golden.py
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from softprio_qp import learn, scenarios
from softprio_qp.optimizers import GradientOptimizer
from softprio_qp.problem import Problem
from softprio_qp.run_config import Execution, RunConfig, Search

GOLDEN = Path(__file__).parent / "golden"
REGENERATE = os.environ.get("SOFTPRIO_REGENERATE_GOLDEN") == "1"
#: Absolute (and relative, times the value) tolerance of each rounded quantity (see the module note).
TOLERANCE = {"params": 1e-7, "fitness": 1e-9}

# (name, controller, optimizer, backend, extra learn options)
RUNS = [
    ("uf-cmaes-numpy", "uf", "cmaes", "numpy", {}),
    ("uf-cmaes-casadi", "uf", "cmaes", "casadi", {}),
    ("uf-qp-cmaes-numpy", "uf-qp", "cmaes", "numpy", {}),
    ("uf-qp-cmaes-casadi", "uf-qp", "cmaes", "casadi", {}),
    ("ghc-cmaes-numpy", "ghc", "cmaes", "numpy", {}),
    ("ghc-cmaes-casadi", "ghc", "cmaes", "casadi", {}),
    ("uf-cmaes-constrained", "uf", "cmaes-constrained", "casadi", {}),
    ("uf-nevergrad-cma", "uf", "nevergrad:CMA", "casadi", {}),
    ("uf-casadi-gradient", "uf", "casadi-gradient", "casadi", {"generations": 3}),
]


def _hex(values: np.ndarray) -> list[str]:
    return [float(v).hex() for v in np.ravel(values)]


def _run(controller: str, optimizer: str, backend: str, extra: dict) -> dict:
    scenario = scenarios.make("kuka-table").with_horizon(1.0)
    options = {"generations": 3, "popsize": 6, "seed": 3, "init": "random", "sigma0": 0.5, **extra}
    config = RunConfig.create(Problem.of(scenario, controller), Search(optimizer=optimizer, **options), backend=backend)
    opt = config.build_optimizer()
    first = [] if isinstance(opt, GradientOptimizer) else _hex(np.array(opt.ask()))
    result = learn(scenario, controller, optimizer=optimizer, **options, execution=Execution(backend=backend))
    assert result.backend == backend
    return {
        "exact": {
            "initial_mean": _hex(config.start()),
            "first_generation": first,
            "feasible": bool(result.feasible),
            "evaluations": int(result.evaluations),
        },
        "rounded": {"params": _hex(result.params), "fitness": float(result.fitness).hex()},
    }


def _floats(hexes: list[str] | str) -> np.ndarray:
    return np.array([float.fromhex(h) for h in ([hexes] if isinstance(hexes, str) else hexes)])


@pytest.mark.parametrize("name, controller, optimizer, backend, extra", RUNS, ids=[r[0] for r in RUNS])
def test_seeded_learning_runs_match_their_golden_files(name, controller, optimizer, backend, extra):
    record = _run(controller, optimizer, backend, extra)
    path = GOLDEN / f"{name}.json"
    if REGENERATE:
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(json.dumps(record, indent=1) + "\n")
    expected = json.loads(path.read_text())
    assert record["exact"] == expected["exact"], f"{name}: an exact quantity moved (see this module's docstring)"
    for key, value in expected["rounded"].items():
        now, then = _floats(record["rounded"][key]), _floats(value)
        assert now.shape == then.shape, f"{name}: {key} has {now.size} values, the golden file {then.size}"
        tol = TOLERANCE[key]
        assert np.all(np.abs(now - then) <= tol * (1.0 + np.abs(then))), (
            f"{name}: {key} moved by up to {np.max(np.abs(now - then)):.2e}, more than machines differ "
            f"({tol:g} x (1 + |value|); see this module's docstring)"
        )


def test_the_tolerance_sees_a_real_change():
    """A gain moved by 0.1 % moves the learned fitness far beyond the tolerance (CMA-ES ranks its
    candidates, so a change this small may leave the ranking, hence the parameters, as they were)."""
    scenario = scenarios.make("kuka-table").with_horizon(1.0)
    scenario.tasks[0].kp = scenario.tasks[0].kp * 1.001
    options = {"generations": 3, "popsize": 6, "seed": 3, "init": "random", "sigma0": 0.5}
    changed = learn(scenario, "uf", optimizer="cmaes", **options, execution=Execution(backend="casadi"))
    expected = float.fromhex(json.loads((GOLDEN / "uf-cmaes-casadi.json").read_text())["rounded"]["fitness"])
    assert abs(changed.fitness - expected) > 1000 * TOLERANCE["fitness"] * (1.0 + abs(expected))  # 5e-5 measured
