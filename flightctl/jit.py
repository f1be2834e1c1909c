"""Optional numba compilation of small numerical kernels (the simulator's RK4 step, the estimator's
covariance propagation and innovation gate).

``jit(fn)`` compiles ``fn`` with numba (nopython, cached on disk, GIL released) when numba is
installed, and returns ``fn`` unchanged otherwise, so that the same function runs as plain Python on
a broken install. numba is a dependency (docs/architecture.md, Dependencies); ``JIT`` says whether
it is in use.
"""

from __future__ import annotations

try:
    from numba import njit as _njit

    def jit(fn):
        """``fn`` compiled by numba (cache=True, nogil=True)."""
        disp = _njit(cache=True, nogil=True)(fn)
        _drop_unreadable_index(disp)
        return disp

    def _drop_unreadable_index(disp) -> None:
        """Delete ``disp``'s on-disk cache index if it cannot be read, so the kernel recompiles.

        numba checks an index's source stamp only after unpickling it, and an index written by older code
        can name a module that has since been renamed or removed: numba then raises ModuleNotFoundError at
        the first call instead of recompiling (seen after a ``git pull`` that renamed a kernel module; an
        upgrade in place leaves the old ``__pycache__`` behind too)."""
        import os

        cache_file = getattr(getattr(disp, "_cache", None), "_cache_file", None)
        if cache_file is None or not hasattr(cache_file, "_load_index"):
            return
        try:
            cache_file._load_index()
        except Exception:          # noqa: BLE001  (any unreadable index: numba would raise the same)
            try:
                os.remove(cache_file._index_path)
            except OSError:
                pass

    from numba.core import config as _config

    JIT = not _config.DISABLE_JIT    # NUMBA_DISABLE_JIT=1 runs the same functions as Python
    _NUMBA = True

    import math as _math

    import numpy as _np
    from numba.extending import overload as _overload

    @_overload(_math.fmod)
    def _fmod(x, y):
        """``math.fmod`` in compiled code (numba has none), as CPython computes it: the exact remainder
        with the dividend's sign (C ``fmod``, which is exact, so numpy's gives the same bits), and
        ValueError where CPython raises it (x infinite or y zero, neither NaN)."""
        def impl(x, y):
            if (_math.isinf(x) and not _math.isnan(y)) or (y == 0.0 and not _math.isnan(x)):
                raise ValueError("math domain error")
            return _np.fmod(x, y)
        return impl
except ImportError:  # pragma: no cover - numba is a dependency; this keeps a broken install usable
    def jit(fn):
        """``fn`` itself (numba is not installed)."""
        return fn

    JIT = False
    _NUMBA = False


def jit_calling(fn, **compiled):
    """``fn`` compiled with the module-level functions it calls replaced by compiled ones.

    numba can only call compiled functions from compiled code, so a pure function that calls other
    pure functions by their global names (``axis_law`` inside ``position_law``) is compiled here from
    a copy that sees ``compiled`` (name -> compiled function) in place of those names: the same code
    object, so the source stays the one written once. Without numba (``JIT`` False because numba is
    missing), ``fn`` itself.
    """
    import types

    if not _NUMBA:
        return fn
    missing = [name for name in compiled if name not in fn.__code__.co_names]
    if missing:
        raise ValueError(f"{fn.__qualname__} does not call {missing}")
    copy = types.FunctionType(fn.__code__, {**fn.__globals__, **compiled}, fn.__name__, fn.__defaults__,
                              fn.__closure__)
    copy.__qualname__, copy.__module__, copy.__doc__ = fn.__qualname__, fn.__module__, fn.__doc__
    return jit(copy)
