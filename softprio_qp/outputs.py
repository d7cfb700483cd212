"""Where results go: one guard for every folder and file the program writes, checked before any
work starts (so no run is lost to an output it cannot write at its end).

A folder is written only if it is the one asked for and it is new, empty, or ``overwrite`` is
given — or, for a resumed run, it holds nothing but that run's own files (:func:`owned_by`).
Nothing is ever written outside it; a name read from a file (a checkpoint's ``out``, a suite's
``name``) is checked by the same rules as one typed on the command line.
"""

from __future__ import annotations

import contextlib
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
    refuse_dangling(path, what)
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
    refuse_dangling(target, what)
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


def refuse_dangling(path: Path, what: str) -> None:
    """Refuse a symbolic link whose target does not exist: writing through it would create that
    target, wherever it points (the filesystem's root, say)."""
    if path.is_symlink() and not path.exists():
        raise ConfigurationError(
            f"{what} {path} is a symbolic link to {os.readlink(path)}, which does not exist: name a real folder"
        )


class FolderLock:
    """An advisory lock that one run holds on its output folder while it writes there: a second
    writer to the same folder is refused at once, with the holder's PID.

    The lock is a file beside the folder (``.NAME.softprio-lock`` in its parent: an export
    replaces its folder whole, and a lock inside would count as a file in it), locked with
    ``flock`` (the kernel releases it when the holder dies, ``kill -9`` included) and holding the
    holder's PID. Use it as a context manager.

    Args:
        folder: The output folder (it need not exist yet).
        what: The option's name, for the message (``--out``, ``--c``).

    Raises:
        ConfigurationError: On entering, when another process holds the folder.
    """

    def __init__(self, folder: str | Path, what: str = "--out") -> None:
        folder = Path(folder).resolve()
        self.path = folder.parent / f".{folder.name}.softprio-lock"
        self.folder, self.what = folder, what
        self._fd: int | None = None

    def __enter__(self) -> FolderLock:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise ConfigurationError(
                f"{self.what} {self.folder} is being written by another softprio run (PID {holder}): "
                "wait for it to end, or name another folder"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        import fcntl

        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)  # while held: the next writer starts on a new file
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None


def locked(folder: str | Path | None, what: str = "--out") -> contextlib.AbstractContextManager[object]:
    """:class:`FolderLock` on ``folder``, or nothing to hold when there is no folder."""
    return contextlib.nullcontext() if folder is None else FolderLock(folder, what)
