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


def assert_close(got, want, rtol: float = 1e-12, atol: float = 1e-12, where="") -> None:
    """A compiled twin against the function it is compiled from: the same structure, bools, ints and strings
    exactly, every float within rtol (relative) or atol (absolute), NaN where NaN (numerical drift is what
    the tolerance allows and a failure shows; bit-for-bit equality is not required)."""
    import math

    if isinstance(got, (tuple, list)) or isinstance(want, (tuple, list)):
        assert isinstance(got, (tuple, list)) and isinstance(want, (tuple, list)) and len(got) == len(want), where
        for k, (g, w) in enumerate(zip(got, want)):
            assert_close(g, w, rtol, atol, f"{where}[{k}]")
        return
    if isinstance(got, bool) or isinstance(want, bool) or not isinstance(got, (int, float)):
        assert got == want, where
        return
    g, w = float(got), float(want)
    if math.isnan(w) or math.isnan(g):
        assert math.isnan(w) and math.isnan(g), (where, g, w)
        return
    assert g == w or abs(g - w) <= max(atol, rtol * abs(w)), (where, g, w)
