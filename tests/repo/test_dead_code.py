"""No dead code in the packages: vulture at 80 % confidence reports nothing."""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys

import pytest

from tests.paths import REPO_ROOT

# not_under_mutants: checks the source tree, which mutmut's trampolined copy is not
pytestmark = pytest.mark.not_under_mutants

ROOT = REPO_ROOT
PACKAGES = ["contracts", "sequences", "bench", "controller", "dmdbench"]


def test_vulture_finds_nothing_at_80_percent():
    exe = shutil.which("vulture") or str(pathlib.Path(sys.executable).with_name("vulture"))
    done = subprocess.run([exe, "--min-confidence", "80", *PACKAGES], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stdout == "", done.stdout + done.stderr
