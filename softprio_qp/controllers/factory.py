"""Building a controller by name: :func:`make` with a controller's options, :func:`for_scenario`
with the options a scenario is tuned for. Every controller also takes ``observer_gain``, which
wraps it in :class:`~softprio_qp.controllers.compensated.Compensated`."""

from __future__ import annotations

from typing import Any

from ..compensation import check_gain
from ..errors import ConfigurationError, SoftPrioError, check_flag
from .base import REGISTRY, Controller
from .compensated import LEARN_OPTION, OBSERVER_OPTION, with_observer


def make(name: str, /, **options: Any) -> Controller:
    """Build the controller registered as ``name``. Every controller also takes
    ``observer_gain`` [1/s]: above 0 it sends its torques with the disturbance observer's
    estimate fed forward (:class:`~softprio_qp.controllers.compensated.Compensated`); with
    ``learn_observer_gain=True`` that gain is where a learned one starts.

    Raises:
        UnknownNameError: Listing the registered controllers.
        ControllerOptionsError: When the constructor refuses an option (an unknown key or a value
            of the wrong kind), listing the controller's options.
    """
    factory = REGISTRY.get(name)
    build = getattr(factory, "from_options", factory)  # a QP controller splits off its QPOptions
    own = {key: value for key, value in options.items() if key not in (OBSERVER_OPTION, LEARN_OPTION)}
    try:
        controller = build(**own)
    except (TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, SoftPrioError):
            raise
        valid = [*factory().options(), OBSERVER_OPTION, LEARN_OPTION]
        raise ControllerOptionsError(name, dict(options), sorted(valid), exc) from None
    learned = check_flag(LEARN_OPTION, options.get(LEARN_OPTION, False))
    if OBSERVER_OPTION not in options and not learned:
        return controller
    return with_observer(controller, check_gain(options.get(OBSERVER_OPTION, 0.0), 0.0), learned)


class ControllerOptionsError(ConfigurationError):
    """Options a controller does not take, or values it cannot use.

    Attributes:
        name: The controller.
        overrides: The options given on top of the scenario's.
        valid: The controller's options, sorted.
        cause: What the constructor said.
    """

    def __init__(self, name: str, overrides: dict[str, Any], valid: list[str], cause: Exception) -> None:
        self.name, self.overrides, self.valid, self.cause = name, overrides, valid, cause
        super().__init__(f"bad options {overrides} for controller {name!r}: {cause}. Its options: {', '.join(valid)}")


def for_scenario(scenario: Any, name: str, overrides: dict[str, Any] | None = None) -> Controller:
    """The one way to build a controller for a scenario: the controller registered as ``name``
    with the options the scenario is tuned for (``scenario.controller_options[name]``), updated
    by ``overrides``.

    Raises:
        UnknownNameError: Listing the registered controllers.
        ControllerOptionsError: When the constructor refuses an option (an unknown key or a value
            of the wrong kind), listing the controller's options.
    """
    if overrides is not None and not (isinstance(overrides, dict) and all(isinstance(k, str) for k in overrides)):
        raise ConfigurationError(f"controller options must map option names to values, got {overrides!r}")
    options = dict(scenario.controller_options.get(name, {}))
    options.update(overrides or {})
    try:
        return make(name, **options)
    except ControllerOptionsError as exc:
        tuned = make(name, **scenario.controller_options.get(name, {}))
        valid = sorted({*tuned.options(), OBSERVER_OPTION, LEARN_OPTION})
        raise ControllerOptionsError(name, dict(overrides or {}), valid, exc.cause) from None
