"""sequences.raster without a usable OpenCL device: no platform, or a device without double
precision. The raster is then unavailable (the renderer stays on numpy), the reason is kept,
and it is asked once. No device is needed: pyopencl's context maker is replaced."""

from __future__ import annotations

import types

import pyopencl
import pytest

from sequences import raster


@pytest.fixture
def fresh(monkeypatch):
    """A process that has not asked for the raster's context yet."""
    monkeypatch.setattr(raster, "_STATE", {})
    return raster._STATE


def test_no_platform_leaves_the_raster_unavailable_with_the_reason(fresh, monkeypatch):
    asked = []

    def no_platform(interactive=None):
        asked.append(interactive)
        raise pyopencl.LogicError("clGetPlatformIDs failed: PLATFORM_NOT_FOUND_KHR")
    monkeypatch.setattr(pyopencl, "create_some_context", no_platform)
    assert raster._context() is None
    assert raster.available() is False and raster.available(None, 1) is False
    assert "no OpenCL device" in fresh["why"] and "PLATFORM_NOT_FOUND_KHR" in fresh["why"]
    assert asked == [False]  # once, never prompting


def test_a_device_without_double_precision_leaves_the_raster_unavailable(fresh, monkeypatch):
    device = types.SimpleNamespace(name=" Tiny GPU ", extensions="cl_khr_byte_addressable_store "
                                   "cl_khr_fp16")
    context = types.SimpleNamespace(devices=[device])
    monkeypatch.setattr(pyopencl, "create_some_context", lambda interactive=None: context)
    assert raster._context() is None
    assert raster.available() is False
    assert fresh["why"] == "Tiny GPU has no double precision"
