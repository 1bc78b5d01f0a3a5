"""Sphinx configuration of the torchrl-r2 documentation (``bash scripts/docs.sh`` builds it).

The build needs no network: no intersphinx inventories, no remote images, and
the theme's assets ship with it. Math is written as plain text (no MathJax).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS / "_ext"))
os.environ.setdefault("MUJOCO_GL", "egl")

import torchrl  # noqa: E402,F401  (torchrl before dm_control, in every process)

import torchrl_r2  # noqa: E402

project = "torchrl-r2"
author = "the torchrl-r2 authors"
copyright = "2026, the torchrl-r2 authors"
release = version = torchrl_r2.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.doctest",
    "sphinx.ext.viewcode",
    "myst_parser",
    "r2docs",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "figures/README.md"]
templates_path = ["_templates"]
root_doc = "index"

# Markdown pages (MyST): headings get anchors so that ``page.md#section`` links resolve.
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]

# API reference: one page per public object, generated from the autosummary tables of api/*.rst.
autosummary_generate = True
autodoc_member_order = "bysource"
autoclass_content = "class"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
# One "Parameters" list per object, so that ``a, b, c: text`` stays one entry.
napoleon_use_param = False
napoleon_use_keyword = False
# "Attributes:" sections rendered like "Args:" (one list, ``a, b: text`` kept together), not as
# attribute directives, which would clash with the properties autodoc documents.
napoleon_custom_sections = [("Attributes", "params_style")]

# ``sphinx-build -b doctest`` runs the tutorial's ``testcode`` blocks only: the docstring
# Examples already run under ``pytest --doctest-modules``, so plain ``>>>`` blocks are skipped.
doctest_test_doctest_blocks = ""
doctest_global_setup = "import torchrl  # before dm_control"

html_theme = "furo"
html_title = f"torchrl-r2 {release}"
html_static_path: list[str] = []
html_show_sphinx = False
