"""The state of a learning run, saved after every generation and loaded to resume it.

The state (configuration, optimiser with its random state, best so far, history) is pickled to
``DIR/checkpoint.pkl``, written atomically so a crash never leaves half a checkpoint. A resumed
run ends exactly where the uninterrupted run ends. A checkpoint is a pickle: load only the
ones your own runs wrote.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigurationError
from .records import Evaluation
from .run_config import RunConfig

#: File name of a checkpoint in its folder.
CHECKPOINT = "checkpoint.pkl"


@dataclass
class RunState:
    """Everything a checkpoint holds: the configuration and the progress of a run."""

    config: RunConfig
    optimizer: Any
    best_params: np.ndarray
    best_eval: Evaluation
    evaluations: int
    history: list[dict[str, float]]
    done: int
    initial_fitness: float
    manual_fitness: float | None
    elapsed_s: float


def save_checkpoint(folder: Path, state: RunState) -> None:
    """Write ``state`` to ``folder/checkpoint.pkl`` atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    partial = folder / f".{CHECKPOINT}.{os.getpid()}"
    partial.write_bytes(pickle.dumps(state))
    os.replace(partial, folder / CHECKPOINT)  # atomic: a crash never leaves half a checkpoint


def load_checkpoint(folder: str | Path) -> RunState:
    """The state saved in ``folder`` by a run with ``checkpoint=folder``.

    Raises:
        ConfigurationError: If there is no checkpoint there, or it is not one of this version.
    """
    path = Path(folder) / CHECKPOINT
    if not path.is_file():
        raise ConfigurationError(f"no checkpoint to resume in {folder} (expected {path})")
    state = pickle.loads(path.read_bytes())
    if not isinstance(state, RunState) or not isinstance(state.config, RunConfig):
        raise ConfigurationError(f"{path} is not a checkpoint of this softprio_qp version")
    return state
