"""The C compiler the package builds with: the compiled rollouts, the GHC's hand-written C when it
runs in-process, and the exported controllers."""

from __future__ import annotations

import os
import shutil


def compiler() -> str | None:
    """The C compiler the backend uses (``$CC``, else ``gcc``/``cc`` on the path), or ``None``."""
    for candidate in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if candidate and shutil.which(candidate):
            return candidate
    return None
