"""Sphinx configuration of the API reference (built in CI with warnings as errors:
``python -m sphinx -W -b html docs/api docs/api/_build``)."""

project = "dmdbench"
extensions = ["sphinx.ext.autodoc", "numpydoc"]
numpydoc_show_class_members = False
numpydoc_validation_checks = set()
autodoc_member_order = "bysource"
autodoc_typehints = "none"
html_theme = "alabaster"
exclude_patterns = ["_build"]
suppress_warnings = ["config.cache"]
