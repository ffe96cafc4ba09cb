"""Sphinx configuration of the shiptrack documentation site.

Build: ``sphinx-build -W --keep-going -b html docs docs/_build/html`` (the ``docs``
extra installs what it needs). The markdown pages are read by MyST as they are; the
API reference is generated from the numpydoc docstrings (``docs/api/``); the gallery
(``examples/gallery/*.py``) is executed by sphinx-gallery at every build.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The checkout's package wins over any other installed copy.
sys.path.insert(0, str(ROOT / "src"))
os.environ.setdefault("MPLBACKEND", "Agg")

import shiptrack  # noqa: E402

project = "shiptrack"
author = "shiptrack contributors"
copyright = "2026, shiptrack contributors"
release = shiptrack.__version__
version = release

extensions = [
    "myst_parser",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints",
                    "auto_examples/*.ipynb", "auto_examples/*.py", "auto_examples/*.zip",
                    "auto_examples/*.json", "auto_examples/*.md5"]

# -- MyST: the markdown pages stay as they are --------------------------------------
myst_enable_extensions = ["colon_fence"]
myst_heading_anchors = 4          # the pages link to "#a-heading" anchors
suppress_warnings = [
    # The pages were written for GitHub's renderer, some with an H2 -> H4 step.
    "myst.header",
    # One link leaves the site (docs/reproducibility.md -> ../tests/TOLERANCES.md, a
    # markdown file Sphinx cannot hold); every relative link and anchor of the pages is
    # checked by tests/test_repo_meta.py instead.
    "myst.xref_missing",
]

# -- API reference -------------------------------------------------------------------
autosummary_generate = True
autodoc_default_options = {"members": True, "inherited-members": False}
autodoc_typehints = "none"        # numpydoc's Parameters sections carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

templates_path = ["_templates"]   # autosummary: a class or module page is its docstring

# -- The gallery, executed at every build --------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples" / "gallery"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",       # every plot_*.py runs
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": False,     # report every failing example, then fail (-W)
    "only_warn_on_example_error": False,
    "matplotlib_animations": True,
    "within_subsection_order": "FileNameSortKey",
    "reset_modules": ("matplotlib",),
    "show_memory": False,
}

# -- HTML ----------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"shiptrack {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_static_path: list[str] = []
