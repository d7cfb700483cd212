"""Files a user hands the program, read as data: JSON and NumPy arrays, never a pickle.

Every failure — a missing or unreadable file, bytes that are not UTF-8, JSON that does not
parse, an archive holding objects, a field of the wrong type — is one
:class:`~softprio_qp.errors.ConfigurationError` naming the file and what was expected.
"""

from __future__ import annotations

import json
import math
import stat
import zipfile
from pathlib import Path
from typing import Any, cast

import numpy as np

from .errors import ConfigurationError

#: The largest JSON file a user hands over [bytes] (a checkpoint of 10 000 generations is ~50 MB).
MAX_JSON_BYTES = 256 * 2**20
#: The deepest nesting of lists and objects in such a file (the project's own files nest < 10).
MAX_JSON_DEPTH = 64
#: The largest array data an archive or an ``.npy`` file may hold once read [bytes].
MAX_ARRAY_BYTES = 4 * 2**30


def regular_file(path: str | Path, what: str) -> int:
    """The size of ``path`` after checking it is a regular file (a symlink followed): a folder,
    a FIFO, a device or a socket is refused before anything reads it (a FIFO would hang)."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise ConfigurationError(f"no {what} at {path}") from None
    except OSError as exc:
        raise ConfigurationError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(info.st_mode):
        raise ConfigurationError(f"{path} is a folder, not a {what}")
    if not stat.S_ISREG(info.st_mode):
        raise ConfigurationError(f"{path} is not a regular file (a FIFO, a device or a socket): expected a {what}")
    return int(info.st_size)


def _read_bytes(path: Path, what: str, limit: int) -> bytes:
    size = regular_file(path, what)
    if size > limit:
        raise ConfigurationError(f"{path} is too large for a {what} ({size} bytes, at most {limit})")
    try:
        with path.open("rb") as handle:
            content = handle.read(limit + 1)
    except OSError as exc:
        raise ConfigurationError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if len(content) > limit:  # it grew while being read
        raise ConfigurationError(f"{path} is too large for a {what} (more than {limit} bytes)")
    return content


def json_depth(value: Any) -> int:
    """How deeply lists and objects nest in ``value`` (a scalar: 0), without recursion."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is None:
            continue
        deepest = max(deepest, depth)
        stack.extend((child, depth + 1) for child in children)
    return deepest


def _not_json(constant: str) -> Any:
    raise ValueError(f"{constant} is not JSON (a number must be finite)")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text} is not a finite number")
    return value


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [k for k, _ in pairs]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    if repeated:
        raise ValueError(f"the key {repeated[0]!r} appears more than once in one object")
    return dict(pairs)


