"""Sphinx configuration of the vsa-collision documentation (``make docs``)."""

from __future__ import annotations

import importlib
import inspect
import os
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path[:0] = [str(ROOT), str(DOCS)]  # the packages; cmdparsers (the commands page)
# the notebooks and the gallery run at a small scale, on one thread per pool
os.environ.setdefault("VSA_NOTEBOOK_SCALE", "0.05")
os.environ.setdefault("VSA_NOTEBOOK_DATA", str(DOCS / "_build" / "notebook_data"))  # one dataset, both notebooks
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])

import vsadyn

project = "vsa-collision"
author = "the vsa-collision authors"
copyright = "the vsa-collision authors, BSD-3-Clause"
release = version = vsadyn.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinxarg.ext",
    "sphinx_gallery.gen_gallery",
    "myst_nb",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "examples/README.rst", "auto_examples/*.ipynb",
                    "auto_examples/*.py", "auto_examples/*.zip", "auto_examples/*.json", "auto_examples/*.md5"]
templates_path = ["_templates"]
default_role = "py:obj"  # `name` in a docstring is a cross-reference, as numpydoc writes them
suppress_warnings = ["myst.header"]

# ----------------------------------------------------------------------------- API reference from __all__
PACKAGES = {
    "vsadyn": "The foundation: recordings, datasets, the arm model, the detector protocol, errors.",
    "vsadyn.metrics": "The common evaluation of every detector.",
    "vsadyn.io": "Readers of real recordings and tables.",
    "vsadyn.sim": "The simulator of the two-link DVSA arm.",
    "identification": "Identification of a robot's model from collision-free data.",
    "observers": "Model-based detectors: momentum and Kalman observers, thresholds, adaptive detectors.",
    "learned": "Learned detectors: MAD-CNN and its family, the torque estimator, export.",
}


def public_names(package: str) -> list[str]:
    """The names of ``package.__all__``, in their order."""
    return list(importlib.import_module(package).__all__)


def write_api_pages() -> None:
    """One page per package listing every name of its ``__all__`` (docs/api/, not tracked)."""
    out = DOCS / "api"
    out.mkdir(exist_ok=True)
    for package, blurb in PACKAGES.items():
        lines = [f"``{package}``", "=" * (len(package) + 4), "", blurb, "",
                 f".. automodule:: {package}", "   :no-members:", "",
                 f".. currentmodule:: {package}", "", ".. autosummary::", "   :toctree: generated", ""]
        lines += [f"   {name}" for name in public_names(package)]
        text = "\n".join(lines) + "\n"
        path = out / f"{package}.rst"
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


write_api_pages()
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"members": False}
autodoc_typehints = "none"  # the numpydoc sections say the types, shapes and units
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False

# ----------------------------------------------------------------------------- notebooks
# the notebooks live in notebooks/ (run by the tests); the site renders copies executed at a small scale
NB_SRC, NB_DST = ROOT / "notebooks", DOCS / "notebooks"
NB_DST.mkdir(exist_ok=True)
for nb in sorted(NB_SRC.glob("*.ipynb")):
    dst = NB_DST / nb.name
    if not dst.exists() or dst.read_bytes() != nb.read_bytes():
        shutil.copyfile(nb, dst)
nb_execution_mode = os.environ.get("VSA_DOCS_NB_EXECUTION", "cache")
nb_execution_timeout = 300
nb_execution_raise_on_error = True
nb_execution_cache_path = str(DOCS / "_build" / "jupyter_cache")
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3

# ----------------------------------------------------------------------------- gallery
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "ignore_pattern": r"__init__\.py|mydetectors\.py",  # the example's own detector module, imported by it
    "matplotlib_animations": False,
    "show_memory": False,
    "min_reported_time": 1,
}

# ----------------------------------------------------------------------------- HTML
html_theme = "pydata_sphinx_theme"
html_title = f"vsa-collision {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_static_path = []
html_show_sourcelink = False


def _attr_comment(name: str, obj: object) -> list[str]:
    """The ``#:`` comment of a constant in the module that defines it (a package re-exports it)."""
    from sphinx.errors import PycodeError
    from sphinx.pycode import ModuleAnalyzer

    short, top = name.rsplit(".", 1)[-1], name.split(".")[0]
    for modname, mod in sorted(sys.modules.items()):
        if not (modname == top or modname.startswith(top + ".")) or getattr(mod, short, None) is not obj:
            continue
        try:
            docs = ModuleAnalyzer.for_module(modname).find_attr_docs()
        except PycodeError:  # a module without source
            docs = {}
        if ("", short) in docs:
            return list(docs[("", short)])
    return []


def _flat(text: str) -> str:
    return " ".join(text.split())[:200]


def _constant_docstrings(app, what, name, obj, options, lines):
    """A re-exported constant shows its ``#:`` comment, never its type's docstring (ndarray's, tuple's)."""
    own = getattr(obj, "__doc__", None)  # a constant's __doc__ is its type's
    if what == "data" and lines and isinstance(own, str) and _flat("\n".join(lines)) == _flat(inspect.cleandoc(own)):
        lines[:] = _attr_comment(name, obj)


# ----------------------------------------------------------------------------- tables rendered from the summary
def _check_summary_blocks(app) -> None:
    """The headline's tables of the README and the pages are the summary's (`studies.summary`); a warning, so an
    error under ``-W``, where one differs."""
    from sphinx.util import logging

    from studies.summary import load_summary, render_files

    stale = render_files(load_summary(DOCS / "_data" / "summary.json"), ROOT, check=True)
    for block in stale:
        logging.getLogger(__name__).warning(f"{block}: differs from docs/_data/summary.json; run "
                                            "python -m studies.summary render")


def setup(app):
    app.connect("autodoc-process-docstring", _constant_docstrings, priority=100)
    app.connect("builder-inited", _check_summary_blocks)
