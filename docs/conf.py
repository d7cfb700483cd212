"""Sphinx configuration of the softprio_qp documentation (``python -m sphinx -W docs docs/_build``).

Pages are Markdown (MyST); the API reference comes from the docstrings (autodoc, Google style
through napoleon), the command-line reference from the parsers themselves (sphinx-argparse).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from softprio_qp.version import __version__  # noqa: E402

project = "softprio_qp"
author = "softprio_qp developers"
copyright = "2026, softprio_qp developers"
version = release = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "sphinxarg.ext",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build", "img/*.txt"]
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True  # dataclass attributes once, as fields of their class
nitpicky = False

html_theme = "furo"
html_title = f"softprio_qp {version}"
html_static_path: list[str] = []
