"""What the ``softprio`` commands share: reading params files and ``--option`` values, building
the controller, the console and the progress bar."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import SoftPrioError

if TYPE_CHECKING:
    from rich.console import Console

    from .controllers import Controller
    from .scenarios import Scenario
from .userfiles import number_vector, read_array, read_json


def load_params(value: str) -> np.ndarray | str:
    if value == "manual":
        return value
    path = Path(value)
    if not path.exists():
        raise SoftPrioError(f"--params must be 'manual' or a file (result.json, .json list or .npy): {value} not found")
    if path.suffix == ".npy":
        return number_vector(read_array(path, "--params array (.npy)").tolist(), f"--params file {path}")
    content = read_json(path, "--params file (result.json or a JSON list)")  # a regular file (not a folder, a FIFO)
    if isinstance(content, dict):
        if "params" not in content:
            raise SoftPrioError(f"--params file {path} has no 'params' key")
        content = content["params"]
    return number_vector(content, f"--params file {path}")


def contexts_record(value: str) -> object:
    """The ``contexts`` entry of a ``--params`` result.json (``None`` for any other file)."""
    path = Path(value)
    if value == "manual" or path.suffix != ".json":
        return None
    content = read_json(path, "--params file (result.json or a JSON list)")
    return content.get("contexts") if isinstance(content, dict) else None


def check_learned_gain(value: str, options: dict[str, object]) -> None:
    """Refuse a ``--params`` result.json whose candidates end with a learned observer gain
    (``learn_observer_gain``) under options that do not learn one: naming the options to give.

    Raises:
        SoftPrioError: On such a file and options.
    """
    from .controllers.compensated import LEARN_OPTION, OBSERVER_OPTION

    path = Path(value)
    if value == "manual" or path.suffix != ".json" or options.get(LEARN_OPTION) is True:
        return
    content = read_json(path, "--params file (result.json or a JSON list)")
    run = content.get("controller_options") if isinstance(content, dict) else None
    if isinstance(run, dict) and run.get(LEARN_OPTION) is True:
        raise SoftPrioError(
            f"--params {value} ends with a learned observer gain (the run's {LEARN_OPTION}): give "
            f"--option {OBSERVER_OPTION}={run.get(OBSERVER_OPTION)} --option {LEARN_OPTION}=true, as the run did"
        )


def context_mode_of(value: str) -> str:
    """How ``--params`` maps to a context's profile: ``contextual`` for the result.json of a
    contextual run, else ``robust`` (one profile for every context)."""
    record = contexts_record(value)
    mode = record.get("mode") if isinstance(record, dict) else None
    return "contextual" if mode == "contextual" else "robust"


def console() -> Console:
    from rich.console import Console

    return Console(stderr=False, highlight=False, width=max(100, Console().width))


#: Words an option value may use for a boolean (``bool("no")`` would be True).
BOOLEANS = {"true": True, "yes": True, "on": True, "false": False, "no": False, "off": False}


def option_value(raw: str) -> object:
    """An ``--option`` value: JSON (numbers, lists, ``null``), a boolean word, else the string."""
    if raw.strip().lower() in BOOLEANS:
        return BOOLEANS[raw.strip().lower()]
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        return raw


def key_values(items: list[str] | None, flag: str) -> dict[str, object]:
    """``KEY=VALUE`` arguments of ``flag`` as a dictionary (values by :func:`option_value`)."""
    options: dict[str, object] = {}
    for item in items or []:
        if "=" not in item:
            raise SoftPrioError(f"{flag} must look like KEY=VALUE, got {item!r}")
        key, raw = item.split("=", 1)
        options[key] = option_value(raw)
    return options


def controller_options(args: argparse.Namespace) -> dict[str, object]:
    return key_values(args.option, "--option")


def make_controller(scenario: Scenario, name: str, extra: dict[str, object]) -> Controller:
    """The controller for the command line: a bad ``--option`` key or value is one line that
    names it and lists the controller's options."""
    from . import controllers

    try:
        return controllers.for_scenario(scenario, name, extra)
    except controllers.ControllerOptionsError as exc:
        given = ", ".join(f"{k}={v!r}" for k, v in extra.items())
        raise SoftPrioError(
            f"bad --option for controller {name!r} ({given}): {exc.cause}. Its options: {', '.join(exc.valid)}"
        ) from None


def progress_bar(out, quiet: bool):  # type: ignore[no-untyped-def]
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("[bold]{task.description}"),
        TextColumn("gen {task.completed:>3.0f}/{task.total:.0f}"),
        BarColumn(),
        TextColumn("best {task.fields[best]:>8}"),
        TextColumn("feasible {task.fields[feasible]:>4}"),
        TextColumn("{task.fields[rate]:>6} rollouts/s"),
        TimeElapsedColumn(),
        console=out,
        transient=False,
        disable=quiet,
    )


def check_out(out: Path, marker: str, overwrite: bool, own: bool = False) -> None:
    """Refuse, before any work, an output folder that is a file, holds a run (its ``marker``
    file) or other files unless ``overwrite`` (or ``own``: the resumed run's own), or cannot be
    written (:func:`softprio_qp.outputs.check_folder`)."""
    from .outputs import check_folder

    check_folder(out, marker, overwrite, own=own)


def scenario_table() -> Any:
    """The registered scenarios and their descriptions, as a rich table."""
    from rich.table import Table

    from . import scenarios

    table = Table(title="scenarios (softprio evaluate NAME)", show_lines=False)
    table.add_column("scenario")
    table.add_column("description")
    for name in scenarios.names():
        table.add_row(name, scenarios.make(name).description)
    return table
