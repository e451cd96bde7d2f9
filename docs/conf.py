"""Sphinx configuration of the pyphia_lite documentation site (``make docs``).

The API pages (``api/*.rst``, one per package) are autodoc + numpydoc from the
docstrings; the tutorials are ``tutorials/*.ipynb`` (``docs/tutorials`` is a link to
the repository's folder), executed by myst-nb through a real Jupyter kernel and shown
with their outputs; ``design.md`` is the project's design notes, parsed by MyST.
``make docs`` builds with warnings as errors (``-W --keep-going``); the test suite
builds the same pages with ``-D nb_execution_mode=off`` (tests/test_docs.py: the
notebooks themselves run in tests/test_tutorials.py, through the same kind of kernel).
"""

import re
from pathlib import Path

import pyphia_lite

project = "pyphia_lite"
author = "the pyphia_lite authors"
copyright = "the pyphia_lite authors (MIT licence)"
release = version = pyphia_lite.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_nb",
]

exclude_patterns = ["_build", "tutorials/.ipynb_checkpoints", "**/.ipynb_checkpoints"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
html_theme = "alabaster"
html_title = f"pyphia_lite {version}"
html_theme_options = {"description": "SPH, Euler FVM and Lagrange FEM on one data format",
                      "fixed_sidebar": True}

# -- autodoc / numpydoc -------------------------------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"        # numpydoc's Parameters sections carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
nitpicky = True                   # every cross-reference must resolve: a broken one fails the build
# ... except the links from the pages to the benchmark tables (benchmarks/results/*.md, what
# the benchmark scripts write): they are not pages of the site (a clone and GitHub show them),
# and tests/test_docs.py checks that every relative link of README.md and docs/*.md names a
# file that exists
nitpick_ignore_regex = [("myst", re.escape(str(Path(__file__).resolve().parent.parent
                                                / "benchmarks" / "results")) + r"/.*")]

# -- MyST and the notebooks ---------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3
nb_execution_mode = "cache"               # re-run a notebook only when its code changed
nb_execution_cache_path = str(Path(__file__).parent / "_build" / ".jupyter_cache")
nb_execution_timeout = 600                # per cell, as tests/test_tutorials.py
nb_execution_raise_on_error = True        # a failing tutorial fails the build
nb_execution_in_temp = True               # files a notebook writes land in a temporary folder
nb_merge_streams = True
