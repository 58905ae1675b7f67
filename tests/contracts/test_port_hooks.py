"""The port classes are ABCs: a driver missing one ``_..._hw`` hook cannot be made."""

from __future__ import annotations

import inspect

import pytest
from dmdbench.contracts import ports

PORTS = (ports.Projector, ports.PatternDMD, ports.Detector)


def _hooks(port) -> set[str]:
    return set(port.__abstractmethods__)


@pytest.mark.parametrize("port", PORTS, ids=lambda p: p.__name__)
def test_every_hook_a_public_method_calls_is_abstract(port):
    called = set()
    for name, fn in inspect.getmembers(port, inspect.isfunction):
        if not name.startswith("_"):
            called |= {w for w in fn.__code__.co_names if w.startswith("_") and w.endswith("_hw")}
    optional = {"_set_gate_hw", "_gate_hw",  # a detector without a gate: whole slots only
                "_channels_hw"}  # one channel unless a driver reads a second detector
    assert called - optional <= _hooks(port)
    assert called - optional


@pytest.mark.parametrize("port", PORTS, ids=lambda p: p.__name__)
def test_a_driver_missing_any_one_hook_cannot_be_made(port):
    hooks = sorted(_hooks(port))

    def body(*_args, **_kwargs):
        return None

    complete = type("Complete", (port,), dict.fromkeys(hooks, body))
    complete("x://")  # all hooks filled in: it is made
    for missing in hooks:
        partial = type("Partial", (port,), {h: body for h in hooks if h != missing})
        with pytest.raises(TypeError, match=missing):
            partial("x://")


def test_the_real_drivers_fill_in_every_hook():
    from dmdbench.bench.instruments import emulated
    from dmdbench.controller.drivers import alp, serial, spcm

    drivers = (emulated.EmulatedProjector, emulated.EmulatedPatternDMD,
               emulated.EmulatedDetector, serial.SerialProjector, serial.SerialPatternDMD,
               serial.SerialDetector, alp.AlpProjector, alp.AlpPatternDMD, spcm.SpcmDetector)
    for driver in drivers:
        assert not driver.__abstractmethods__, (driver.__name__, driver.__abstractmethods__)
