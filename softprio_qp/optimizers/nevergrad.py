"""Any nevergrad optimiser by its registry name: ``nevergrad:NGOpt``, ``nevergrad:TBPSA``, ...

The parameters are one ``ng.p.Array`` started at ``x0`` with mutation scale ``sigma0``; its
random state is seeded from ``seed``, so a run is reproducible and a resumed run (which
tells a fresh optimiser the recorded generations again) continues it exactly. A generation
is ``popsize`` asks, told together.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigurationError, UnknownNameError
from .base import BestTracker, Optimizer, Start, default_popsize, losses, seed_for
from .cmaes import check_start

if TYPE_CHECKING:
    from ..records import Evaluation


def _registry() -> Any:
    import nevergrad as ng

    _patch_metamodel()
    return ng.optimizers.registry


def check_name(name: str) -> None:
    """Raise :class:`UnknownNameError` (with close names) unless nevergrad has ``name``."""
    registry = _registry()
    if name not in registry:
        raise UnknownNameError("nevergrad optimizer", name, list(registry.keys()), max_listed=12)


def _patch_metamodel() -> None:
    """Work around nevergrad 1.0.12's metamodel under NumPy >= 2.4.

    ``learn_on_k_best`` calls ``float()`` on the 1-element array a scikit-learn model predicts,
    which NumPy 2.4 rejects with ``TypeError``; the metamodel optimisers (which ``NGOpt`` picks
    for 15-35 parameters) then crash in ``ask``. The wrapper turns that error into nevergrad's
    own ``MetaModelFailure``, on which nevergrad already falls back to the metamodel's base
    optimiser (CMA). Nothing changes when the metamodel works.
    """
    from nevergrad.optimization import optimizerlib
    from nevergrad.optimization.metamodel import MetaModelFailure

    original = optimizerlib.learn_on_k_best
    if getattr(original, "_softprio_patched", False):
        return

    def learn_on_k_best(*args: Any, **kwargs: Any) -> Any:
        try:
            return original(*args, **kwargs)
        except TypeError as exc:
            raise MetaModelFailure(f"metamodel failed: {exc}") from exc

    learn_on_k_best._softprio_patched = True  # type: ignore[attr-defined]
    optimizerlib.learn_on_k_best = learn_on_k_best


class Nevergrad(Optimizer):
    """A nevergrad optimiser behind the ask/tell interface.

    Args:
        ng_name: Name in ``nevergrad.optimizers.registry`` (e.g. ``"NGOpt"``, ``"TBPSA"``, ``"DE"``).
        start: Initial point, mutation scale, seed of the parametrisation's random state,
            candidates per generation (``num_workers``; CMA-ES's default when ``None``) and the
            evaluations planned (``NGOpt`` chooses its algorithm with them); the constraints are
            not used (infeasible candidates have fitness -1).
        box: Bound every parameter to ``x0 +- box``: a Bayesian optimiser then models that box
            instead of the unbounded line (``None``: no bounds).
        options: Further constructor options of the nevergrad optimiser.
    """

    def __init__(self, ng_name: str, start: Start, box: float | None = None, **options: Any) -> None:
        import nevergrad as ng

        check_name(ng_name)
        x0 = check_start(start.x0, start.sigma0, f"nevergrad:{ng_name}")
        popsize = start.popsize
        self.name = f"nevergrad:{ng_name}"
        self._popsize = int(popsize) if popsize is not None else default_popsize(x0.size)
        if self._popsize < 1:
            raise ConfigurationError(f"popsize must be >= 1, got {popsize}")
        parametrization = ng.p.Array(init=x0).set_mutation(sigma=float(start.sigma0))
        if box is not None:
            if not 0.0 < float(box) < np.inf:
                raise ConfigurationError(f"box must be a positive half-width, got {box}")
            parametrization.set_bounds(x0 - float(box), x0 + float(box))
        parametrization.random_state = np.random.RandomState(seed_for(start.seed))
        try:
            self._opt = _registry()[ng_name](
                parametrization=parametrization, budget=start.budget, num_workers=self._popsize, **options
            )
        except TypeError as exc:  # an option the nevergrad optimiser has not got
            raise ConfigurationError(f"nevergrad:{ng_name} does not take the options {options}: {exc}") from None
        self._pending: list[Any] = []
        self._best = BestTracker(x0)

    @property
    def popsize(self) -> int:
        return self._popsize

    def ask(self) -> list[np.ndarray]:
        self._pending = [self._opt.ask() for _ in range(self._popsize)]
        return [np.array(c.value, dtype=float) for c in self._pending]

    def tell(self, candidates: Sequence[np.ndarray], evaluations: Sequence[Evaluation]) -> None:
        if len(candidates) != len(self._pending):
            raise ConfigurationError(f"told {len(candidates)} evaluations for {len(self._pending)} asked candidates")
        values = losses(evaluations)
        for candidate, loss in zip(self._pending, values):
            self._opt.tell(candidate, loss)
        self._pending = []
        self._best.update(candidates, values)

    @property
    def best(self) -> tuple[np.ndarray, float]:
        return self._best.value

    def recommendation(self) -> np.ndarray:
        """nevergrad's recommended point (its estimate of the optimum)."""
        return np.array(self._opt.provide_recommendation().value, dtype=float)
