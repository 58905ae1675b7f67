"""Fixtures the controller's tests set up: small run files (tests/fakes.py) and the vendor
libraries' fakes installed for one test (tests/fakes_alp.py, tests/fakes_spcm.py)."""

from __future__ import annotations

import sys

import pytest

from tests import fakes, fakes_alp, fakes_spcm


@pytest.fixture
def small_run_writer():
    """A factory: ``small_run_writer(path, **kw)`` is a RunWriter of a one-line config and one
    8-mirror pattern (tests/fakes.py)."""
    return fakes.small_run_writer


@pytest.fixture
def left_running():
    """A factory: ``left_running(path, **attrs)`` leaves a closed run file at ``path`` whose
    status says "running", with ``attrs`` set (tests/fakes.py)."""
    return fakes.left_running


@pytest.fixture
def fake_alp(monkeypatch):
    """A factory: ``fake_alp(boards)`` is the fake ALP4 module over ``boards`` (serial number
    -> FakeBoard), installed as ``sys.modules["ALP4"]`` for the test."""

    def install(boards):
        module = fakes_alp.fake_alp4_module(boards)
        monkeypatch.setitem(sys.modules, "ALP4", module)
        return module

    return install


@pytest.fixture
def fake_spcm(monkeypatch):
    """A factory: ``fake_spcm(cards)`` is the fake spcm module over ``cards`` (device path ->
    FakeCard), installed as ``sys.modules["spcm"]`` for the test."""

    def install(cards):
        module = fakes_spcm.fake_spcm_module(cards)
        monkeypatch.setitem(sys.modules, "spcm", module)
        return module

    return install
