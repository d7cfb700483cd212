"""Benchmark suites: what to run (scenario x controller x optimiser x initialisation).

A :class:`Suite` is a list of :class:`Entry`; the built-in ones are the paper's two studies,
a controller comparison and a reduced suite for CI, and a suite can be a JSON file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigurationError
from ..userfiles import read_json

#: Exploration rate per scenario for suites that do not fix one (the paper's values).
_SIGMA = {"jaco-wall": 0.5, "kuka-table": 0.1, "kuka-table-paper": 0.1}


@dataclass(frozen=True)
class Entry:
    """One row of a suite.

    Attributes:
        scenario: Registered scenario name.
        controller: Registered controller name.
        optimizer: Optimiser name, or ``"none"`` to evaluate the manual profile as it is.
        init: ``"manual"`` or ``"random"`` initial mean.
        sigma0: Initial exploration rate.
        controller_options: Options over the scenario's tuned ones.
    """

    scenario: str
    controller: str = "uf"
    optimizer: str = "cmaes"
    init: str = "random"
    sigma0: float = 0.5
    controller_options: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> str:
        """``scenario/controller/optimizer/init``: how rows are matched against a baseline."""
        init = "manual" if self.optimizer == "none" else self.init
        return f"{self.scenario}/{self.controller}/{self.optimizer}/{init}"


@dataclass(frozen=True)
class Suite:
    """A named list of entries with its default restarts and generations."""

    name: str
    description: str
    entries: tuple[Entry, ...]
    restarts: int
    generations: int


def _controllers_suite() -> Suite:
    from .. import controllers, scenarios

    entries = []
    for scenario_name in scenarios.names():
        scenario = scenarios.make(scenario_name)
        for name in controllers.names():
            controller = controllers.for_scenario(scenario, name)
            n_params = scenario.priorities_for(controller.profiles(len(scenario.tasks))).n_params
            init = "manual" if scenario.manual_for(name, n_params) is not None else "random"
            entries.append(Entry(scenario_name, name, "cmaes", init, _SIGMA.get(scenario_name, 0.3)))
    return Suite(
        "controllers",
        "every registered controller on every registered scenario (CMA-ES)",
        tuple(entries),
        restarts=3,
        generations=20,
    )


def _paper_suites() -> dict[str, Suite]:
    jaco = Suite(
        "paper-jaco",
        "paper Sec. III-A: jaco-wall, the manual profile vs uf learned from random and from manual "
        "initialisation (CMA-ES, exploration 0.5, 100 generations)",
        (
            Entry("jaco-wall", "uf", "none", "manual", 0.5),
            Entry("jaco-wall", "uf", "cmaes", "random", 0.5),
            Entry("jaco-wall", "uf", "cmaes", "manual", 0.5),
        ),
        restarts=100,
        generations=100,
    )
    kuka = Suite(
        "paper-kuka",
        "paper Sec. III-D: uf vs ghc on the authors' scene under the paper's rule (kuka-table-paper: "
        "-1 on a collision only), both learned from random initialisation (CMA-ES, exploration 0.1, "
        "80 generations); kuka-table under all the robot's limits is in the 'standard' suite",
        (
            Entry("kuka-table-paper", "uf", "cmaes", "random", 0.1),
            Entry("kuka-table-paper", "ghc", "cmaes", "random", 0.1),
        ),
        restarts=20,
        generations=80,
    )
    ci = Suite(
        "ci",
        "a reduced suite for regression checks in CI: kuka-table uf vs ghc and jaco-wall uf, "
        "2 restarts of 3 generations",
        (
            Entry("kuka-table", "uf", "cmaes", "manual", 0.1),
            Entry("kuka-table", "ghc", "cmaes", "manual", 0.1),
            Entry("jaco-wall", "uf", "cmaes", "manual", 0.5),
        ),
        restarts=2,
        generations=3,
    )
    return {s.name: s for s in (jaco, kuka, ci)}


def suite_names() -> list[str]:
    """Names of the built-in suites."""
    return sorted([*_paper_suites(), "controllers"])


def load_suite(path: str | Path) -> Suite:
    """A suite from a JSON file: ``{"name", "restarts", "generations", "entries": [{"scenario",
    "controller", "optimizer", "init", "sigma0", "controller_options"}, ...]}``."""
    path = Path(path)
    data = read_json(path, "bench suite (JSON)")
    try:
        entries = tuple(Entry(**item) for item in data["entries"])
        return Suite(
            str(data.get("name", path.stem)),
            str(data.get("description", f"suite from {path}")),
            entries,
            int(data.get("restarts", 3)),
            int(data.get("generations", 20)),
        )
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigurationError(
            f"cannot read bench suite {path}: {exc} (expected JSON with 'entries': a list of "
            "{'scenario', 'controller', 'optimizer', 'init', 'sigma0', 'controller_options'})"
        ) from None


def get_suite(name: str) -> Suite:
    """The built-in suite ``name``, or the suite in JSON file ``name`` (:func:`load_suite`).

    Raises:
        ConfigurationError: For an unknown name (the message lists the suites).
    """
    if name.endswith(".json"):
        return load_suite(name)
    if name == "controllers":
        return _controllers_suite()
    suites = _paper_suites()
    if name not in suites:
        raise ConfigurationError(
            f"unknown bench suite {name!r}; valid suites: {', '.join(suite_names())} (or a suite .json file)"
        )
    return suites[name]
