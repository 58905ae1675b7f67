"""Where the tests find the repository: its root and the tests' own folder (one place, so
that a test file's depth in tests/ does not matter)."""

from pathlib import Path

TESTS = Path(__file__).resolve().parent
"""tests/: the shared helpers and their data files."""
REPO_ROOT = TESTS.parent
"""The checkout's root: docs/, benchmarks/, README.md and the source folders."""
