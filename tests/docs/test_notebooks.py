"""Every example notebook in docs/examples runs from top to bottom (a failing cell fails)."""

from __future__ import annotations

import nbformat
import pytest
from nbclient import NotebookClient

from tests.paths import REPO_ROOT

# not_under_mutants: the notebooks run in kernels: subprocesses, minutes
pytestmark = pytest.mark.not_under_mutants

NOTEBOOKS = sorted((REPO_ROOT / "docs" / "examples").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=120, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors


def test_there_is_a_notebook():
    assert NOTEBOOKS, "docs/examples holds the example notebooks"
