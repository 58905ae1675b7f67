"""Exact inner products G[k, p] = <frame k, pattern p>: PyOpenCL (default) and numpy (reference).

Usage: ``engine = InnerProducts(patterns)`` with (P, H, W) binary, integer or float patterns, then
``G = engine(frames, "alp_binary_topdown")`` (or "uint8", "float"; optionally ``rows=(r0, r1)``)
gives G (F, P); ``backend="numpy"`` is the reference. See bench.compute.engine for the equations.
"""

from .engine import BACKENDS, InnerProducts, inner_products
from .inputs import COMPUTE_PACKINGS


def opencl_device_info(context=None) -> dict:
    """dict(platform=..., device=..., fp64=bool) of the default (or given) OpenCL context."""
    from .opencl import opencl_device_info as info

    return info(context)


__all__ = [
    "BACKENDS", "COMPUTE_PACKINGS", "InnerProducts", "inner_products", "opencl_device_info",
]
