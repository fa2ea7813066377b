"""The API reference of cmmsd, from its docstrings (`make docs`; CI fails on a warning).

Every module is listed by autosummary, recursively from the package, so a new module
appears without editing this file; the generated stubs go under ``generated/`` (not
kept in git)."""

import cmmsd

project = "cmmsd"
release = cmmsd.__version__
extensions = ["sphinx.ext.autodoc", "sphinx.ext.autosummary", "sphinx.ext.napoleon"]
autosummary_generate = True
autosummary_imported_members = False
# a package's re-exports (its __all__) are documented where they are defined, once
autodoc_default_options = {"members": True, "undoc-members": False,
                           "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True  # a dataclass field documented once, not also as an attribute
html_theme = "alabaster"
exclude_patterns = ["_build"]
