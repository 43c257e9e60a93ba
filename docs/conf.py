"""Sphinx configuration of the wmr-sym documentation site (``sphinx-build -W docs OUT``).

The pages are MyST Markdown, so the README's prose moved as it was. Theme: furo, a
maintained theme with a readable single-column layout and a sidebar of the whole tree, no
JavaScript framework and no build step of its own. The generated parts (the CLI from
argparse, the API from docstrings, the claim kinds, the robot-file fields, the layer
diagram from the import contracts) come from the code at build time: ``_ext/wmr_docs.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(HERE / "_ext"), str(ROOT)]  # the extension; derive/ from the checkout

project = "wmr-sym"
author = "wmr-sym contributors"
copyright = "wmr-sym contributors"  # noqa: A001
extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinxarg.ext",
    "wmr_docs",
]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
html_theme = "furo"
html_title = "wmr-sym"
html_static_path = ["_static"]
highlight_language = "none"
myst_heading_anchors = 3
# "wmr-sym: error: ..." lines and plain prose are not Python: no guessing at lexers
pygments_style = "sphinx"
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": False}
# the runtime's signatures name types of its layers; they need not be cross-referenced
nitpicky = False
napoleon_numpy_docstring = True
napoleon_google_docstring = False
# "--robot" in a help text is a flag, not an en dash; quotes stay as typed
smartquotes = False
