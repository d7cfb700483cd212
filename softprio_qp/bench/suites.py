"""Benchmark suites: what to run (scenario x controller x optimiser x initialisation).

A :class:`Suite` is a list of :class:`Entry`; the built-in ones are the paper's two studies,
a controller comparison and a reduced suite for CI, and a suite can be a JSON file.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigurationError
from ..userfiles import read_json

#: The most seeds an entry or a suite may ask for.
MAX_RESTARTS = 10_000
#: What a suite's name and an entry's label may be: a name, never a path.
NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]{0,99}")
#: Where an entry's search may start.
INITS = ("manual", "random", "auto")
#: The keys of a suite file (``softprio_qp/bench/suite.schema.json`` says what each holds).
SUITE_KEYS = ("$schema", "name", "description", "restarts", "generations", "entries")
#: The JSON Schema of a suite file, shipped with the package.
SCHEMA = Path(__file__).with_name("suite.schema.json")
#: Exploration rate per scenario for suites that do not fix one: the paper's values for its two
#: missions; for ours, the rate at which random starts found the missions most often (4 seeds x
#: 80 generations, sigma0 0.5 against 1.5: ur5-via uf reached 2/4 against 4/4, panda-shelf uf
#: 0/4 against 3/4).
_SIGMA = {
    "jaco-wall": 0.5,
    "kuka-table": 0.1,
    "kuka-table-paper": 0.1,
    "icub-table": 0.5,
    "panda-shelf": 1.5,
    "ur5-via": 1.5,
    "iiwa-ball": 0.5,
    "talos-table": 0.5,
    "icub-stand": 0.5,
}
#: The standard benchmark's missions and their controllers (``softprio bench standard``).
STANDARD_CONTROLLERS = ("uf", "uf-qp", "ghc", "hqp")
STANDARD_MISSIONS: dict[str, tuple[str, ...]] = {
    "jaco-wall": STANDARD_CONTROLLERS,
    "kuka-table": STANDARD_CONTROLLERS,
    "icub-table": STANDARD_CONTROLLERS,
    "panda-shelf": STANDARD_CONTROLLERS,
    "ur5-via": STANDARD_CONTROLLERS,
    "iiwa-ball": STANDARD_CONTROLLERS,
    "talos-table": STANDARD_CONTROLLERS,
    "icub-stand": STANDARD_CONTROLLERS,
}
#: Cells of the standard benchmark learned fewer times than the rest: ``(random, manual)``
#: seeds. An 80-generation icub-table learn on one core took 183 s with ``ghc`` and 272 s with
#: ``hqp`` (five levels of QPs) against ``uf``'s 62 s (2026-12-24, ``docs/benchmark.md``): fifteen
#: of each would take longer than the rest of the suite together.
STANDARD_FEWER: dict[tuple[str, str], tuple[int, int]] = {
    ("icub-table", "ghc"): (4, 2),
    ("icub-table", "hqp"): (1, 1),
    # on two feet every step solves the contacts' dynamics of a 38- or 32-DoF body: the cells of
    # 2026-12-25 took 41 s (uf), 49-59 s (uf-qp), 80-90 s (ghc) and 240-306 s (hqp, four QPs a
    # step, numeric) a run, and their 78 runs alone 55 minutes on 2 cores
    # (benchmarks/standard_two_feet_2026-12-25.json): half the seeds keep the suite in an hour
    ("talos-table", "uf"): (5, 0),
    ("talos-table", "uf-qp"): (5, 3),
    ("talos-table", "ghc"): (5, 0),
    ("talos-table", "hqp"): (1, 1),
    ("icub-stand", "uf"): (5, 0),
    ("icub-stand", "uf-qp"): (5, 3),
    ("icub-stand", "ghc"): (5, 0),
    ("icub-stand", "hqp"): (1, 1),
}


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
        restarts: Seeds of this entry (``None``: the suite's, or the run's ``restarts``).
        label: What tells this entry from another of the same scenario, controller, optimiser
            and initialisation (another ``sigma0``, other options): part of its key and folder.

    Raises:
        ConfigurationError: On a field of the wrong type or out of range (naming it).
    """

    scenario: str
    controller: str = "uf"
    optimizer: str = "cmaes"
    init: str = "random"
    sigma0: float = 0.5
    controller_options: dict[str, Any] = field(default_factory=dict)
    restarts: int | None = None
    label: str | None = None

    def __post_init__(self) -> None:
        for name in ("scenario", "controller", "optimizer", "init"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ConfigurationError(
                    f"bench entry: {name!r} must be a non-empty string, got {getattr(self, name)!r}"
                )
        if self.init not in INITS:
            raise ConfigurationError(
                f"bench entry {self.scenario}: 'init' must be one of {list(INITS)}, got {self.init!r}"
            )
        from ..run_config import MAX_SIGMA0, MIN_SIGMA0

        sigma = self.sigma0
        if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not MIN_SIGMA0 <= sigma <= MAX_SIGMA0:
            raise ConfigurationError(
                f"bench entry {self.scenario}: 'sigma0' must be a positive number from {MIN_SIGMA0:g} to "
                f"{MAX_SIGMA0:g} (a run's range), got {sigma!r}"
            )
        if not isinstance(self.controller_options, dict):
            raise ConfigurationError(
                f"bench entry {self.scenario}: 'controller_options' must be an object such as {{\"lam\": 3}}, "
                f"got {self.controller_options!r}"
            )
        if self.restarts is not None and not (_positive_int(self.restarts) and self.restarts <= MAX_RESTARTS):
            raise ConfigurationError(f"bench entry {self.scenario}: 'restarts' must be a whole number >= 1")
        if self.label is not None and not (isinstance(self.label, str) and NAME.fullmatch(self.label)):
            raise ConfigurationError(f"bench entry {self.scenario}: 'label' must be a name ({NAME.pattern})")

    @property
    def key(self) -> str:
        """``scenario/controller/optimizer/init[/label]``: how rows are matched against a
        baseline, and (with ``-`` for ``/``) the entry's folder."""
        init = "manual" if self.optimizer == "none" else self.init
        key = f"{self.scenario}/{self.controller}/{self.optimizer}/{init}"
        return key if self.label is None else f"{key}/{self.label}"


@dataclass(frozen=True)
class Suite:
    """A named list of entries with its default restarts and generations."""

    name: str
    description: str
    entries: tuple[Entry, ...]
    restarts: int
    generations: int

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not NAME.fullmatch(self.name):
            raise ConfigurationError(
                f"a bench suite's name must be a name ({NAME.pattern}: letters, digits, '.', '_', '-'; "
                f"not a path), got {self.name!r}"
            )
        if not self.entries:
            raise ConfigurationError(f"bench suite {self.name!r} has no entries")
        from ..run_config import MAX_GENERATIONS

        for what, most in (("restarts", MAX_RESTARTS), ("generations", MAX_GENERATIONS)):
            value = getattr(self, what)
            if not (_positive_int(value) or (what == "generations" and value == 0)) or value > most:
                raise ConfigurationError(f"bench suite {self.name!r}: {what!r} must be a whole number from 1 to {most}")
        seen: dict[str, Entry] = {}
        for entry in self.entries:
            if entry.key in seen:
                fix = "give them different labels" if entry.label is not None else "give one a 'label'"
                raise ConfigurationError(
                    f"bench suite {self.name!r}: two entries share the key {entry.key} (they would share a folder "
                    f"and a baseline row): {fix}"
                )
            seen[entry.key] = entry


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _controllers_suite() -> Suite:
    from .. import controllers, scenarios
    from ..problem import Problem

    entries = []
    for scenario_name in scenarios.names():
        scenario = scenarios.make(scenario_name)
        for name in controllers.names():
            if scenario.contacts and not controllers.make(name).stands_on_contacts:
                continue  # ghc does not stand on contacts yet
            n_params = Problem.of(scenario, name).n_params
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


#: The standard benchmark's optimiser per start. From a random start, CMA-ES that drops every
#: infeasible candidate (``cmaes``, the paper's method) spends its budget finding a feasible
#: region: on jaco-wall it ended feasible in 3 of 20 runs of 80 generations' worth, where the
#: augmented-Lagrangian ``cmaes-constrained`` did in 20 of 20 (``benchmarks/sample_efficiency.json``),
#: and the first standard run's random rows (``cmaes``) were accomplished in 1/10 to 4/10 runs
#: on jaco-wall and in 0/10 for ``uf-qp`` on kuka-table. A manual start is feasible: ``cmaes``.
STANDARD_OPTIMIZER = {"random": "cmaes-constrained", "manual": "cmaes"}


def _standard_entries(
    missions: tuple[str, ...], random: int, manual: int, fewer: dict[tuple[str, str], tuple[int, int]] | None = None
) -> tuple[Entry, ...]:
    """Every controller on every mission, learned ``random`` times from random starts and
    ``manual`` times from the mission's manual profile (or as many as ``fewer`` gives the cell;
    an entry of no seeds is left out), each start with its optimiser (:data:`STANDARD_OPTIMIZER`)."""
    from .. import scenarios

    entries = []
    for mission in missions:
        sigma = _SIGMA.get(mission, 0.5)
        scenario = scenarios.make(mission)
        for controller in STANDARD_MISSIONS[mission]:
            counts = (fewer or {}).get((mission, controller), (random, manual))
            for init, seeds in zip(("random", "manual"), counts, strict=True):
                if init == "manual" and scenario.manual_for(controller) is None:
                    continue  # no manual profile for it (uf and ghc on two feet): random starts only
                if seeds:
                    entries.append(Entry(mission, controller, STANDARD_OPTIMIZER[init], init, sigma, restarts=seeds))
    return tuple(entries)


def _standard_suites() -> dict[str, Suite]:
    standard = Suite(
        "standard",
        "the standard benchmark: jaco-wall, kuka-table, icub-table, panda-shelf, ur5-via, "
        "iiwa-ball and, on two feet, talos-table and icub-stand x uf, uf-qp, ghc and hqp, each "
        "learned from 10 random starts (cmaes-constrained) and 5 times from its manual profile "
        "(cmaes; icub-table's ghc 4 + 2, its hqp 1 + 1; on two feet hqp 2 + 2, and no manual "
        "start for uf and ghc, which have none there), 80 generations, compiled where it can",
        _standard_entries(tuple(STANDARD_MISSIONS), random=10, manual=5, fewer=STANDARD_FEWER),
        restarts=10,
        generations=80,
    )
    ci = Suite(
        "standard-ci",
        "the standard benchmark reduced for CI: ur5-via and iiwa-ball x the four controllers, "
        "from their manual profiles, 1 seed x 4 generations",
        _standard_entries(("ur5-via", "iiwa-ball"), random=0, manual=1),
        restarts=1,
        generations=4,
    )
    return {s.name: s for s in (standard, ci)}


def suite_names() -> list[str]:
    """Names of the built-in suites."""
    return sorted([*_paper_suites(), *_standard_suites(), "controllers"])


def load_suite(path: str | Path) -> Suite:
    """A suite from a JSON file: ``{"name", "description", "restarts", "generations", "entries":
    [{"scenario", "controller", "optimizer", "init", "sigma0", "controller_options", "restarts",
    "label"}, ...]}``, every key but ``entries`` and each entry's ``scenario`` optional. Its JSON
    Schema is :data:`SCHEMA` (``softprio_qp/bench/suite.schema.json``), which refuses what this
    function refuses; the Benchmark page explains every field with a sample.

    Raises:
        ConfigurationError: On a file that is not such JSON, naming the key or field at fault.
    """
    path = Path(path)
    data = read_json(path, "bench suite (JSON)")
    expected = (
        "expected JSON with 'entries': a list of {'scenario', 'controller', 'optimizer', 'init', 'sigma0', "
        "'controller_options', 'restarts', 'label'} (the schema: " + str(SCHEMA) + ")"
    )
    if not isinstance(data, dict) or not isinstance(data.get("entries"), list):
        raise ConfigurationError(f"cannot read bench suite {path}: {expected}")
    unknown = sorted(set(data) - set(SUITE_KEYS))
    if unknown:
        raise ConfigurationError(
            f"cannot read bench suite {path}: unknown keys {unknown}; a suite has {list(SUITE_KEYS)}"
        )
    known = set(Entry.__dataclass_fields__)
    for item in data["entries"]:
        if not isinstance(item, dict) or not set(item) <= known or "scenario" not in item:
            raise ConfigurationError(f"cannot read bench suite {path}: entry {str(item)[:80]} ({expected})")
    try:
        return Suite(
            data.get("name", _stem_name(path)),
            str(data.get("description", f"suite from {path}")),
            tuple(Entry(**item) for item in data["entries"]),
            data.get("restarts", 3),
            data.get("generations", 20),
        )
    except ConfigurationError as exc:
        raise ConfigurationError(f"cannot read bench suite {path}: {exc}") from None


def _stem_name(path: Path) -> str:
    """A suite file's name from its file name, made a name."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", path.stem).lstrip(".") or "suite"


def get_suite(name: str) -> Suite:
    """The built-in suite ``name``, or the suite in JSON file ``name`` (:func:`load_suite`).

    Raises:
        ConfigurationError: For an unknown name (the message lists the suites).
    """
    if name.endswith(".json"):
        return load_suite(name)
    if name == "controllers":
        return _controllers_suite()
    suites = {**_paper_suites(), **_standard_suites()}
    if name not in suites:
        raise ConfigurationError(
            f"unknown bench suite {name!r}; valid suites: {', '.join(suite_names())} (or a suite .json file)"
        )
    return suites[name]