def parse_json(text: str, where: str, what: str) -> Any:
    """``text`` parsed as strict JSON, within :data:`MAX_JSON_DEPTH`: ``NaN`` and ``Infinity`` (which
    Python's json would read) and a key given twice in one object (whose first value it would drop)
    are refused; every failure one :class:`ConfigurationError` naming ``where``."""
    try:
        data = json.loads(text, parse_constant=_not_json, parse_float=_finite_float, object_pairs_hook=_unique_keys)
    except RecursionError:
        raise ConfigurationError(f"{where} is not a readable {what}: nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError, and an integer of more digits than Python converts
        raise ConfigurationError(f"{where} is not a readable {what}: {exc}") from None
    if json_depth(data) > MAX_JSON_DEPTH:
        raise ConfigurationError(f"{where} is not a readable {what}: nested deeper than {MAX_JSON_DEPTH} levels")
    return data


def read_json(path: str | Path, what: str) -> Any:
    """The parsed JSON of ``path`` (``what`` says what the file should be, for the message): a
    regular file of at most :data:`MAX_JSON_BYTES`, UTF-8, nested at most :data:`MAX_JSON_DEPTH`."""
    path = Path(path)
    content = _read_bytes(path, what, MAX_JSON_BYTES)
    try:
        text = content.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigurationError(f"{path} is not a readable {what}: {exc}") from None
    return parse_json(text, str(path), what)


def _npy_bytes(header: tuple[Any, ...]) -> int:
    shape, _, dtype = header
    count = 1
    for n in shape:
        count *= int(n)
    return cast("int", count * np.dtype(dtype).itemsize)


def _check_npy_header(handle: Any, where: str, what: str) -> None:
    """Refuse an ``.npy`` stream whose header promises more than :data:`MAX_ARRAY_BYTES` or an
    object array, before its data is read."""
    try:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            header = np.lib.format.read_array_header_1_0(handle)
        else:
            header = np.lib.format.read_array_header_2_0(handle)
    except (ValueError, OSError, EOFError) as exc:
        raise ConfigurationError(f"{where} is not a readable {what}: {exc}") from None
    if np.dtype(header[2]).hasobject:
        raise ConfigurationError(f"{where} is not a readable {what}: it holds Python objects (never unpickled)")
    if _npy_bytes(header) > MAX_ARRAY_BYTES:
        raise ConfigurationError(f"{where} is too large for a {what}: its header claims {_npy_bytes(header)} bytes")


def read_arrays(path: str | Path, what: str) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` archive: a regular file whose members hold at most
    :data:`MAX_ARRAY_BYTES` in all once decompressed (a zip bomb is refused before it is
    inflated); objects refused: nothing is unpickled."""
    path = Path(path)
    regular_file(path, what)
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
            if sum(m.file_size for m in members) > MAX_ARRAY_BYTES:
                raise ConfigurationError(f"{path} is too large for a {what} once decompressed")
            for member in members:
                with archive.open(member) as handle:
                    _check_npy_header(handle, f"{path} ({member.filename})", what)
        with np.load(path, allow_pickle=False) as npz:
            return {key: np.array(npz[key]) for key in npz.files}
    except ConfigurationError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, MemoryError) as exc:
        raise ConfigurationError(f"{path} is not a readable {what}: {exc}") from None


def read_array(path: str | Path, what: str) -> np.ndarray:
    """The array of an ``.npy`` file: a regular file whose header promises at most
    :data:`MAX_ARRAY_BYTES` (checked before the data is read); objects refused."""
    path = Path(path)
    regular_file(path, what)
    try:
        with path.open("rb") as handle:
            _check_npy_header(handle, str(path), what)
        return np.asarray(np.load(path, allow_pickle=False))
    except ConfigurationError:
        raise
    except (OSError, ValueError, EOFError, MemoryError) as exc:
        raise ConfigurationError(f"{path} is not a readable {what}: {exc}") from None


def number_vector(value: Any, what: str) -> np.ndarray:
    """``value`` as a 1-D float vector, or an error saying ``what`` must be a list of numbers."""
    if isinstance(value, (bool, str)) or (
        isinstance(value, list) and not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise ConfigurationError(f"{what} must be a list of numbers")
    try:
        vector = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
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
        try:
            value = float(value)
        except OverflowError:
            raise ConfigurationError(f"{where}: {key!r} is too large a number") from None
    if not isinstance(value, kind) or (isinstance(value, bool) and bool not in _kinds(kind)):
        raise ConfigurationError(f"{where}: {key!r} has the wrong type ({type(value).__name__})")
    return value


def _kinds(kind: type | tuple[type, ...]) -> tuple[type, ...]:
    return kind if isinstance(kind, tuple) else (kind,)


#: What every entry of a run's ``history`` holds (one per generation), all numbers.
HISTORY_KEYS = ("generation", "best", "mean", "best_so_far")


def history_entries(value: Any, where: str) -> list[dict[str, Any]]:
    """A run's ``history`` checked: a list of objects, each with the numbers of
    :data:`HISTORY_KEYS` (finite or not, never of the wrong type)."""
    if not isinstance(value, list) or not all(
        isinstance(h, dict)
        and all(isinstance(h.get(k), (int, float)) and not isinstance(h.get(k), bool) for k in HISTORY_KEYS)
        for h in value
    ):
        raise ConfigurationError(f"{where}: 'history' must be a list of objects with numbers {', '.join(HISTORY_KEYS)}")
    return value
