"""Where results go: one guard for every folder and file the program writes, checked before any
work starts (so no run is lost to an output it cannot write at its end).

A folder is written only if it is the one asked for and it is new, empty, or ``overwrite`` is
given — or, for a resumed run, it holds nothing but that run's own files (:func:`owned_by`).
Nothing is ever written outside it; a name read from a file (a checkpoint's ``out``, a suite's
``name``) is checked by the same rules as one typed on the command line.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import cast

from .errors import ConfigurationError

#: What a checkpointed run's ``result.json`` records of its checkpoint (:func:`owned_by`).
CHECKPOINT_KEY = "checkpoint"
#: Files a checkpoint folder holds (:mod:`softprio_qp.checkpoint`).
CHECKPOINT_FILES = frozenset({"checkpoint.json", "checkpoint.npz"})


def writable_parent(path: Path, what: str) -> None:
    """Refuse ``path`` when the nearest existing folder above it cannot be written."""
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise ConfigurationError(f"{what} {path} cannot be created: {existing} is a file")
    if not os.access(existing, os.W_OK):
        raise ConfigurationError(f"{what} {path} cannot be written ({existing} is not writable)")


def check_folder(out: str | Path, marker: str, overwrite: bool, *, own: bool = False, what: str = "--out") -> Path:
    """``out``, checked as an output folder; its absolute path.

    Args:
        out: The folder.
        marker: The file that tells it holds a result already (``result.json``, ...).
        overwrite: The user asked to replace what is there.
        own: It holds only the files of the run being resumed (:func:`owned_by`).
        what: The option's name, for the message.

    Raises:
        ConfigurationError: When it is a file, holds a result (``marker``) or other files and
            neither ``overwrite`` nor ``own``, or cannot be written.
    """
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ConfigurationError(f"{what} {path} is a file, not a folder")
    if path.is_dir() and not (overwrite or own):
        if (path / marker).exists():
            raise ConfigurationError(
                f"{what} {path} already holds a run ({marker}): pass --overwrite to replace it, or another {what}"
            )
        if any(path.iterdir()):
            raise ConfigurationError(
                f"{what} {path} is a folder that holds other files: name a new or empty folder (or pass --overwrite)"
            )
    writable_parent(path, what)
    if path.is_dir() and not os.access(path, os.W_OK):
        raise ConfigurationError(f"{what} {path} cannot be written")
    return path.resolve()


def check_file(path: str | Path, what: str, *, overwrite: bool = True) -> Path:
    """``path``, checked as a file to write: not a folder, its folder writable, and (unless
    ``overwrite``) not already there."""
    target = Path(path)
    if target.is_dir():
        raise ConfigurationError(f"{what} {target} is a folder: name a file")
    if target.exists() and not overwrite:
        raise ConfigurationError(f"{what} {target} exists: pass --overwrite to replace it, or name another file")
    writable_parent(target.parent, what)
    return target


def owned_by(folder: str | Path, checkpoint: str | Path) -> bool:
    """Whether ``folder`` holds only what the run checkpointed in ``checkpoint`` wrote: nothing,
    its checkpoint files (``folder`` is the checkpoint folder), and a ``result.json`` /
    ``rollout.npz`` whose ``result.json`` names that checkpoint."""
    path, mine = Path(folder), str(Path(checkpoint).resolve())
    if not path.is_dir():
        return not path.exists()
    names = {p.name for p in path.iterdir()}
    allowed = {"result.json", "rollout.npz"} | (CHECKPOINT_FILES if path.resolve() == Path(mine) else set())
    if not names <= allowed:
        return False
    if "result.json" not in names:
        return "rollout.npz" not in names
    try:
        recorded = json.loads((path / "result.json").read_text(encoding="utf-8")).get(CHECKPOINT_KEY)
    except (OSError, ValueError, AttributeError, RecursionError):
        return False
    return cast("bool", recorded == mine)
