"""Checks of ``softprio learn``'s options made before any work: an option that does not apply is
refused, not ignored; a resumed run keeps its own configuration."""

from __future__ import annotations

import argparse
from typing import Any

from .errors import SoftPrioError

#: What a checkpoint fixes, ``(flag, argument)``: ``--resume`` refuses a value other than the
#: default or the run's own.
RESUME_FIXED = (
    ("SCENARIO", "scenario"),
    ("--controller", "controller"),
    ("--option", "option"),
    ("--optimizer", "optimizer"),
    ("--optimizer-option", "optimizer_option"),
    ("--generations", "generations"),
    ("--popsize", "popsize"),
    ("--sigma0", "sigma0"),
    ("--seed", "seed"),
    ("--init", "init"),
    ("--restarts", "restarts"),
    ("--contexts", "contexts"),
    ("--context-mode", "context_mode"),
    ("--context-space", "context_space"),
    ("--aggregate", "aggregate"),
    ("--cvar-level", "cvar_level"),
)


def check_learn_options(args: argparse.Namespace) -> None:
    """Refuse, before any work, an option that does not apply or is out of range."""
    from .contexts import check_context_count

    if args.contexts is not None:
        check_context_count(args.contexts)
    elif args.aggregate != "mean" or args.cvar_level != 0.25 or args.context_space != "mission":
        raise SoftPrioError(
            "--aggregate, --cvar-level and --context-space apply to a run over contexts: give --contexts K"
        )
    if args.scheduler is not None and args.executor != "dask":
        raise SoftPrioError("--scheduler applies to --executor dask only")


def check_resume_options(args: argparse.Namespace, config: Any, defaults: dict[str, Any]) -> None:
    """Refuse an option that would change the resumed run (one equal to the run's own is fine)."""
    own = {
        "scenario": config.scenario.name, "controller": config.controller_name, "optimizer": config.optimizer,
        "generations": config.generations, "popsize": config.popsize, "sigma0": config.sigma0,
        "seed": config.seed, "init": config.init if isinstance(config.init, str) else None,
    }  # fmt: skip
    conflicting = [
        flag
        for flag, name in RESUME_FIXED
        if getattr(args, name) != defaults[name] and (name not in own or getattr(args, name) != own[name])
    ]
    if conflicting:  # the checkpoint fixes these: refuse rather than silently ignore them
        raise SoftPrioError(f"--resume continues the run as it was: {', '.join(conflicting)} cannot be changed")
