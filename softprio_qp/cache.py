"""The folder where the package keeps what it computes once per machine (compiled rollouts,
fitted covers)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """``$SOFTPRIO_CACHE``, else ``~/.cache/softprio_qp``."""
    root = os.environ.get("SOFTPRIO_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "softprio_qp"
