"""Sphinx configuration: ``python -m sphinx -W -b html docs docs/_build/html`` (``pip install -e ".[docs]"``).

The API pages come from the package's docstrings (autodoc, Google style through napoleon); the other pages
are Markdown (myst-parser). Nothing is fetched over the network (no intersphinx), so the build runs offline.
"""

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's package, installed or not

project = "torchrl-mega"
author = "torchrl-mega contributors"
copyright = "2026, torchrl-mega contributors"  # noqa: A001  (Sphinx's setting name)
release = version = "0.1.0"

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
html_theme = "furo"
html_title = "torchrl-mega"

# each module's __all__ is its public API, in that order; members come with their own docstrings
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
autodoc_inherit_docstrings = False  # an override with no docstring of its own (state_dict) is left out
napoleon_google_docstring = True
napoleon_numpy_docstring = False

myst_heading_anchors = 3  # links to a page's sections (RESULTS.md#speed)
myst_enable_extensions = ["colon_fence"]


def _drop_type_docstrings(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    # A constant (a key string, a tuple, a dict) has no docstring of its own: autodoc would show its type's
    # (str's, tuple's, ...). Its description is written in the API page instead.
    if what in ("data", "attribute") and obj.__doc__ and obj.__doc__ == type(obj).__doc__:
        lines.clear()


def setup(app: Any) -> None:
    app.connect("autodoc-process-docstring", _drop_type_docstrings)
