"""Contexts: priorities that generalise over goals, obstacle poses and starts.

A scenario may declare a :class:`ContextSpace`: a box of context vectors ``c`` (e.g. the goal's
offset and the wall's shift) and how a context turns the scenario into a *variant* of the same
structure (same robot, tasks, obstacle types, horizon), so the compiled library runs every
variant without recompiling. The space also fixes a held-out set (its own seed), never drawn
while learning.

Three ways to learn over contexts (:class:`ContextLearning`, ``learn(..., contexts=...)``,
``softprio learn SCENARIO --contexts K``):

robust
    One profile ``theta`` scored on ``K`` training contexts per candidate; the fitness of a
    candidate is the mean, the worst case or the CVaR (mean of the worst ``level`` fraction) of
    its ``K`` fitnesses, an infeasible context counting ``-1``.
contextual
    The profile is a function of the context: ``theta(c) = theta0 + W f(c)``, with ``f(c)`` the
    context normalised to ``[-1, 1]`` per feature over the box; the optimiser learns ``theta0``
    and ``W`` (``n (1 + d)`` numbers), ``W`` starting at zero, aggregated as for robust.
per-context
    The baseline: one ordinary learning run per context (``learn`` on ``space.variant(c)``).

The training contexts of a run are drawn from the box with the run's seed
(:meth:`ContextSpace.sample`), so a seed fixes the run whatever evaluates it.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from .errors import ConfigurationError, ShapeError, check_choice, check_number
from .records import Evaluation

#: A :class:`~softprio_qp.scenarios.Scenario` (this module sits below the scenarios, which
#: declare their context space with it).
Scenario = Any

MODES = ("robust", "contextual")
#: Which of a scenario's context spaces a run learns over: its missions (``Scenario.contexts``),
#: its plants (``Scenario.dynamics``) or both at once (:func:`joined`).
SPACES = ("mission", "dynamics", "both")
AGGREGATES = ("mean", "worst", "cvar")
#: Words mixed into the run's seed for its training contexts (a stream apart from the optimiser's).
_TRAINING_STREAM = 0x636F6E74


#: The largest held-out set a context space may draw (a million contexts of a dozen features is
#: about 100 MB).
MAX_HELD_OUT = 1_000_000


@dataclass(frozen=True, eq=False)
class ContextSpace:
    """A box of contexts and how a context makes a variant of the scenario.

    Attributes:
        names: One label per context feature, with its unit (e.g. ``"goal dx [m]"``).
        low, high: The box, shape (d,); contexts are drawn uniformly in it.
        apply: ``apply(scenario, c) -> Scenario``: the variant for context ``c`` (a module-level
            function, so variants can be rebuilt in worker processes).
        nominal: The context of the scenario itself (the box's centre by default).
        held_out_seed: Seed of the held-out set.
        n_held_out: Size of the held-out set.
    """

    names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    apply: Callable[[Scenario, np.ndarray], Scenario]
    nominal: np.ndarray | None = None
    held_out_seed: int = 2016
    n_held_out: int = 20

    def __post_init__(self) -> None:
        low = np.asarray(self.low, dtype=float).reshape(-1)
        high = np.asarray(self.high, dtype=float).reshape(-1)
        if low.shape != high.shape or low.size != len(self.names) or low.size == 0:
            raise ShapeError(f"context box: low and high need one entry per name ({len(self.names)})")
        if not np.all(high > low):
            raise ShapeError(f"context box: need high > low in every feature, got low={low}, high={high}")
        nominal = (low + high) / 2.0 if self.nominal is None else np.asarray(self.nominal, dtype=float)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "nominal", nominal)
        self.check(nominal, "nominal context")
        n = check_number("n_held_out", self.n_held_out, 1, MAX_HELD_OUT, whole=True)
        object.__setattr__(self, "n_held_out", int(n))
        seed = check_number("held_out_seed", self.held_out_seed, 0, 2**63 - 1, whole=True)
        object.__setattr__(self, "held_out_seed", int(seed))

    @property
    def dim(self) -> int:
        """Number of context features ``d``."""
        return len(self.names)

    def check(self, c: Any, what: str = "context") -> np.ndarray:
        """``c`` as a float vector, checked to be in the box.

        Raises:
            ShapeError: On a wrong size or a value outside the box (naming the feature and range).
        """
        c = np.asarray(c, dtype=float).reshape(-1)
        if c.shape != (self.dim,):
            raise ShapeError(f"{what} needs {self.dim} entries ({', '.join(self.names)}), got {c.size}")
        for name, v, lo, hi in zip(self.names, c, self.low, self.high):
            if not (lo - 1e-12 <= v <= hi + 1e-12):
                raise ShapeError(f"{what}: {name} = {v:g} is outside [{lo:g}, {hi:g}]")
        return cast("np.ndarray", c)

    def sample(self, n: int, seed: int) -> np.ndarray:
        """``n`` training contexts (n, d) drawn uniformly with ``seed``."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), _TRAINING_STREAM]))
        return rng.uniform(self.low, self.high, size=(int(n), self.dim))

    def held_out(self) -> np.ndarray:
        """The fixed held-out contexts (n_held_out, d), from the space's own seed."""
        rng = np.random.default_rng(np.random.SeedSequence([int(self.held_out_seed), 0x686F6C64]))
        return rng.uniform(self.low, self.high, size=(self.n_held_out, self.dim))

    def features(self, c: np.ndarray) -> np.ndarray:
        """``c`` normalised to ``[-1, 1]`` per feature over the box (the nominal need not be 0)."""
        return cast("np.ndarray", 2.0 * (np.asarray(c, dtype=float) - self.low) / (self.high - self.low) - 1.0)

    def variant(self, scenario: Scenario, c: Any) -> Scenario:
        """The scenario's variant for context ``c`` (checked to be in the box)."""
        return self.apply(scenario, self.check(c))

    def as_dict(self) -> dict[str, Any]:
        """A JSON-friendly description."""
        return {
            "names": list(self.names),
            "low": self.low.tolist(),
            "high": self.high.tolist(),
            "nominal": np.asarray(self.nominal).tolist(),
            "held_out_seed": self.held_out_seed,
            "n_held_out": self.n_held_out,
        }


def variant(scenario: Scenario, **changes: Any) -> Scenario:
    """A copy of ``scenario`` with some fields replaced (tasks rebound); for ``apply`` functions."""
    return dataclasses.replace(scenario, **changes)


def retarget_tasks(scenario: Scenario, targets: dict[str, Any]) -> list[Any]:
    """The scenario's tasks, those named in ``targets`` with their new target (:func:`retarget`).

    Raises:
        ConfigurationError: For a name that is not one of the scenario's tasks (listing them).
    """
    names = [task.name for task in scenario.tasks]
    unknown = [name for name in targets if name not in names]
    if unknown:
        raise ConfigurationError(
            f"scenario {scenario.name!r} has no task named {', '.join(map(repr, unknown))}; its tasks: "
            f"{', '.join(map(repr, names))}"
        )
    return [retarget(task, targets[task.name]) if task.name in targets else task for task in scenario.tasks]


def retarget(task: Any, target: np.ndarray) -> Any:
    """A shallow copy of ``task`` with another target (same shape, checked)."""
    target = np.asarray(target, dtype=float)
    if target.shape != np.shape(task.target) or not np.all(np.isfinite(target)):
        raise ShapeError(f"{task.name}: new target must be finite with shape {np.shape(task.target)}, got {target}")
    other = copy.copy(task)
    other.target = target
    return other


@dataclass(frozen=True)
class ContextLearning:
    """How a run learns over contexts (``k`` checked by :func:`check_context_count`).

    Attributes:
        k: Training contexts, drawn with the run's seed.
        mode: ``"robust"`` (one profile) or ``"contextual"`` (``theta0 + W f(c)``).
        aggregate: ``"mean"``, ``"worst"`` or ``"cvar"`` over the ``k`` fitnesses.
        level: For ``cvar``, the fraction of worst contexts averaged (0 < level <= 1).
        space: ``"mission"``, ``"dynamics"`` or ``"both"`` (:data:`SPACES`, :func:`space_of`).
    """

    k: int
    mode: str = "robust"
    aggregate: str = "mean"
    level: float = 0.25
    space: str = "mission"

    def __post_init__(self) -> None:
        check_context_count(self.k)
        check_choice("context mode", self.mode, MODES)
        check_choice("context aggregate", self.aggregate, AGGREGATES)
        check_choice("context space", self.space, SPACES)
        if not (0.0 < self.level <= 1.0):
            raise ConfigurationError(f"contexts: the CVaR level must be in (0, 1], got {self.level}")

    def as_dict(self) -> dict[str, Any]:
        record = {"k": int(self.k), "mode": self.mode, "aggregate": self.aggregate, "level": float(self.level)}
        if self.space != "mission":  # a mission run's record is what it was before spaces
            record["context_space"] = self.space
        return record


#: The most training contexts a run may draw (each is one rollout per candidate per generation).
MAX_CONTEXTS = 10_000


def check_context_count(k: Any) -> int:
    """``k`` as a number of contexts: a whole number in 1 .. :data:`MAX_CONTEXTS`."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= MAX_CONTEXTS:
        raise ConfigurationError(
            f"contexts (--contexts K): K must be a whole number from 1 to {MAX_CONTEXTS}, got {k!r}"
        )
    return int(k)


def aggregate(values: Sequence[float], how: str, level: float = 0.25) -> float:
    """The mean, the minimum, or the CVaR (mean of the ``ceil(level k)`` lowest) of ``values``."""
    v = np.sort(np.asarray(values, dtype=float))
    if how == "mean":
        return float(v.mean())
    if how == "worst":
        return float(v[0])
    check_choice("context aggregate", how, AGGREGATES)
    return float(v[: max(1, int(np.ceil(level * v.size)))].mean())


def space_of(scenario: Scenario, which: str = "mission") -> ContextSpace:
    """The scenario's context space: its missions', its plants' or both (:data:`SPACES`).

    Raises:
        ConfigurationError: When the scenario declares none of that kind (naming the ones that do).
    """
    check_choice("context space", which, SPACES)
    missions: ContextSpace | None = scenario.contexts
    plants: ContextSpace | None = getattr(scenario, "dynamics", None)
    if which in ("mission", "both") and missions is None:
        raise ConfigurationError(
            f"scenario {scenario.name!r} declares no contexts (Scenario(contexts=ContextSpace(...)); "
            "the shipped jaco-wall does)"
        )
    if which in ("dynamics", "both") and plants is None:
        raise ConfigurationError(
            f"scenario {scenario.name!r} declares no dynamics contexts (Scenario(dynamics=dynamics_space(...)); "
            "the shipped jaco-wall and kuka-table do)"
        )
    if which == "mission" and missions is not None:
        return missions
    if which == "dynamics" and plants is not None:
        return plants
    assert missions is not None and plants is not None  # checked above
    return joined(missions, plants)


def learning_base(scenario: Scenario, which: str = "mission") -> Scenario:
    """The scenario a run over ``which`` contexts builds its engines on: the scenario itself, or,
    over plants, its variant at the nominal plant (the plant is structure of a compiled library:
    that one library then serves every plant of the space)."""
    if which == "mission":
        return scenario
    plants = space_of(scenario, "dynamics")
    return plants.variant(scenario, plants.nominal)


@dataclass(frozen=True)
class _Both:
    """``apply`` of :func:`joined`: the first space's variant, then the second's on it."""

    first: Callable[[Scenario, np.ndarray], Scenario]
    second: Callable[[Scenario, np.ndarray], Scenario]
    split: int

    def __call__(self, scenario: Scenario, c: np.ndarray) -> Scenario:
        return self.second(self.first(scenario, c[: self.split]), c[self.split :])


def joined(first: ContextSpace, second: ContextSpace) -> ContextSpace:
    """One space of both spaces' features (``first``'s then ``second``'s): a context is a variant
    of each; its held-out set has the larger size and ``first``'s seed."""
    return ContextSpace(
        first.names + second.names,
        np.concatenate([first.low, second.low]),
        np.concatenate([first.high, second.high]),
        _Both(first.apply, second.apply, first.dim),
        nominal=np.concatenate([np.asarray(first.nominal), np.asarray(second.nominal)]),
        held_out_seed=first.held_out_seed,
        n_held_out=max(first.n_held_out, second.n_held_out),
    )


class ContextPolicy:
    """The map from the optimiser's vector ``x`` to the profile of a context.

    robust: ``theta(c) = x``; contextual: ``x = [theta0, vec(W)]`` (W row-major, (n, d)) and
    ``theta(c) = theta0 + W f(c)``.
    """

    def __init__(self, space: ContextSpace, n_params: int, mode: str) -> None:
        check_choice("context mode", mode, MODES)
        self.space, self.n, self.mode = space, int(n_params), mode

    @property
    def n_outer(self) -> int:
        """Length of the optimiser's vector."""
        return self.n if self.mode == "robust" else self.n * (1 + self.space.dim)

    def start(self, theta0: np.ndarray) -> np.ndarray:
        """The optimiser's start for a profile start ``theta0`` (``W = 0``)."""
        theta0 = np.asarray(theta0, dtype=float)
        return theta0.copy() if self.mode == "robust" else np.concatenate([theta0, np.zeros(self.n * self.space.dim)])

    def theta(self, x: np.ndarray, c: np.ndarray) -> np.ndarray:
        """The profile parameters for context ``c``."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_outer,):
            raise ShapeError(f"{self.mode} context parameters need {self.n_outer} entries, got {x.size}")
        if self.mode == "robust":
            return x
        w = x[self.n :].reshape(self.n, self.space.dim)
        return cast("np.ndarray", x[: self.n] + w @ self.space.features(c))


def combine(evaluations: Sequence[Evaluation], how: str = "mean", level: float = 0.25) -> Evaluation:
    """One evaluation of a candidate over its contexts: the aggregated fitness (an infeasible
    context counts -1) and raw fitness, feasible when every context is, the first failure's
    reason with its context's index, the least margin per constraint, the summed violations."""
    fitness = aggregate([e.fitness for e in evaluations], how, level)
    raw = aggregate([e.raw_fitness for e in evaluations], how, level)
    failed = [(i, e) for i, e in enumerate(evaluations) if not e.feasible]
    reason = None if not failed else f"context {failed[0][0]}: {failed[0][1].reason}"
    margins: dict[str, float] = {}
    violations: dict[str, float] = {}
    for e in evaluations:
        for name, m in e.margins.items():
            margins[name] = min(margins.get(name, float("inf")), m)
        for name, v in (e.violations or {}).items():
            violations[name] = violations.get(name, 0.0) + v
    steps = int(sum(e.steps for e in evaluations))
    return Evaluation(fitness, raw, not failed, reason, margins, steps, violations)


def replayed_problem(scenario: Scenario, params: np.ndarray, record: Any, where: str) -> tuple[Scenario, np.ndarray]:
    """The mission and the profile a ``result.json`` of a run over contexts stands for: a
    per-context run's own variant; a contextual run's profile at the nominal context; a robust
    run's profile on the nominal mission (over plants, on the nominal robot). ``record`` is the
    file's ``contexts`` entry (checked here: it is a user's file).

    Raises:
        ConfigurationError: On a malformed record (naming the file ``where`` and the key).
    """
    if record is None:
        return scenario, params
    mode = record.get("mode") if isinstance(record, dict) else None
    if mode not in ("robust", "contextual", "per-context"):
        raise ConfigurationError(f"{where}: 'contexts' must hold a 'mode' of robust, contextual or per-context")
    which = record.get("context_space", "mission")
    if which not in SPACES:
        raise ConfigurationError(f"{where}: 'contexts.context_space' must be one of {', '.join(SPACES)}, got {which!r}")
    space = space_of(scenario, which)
    if mode == "per-context":
        context = record.get("context")
        if not isinstance(context, list) or not all(isinstance(v, (int, float)) for v in context):
            raise ConfigurationError(f"{where}: 'contexts.context' must be a list of numbers")
        return space.variant(scenario, context), params
    if mode == "contextual":
        n = record.get("n_profile_params")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigurationError(f"{where}: 'contexts.n_profile_params' must be a positive integer")
        return scenario, ContextPolicy(space, n, "contextual").theta(params, np.asarray(space.nominal))
    return scenario, params
