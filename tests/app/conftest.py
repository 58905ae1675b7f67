"""Fixtures the application's tests set up: the sweep's in-process cluster
(tests/sweep_helpers.py)."""

from __future__ import annotations

import pytest

from tests.sweep_helpers import threads_client


@pytest.fixture
def sweep_client():
    """A distributed Client on an in-process cluster of one worker thread, per test: its
    scheduler's threads use the random module, which hypothesis forbids while it draws (a
    module-wide cluster would run through the generated tests)."""
    with threads_client() as client:
        yield client
