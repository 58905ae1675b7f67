"""sequences.raster without a usable OpenCL device: no platform, or a device without double
precision. The raster is then unavailable (the renderer stays on numpy), the reason is kept,
and it is asked once. No device is needed: pyopencl's context maker is replaced.

What it expects: no OpenCL platform, or a device without double precision: the raster
unavailable, the reason kept, asked once without prompting (pyopencl's context maker replaced,
no device needed); where pyopencl's first device has fp64 the raster is available on it (a
broken context would turn every raster test into a skip: ten context survivors did so)
"""

from __future__ import annotations

import types

import pyopencl
import pytest
from dmdbench.sequences import raster, shapes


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


def _first_device():
    """The device pyopencl's create_some_context(interactive=False) takes without
    PYOPENCL_CTX: the first platform's first device (None: no platform or no device)."""
    try:
        platforms = pyopencl.get_platforms()
        devices = platforms[0].get_devices() if platforms else []
    except pyopencl.Error:  # no ICD, or a platform without devices
        return None
    return devices[0] if devices else None


def test_the_raster_is_available_where_pyopencl_has_a_device_with_double_precision(fresh,
                                                                                   monkeypatch):
    """The raster tests skip without a device; this one says when they must not: a context
    that fails to be made (and so turns every raster test into a skip) fails here."""
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    device = _first_device()
    if device is None:
        pytest.skip("no OpenCL platform or device: the raster cannot be available")
    fp64 = "cl_khr_fp64" in device.extensions.split()
    assert raster.available() is fp64
    assert raster.available(None, raster.MAX_SS) is fp64
    assert raster.available(None, raster.MAX_SS + 1) is False
    for cls in (shapes.Disk, shapes.Rectangle, shapes.Ellipse):  # the convex ones raster.cl draws
        assert raster.available(types.SimpleNamespace(shape=object.__new__(cls))) is fp64
    assert raster.available(types.SimpleNamespace(shape=object.__new__(shapes.Sprite))) is False
    was = raster.use_device(False)
    try:
        assert raster.available() is False and raster.available(None, 1) is False
    finally:
        raster.use_device(was)
    assert raster.available() is fp64
    if fp64:
        cl, ctx, queue = raster._context()
        assert cl is pyopencl and ctx.devices[0].name == device.name
        assert queue.context == ctx and "why" not in fresh
        assert raster._context()[1] is ctx  # made once
    else:
        assert fresh["why"] == f"{device.name.strip()} has no double precision"
