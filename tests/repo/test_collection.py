"""Collecting the tests leaves no OpenCL context behind.

mutmut's fork server collects the tests once and forks a child per mutant; a process that
holds an OpenCL context when it forks hands its children a device whose worker threads do not
exist in them, and the children wait forever (seen: every mutant hung). So no test module may
create a context at import or collection (a ``skipif(not available())`` at module level did);
they ask for the device when a test runs.

For the same reason no memoised function of the project may be filled at collection: every
forked mutant would inherit the result the unmutated code made (the moment patterns, a
rendered preset) and its own mutated code would never run.

What it expects: collecting every test creates no OpenCL context (mutmut's fork server collects
once and forks a child per mutant: a context held across the fork hung every child); and fills
no memoised function of the project (each forked mutant would inherit the unmutated result)
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.paths import REPO_ROOT

# not_under_mutants: collects the tests in a subprocess, unmutated
pytestmark = pytest.mark.not_under_mutants

ROOT = REPO_ROOT

CHECK = """
import sys, pytest
code = pytest.main(["--collect-only", "-q", "-p", "no:cacheprovider", "tests"])
import dmdbench.bench.compute.opencl as engine
import dmdbench.sequences.raster as raster
print("contexts:", engine._CONTEXT is not None, "ctx" in raster._STATE)
from tests import memo_stats
filled = [f"{m.__name__}.{n}" for m, n, fn in memo_stats.memoised(memo_stats.project_modules())
          if fn.cache_info().currsize]
print("filled caches:", filled)
sys.exit(code)
"""


def test_collecting_every_test_creates_no_opencl_context(tmp_path):
    proc = subprocess.run([sys.executable, "-c", CHECK], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "contexts: False False" in proc.stdout, proc.stdout[-2000:]

    assert "filled caches: []" in proc.stdout, proc.stdout[-2000:]
