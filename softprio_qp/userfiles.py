"""Files a user hands the program, read as data: JSON and NumPy arrays, never a pickle.

Every failure — a missing or unreadable file, bytes that are not UTF-8, JSON that does not
parse, an archive holding objects, a field of the wrong type — is one
:class:`~softprio_qp.errors.ConfigurationError` naming the file and what was expected.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigurationError


def read_json(path: str | Path, what: str) -> Any:
    """The parsed JSON of ``path`` (``what`` says what the file should be, for the message)."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigurationError(f"no {what} at {path}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigurationError(f"{path} is not a readable {what}: {exc}") from None


def read_arrays(path: str | Path, what: str) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` archive (objects refused: nothing is unpickled)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            return {key: np.array(archive[key]) for key in archive.files}
    except FileNotFoundError:
        raise ConfigurationError(f"no {what} at {path}") from None
    except (OSError, ValueError, EOFError) as exc:  # not a zip, truncated, object arrays
        raise ConfigurationError(f"{path} is not a readable {what}: {exc}") from None


def read_array(path: str | Path, what: str) -> np.ndarray:
    """The array of an ``.npy`` file (objects refused)."""
    path = Path(path)
    try:
        return np.asarray(np.load(path, allow_pickle=False))
    except FileNotFoundError:
        raise ConfigurationError(f"no {what} at {path}") from None
    except (OSError, ValueError, EOFError) as exc:
        raise ConfigurationError(f"{path} is not a readable {what}: {exc}") from None


def number_vector(value: Any, what: str) -> np.ndarray:
    """``value`` as a 1-D float vector, or an error saying ``what`` must be a list of numbers."""
    if isinstance(value, (bool, str)) or (
        isinstance(value, list) and not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise ConfigurationError(f"{what} must be a list of numbers")
    try:
        vector = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{what} must be a list of numbers") from None
    if vector.ndim != 1:
        raise ConfigurationError(f"{what} must be a flat list of numbers, got shape {vector.shape}")
    return vector


def field(data: Any, key: str, kind: type | tuple[type, ...], where: str) -> Any:
    """``data[key]`` checked to be a ``kind`` (an integer is a float too, a bool is neither);
    the error names ``where`` and the key."""
    if not isinstance(data, dict) or key not in data:
        raise ConfigurationError(f"{where} has no {key!r}")
    value = data[key]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (isinstance(value, bool) and bool not in _kinds(kind)):
        raise ConfigurationError(f"{where}: {key!r} has the wrong type ({type(value).__name__})")
    return value


def _kinds(kind: type | tuple[type, ...]) -> tuple[type, ...]:
    return kind if isinstance(kind, tuple) else (kind,)
