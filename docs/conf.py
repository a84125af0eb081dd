"""Sphinx configuration of the voroflock_env docs (``make docs``: ``sphinx-build -W docs build/docs``).

The reference pages are generated from the code at every build: :func:`setup` runs
``gen_reference.generate()`` on ``builder-inited``, which writes ``reference/_generated/*.rst``
(git-ignored); the tracked pages ``reference/*.rst`` include them.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
os.environ.setdefault("MPLBACKEND", "Agg")  # importing the package never needs a display
for path in (ROOT, DOCS):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import voroflock_env  # noqa: E402

# -- project -------------------------------------------------------------------------------
project = "voroflock_env"
author = "voroflock_env contributors"
copyright = "voroflock_env contributors"
release = voroflock_env.__version__
version = ".".join(release.split(".")[:2])

# -- general -------------------------------------------------------------------------------
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = [
    "_build",
    "benchmark",  # result folders: read by the pages, not pages themselves
    "gap",
    "reference/_generated",  # fragments included by reference/*.rst
    "**/*.py",
    "**/*.txt",
]
templates_path: list[str] = []
nitpicky = False
language = "en"

# -- autodoc / napoleon --------------------------------------------------------------------
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True  # defaults as written in the source, not their repr
autoclass_content = "class"
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False

# -- MyST ----------------------------------------------------------------------------------
myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3

# -- HTML ----------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"voroflock_env {release}"
html_static_path: list[str] = []
html_copy_source = False


def _generate(app) -> None:
    import gen_reference

    gen_reference.generate(DOCS / "reference" / "_generated")


def _resolve_lazy_export(app, env, node, contnode):
    """``voroflock_env.NAME`` (a lazily exported name) resolves to where NAME is documented."""
    target = node.get("reftarget", "")
    if node.get("refdomain") != "py" or not target.startswith("voroflock_env."):
        return None
    name = target.rsplit(".", 1)[-1]
    module = getattr(voroflock_env, "_EXPORTS", {}).get(name)
    if module is None or target != f"voroflock_env.{name}":  # a submodule's name: not ours
        return None
    domain = env.get_domain("py")
    found = [k for k in domain.objects if k.startswith("voroflock_env.") and k.endswith(f".{name}")]
    if len(found) > 1:  # several documented: the one in the module it is exported from
        found = [k for k in found if k.startswith(f"voroflock_env.{module}.")]
    if len(found) != 1:
        return None
    return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], found[0], node, contnode)


# napoleon reads the first line of an attribute's or property's docstring Google-style, as
# ``type: description``: "(N, 2) float64 actions in units of u_max: ..." would become the type
# "(N, 2) float64 actions in units of u_max".  The code is numpy-style throughout, and napoleon
# parses no sections in these docstrings, so they are kept as written.
_RAW_DOCSTRINGS: dict[int, list[str]] = {}


def _keep_attribute_docstring(app, what, name, obj, options, lines) -> None:
    if what in ("attribute", "property", "data"):
        _RAW_DOCSTRINGS[id(lines)] = list(lines)


def _restore_attribute_docstring(app, what, name, obj, options, lines) -> None:
    raw = _RAW_DOCSTRINGS.pop(id(lines), None)
    if raw is not None:
        lines[:] = raw


def setup(app):
    app.connect("builder-inited", _generate)
    app.connect("autodoc-process-docstring", _keep_attribute_docstring, priority=400)  # napoleon: 500
    app.connect("autodoc-process-docstring", _restore_attribute_docstring, priority=600)
    app.connect("missing-reference", _resolve_lazy_export)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
