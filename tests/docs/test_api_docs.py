"""The API reference (docs/api, Sphinx + numpydoc) builds from the docstrings with every
warning an error."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.paths import REPO_ROOT

# not_under_mutants: the Sphinx build: a subprocess, minutes
pytestmark = pytest.mark.not_under_mutants

DOCS = REPO_ROOT / "docs" / "api"


def test_the_api_reference_builds_without_warnings(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-q", "-W", "-b", "html", str(DOCS),
                           str(tmp_path / "html")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    page = (tmp_path / "html" / "index.html").read_text(encoding="utf-8")
    for name in ("dmdbench.api.run", "RunSettings", "TrackingError", "read_run"):
        assert name in page
