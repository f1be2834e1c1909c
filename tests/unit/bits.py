"""Floats compared bit for bit (the tick kernels' tests): -0.0 and 0.0 differ, a NaN equals itself."""

from __future__ import annotations

import struct


def bits(x):
    """Every float of a nested tuple / list as its IEEE 754 bytes; anything else as it is."""
    if isinstance(x, float):
        return struct.pack("<d", x)
    if isinstance(x, (tuple, list)):
        return tuple(bits(v) for v in x)
    return x
