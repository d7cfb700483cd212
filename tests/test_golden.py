"""Golden files: seeded short learning runs whose parameters and fitness are committed.

Each built-in controller and optimiser runs a few generations on a short kuka-table; the
learned parameters and the fitness must equal the committed ones bit for bit (compared through
their exact ``float.hex`` spelling), so a refactoring that moves a number is seen at once. A
change that is *meant* to move numbers regenerates them, and says why in its commit:

    SOFTPRIO_REGENERATE_GOLDEN=1 python -m pytest tests/test_golden.py
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from softprio_qp import learn, scenarios

GOLDEN = Path(__file__).parent / "golden"
REGENERATE = os.environ.get("SOFTPRIO_REGENERATE_GOLDEN") == "1"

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


def _run(controller: str, optimizer: str, backend: str, extra: dict) -> dict:
    scenario = scenarios.make("kuka-table").with_horizon(1.0)
    options = {"generations": 3, "popsize": 6, "seed": 3, "init": "random", "sigma0": 0.5, **extra}
    result = learn(scenario, controller, optimizer=optimizer, backend=backend, **options)
    assert result.backend == backend
    return {
        "params": [float(v).hex() for v in result.params],
        "fitness": float(result.fitness).hex(),
        "feasible": bool(result.feasible),
        "evaluations": int(result.evaluations),
    }


@pytest.mark.parametrize("name, controller, optimizer, backend, extra", RUNS, ids=[r[0] for r in RUNS])
def test_seeded_learning_runs_match_their_golden_files(name, controller, optimizer, backend, extra):
    record = _run(controller, optimizer, backend, extra)
    path = GOLDEN / f"{name}.json"
    if REGENERATE:
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(json.dumps(record, indent=1) + "\n")
    expected = json.loads(path.read_text())
    assert record == expected, f"{name}: the learned numbers moved (see this module's docstring)"
