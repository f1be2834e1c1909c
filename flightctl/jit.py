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
        return _njit(cache=True, nogil=True)(fn)

    from numba.core import config as _config

    JIT = not _config.DISABLE_JIT    # NUMBA_DISABLE_JIT=1 runs the same functions as Python
except ImportError:  # pragma: no cover - numba is a dependency; this keeps a broken install usable
    def jit(fn):
        """``fn`` itself (numba is not installed)."""
        return fn

    JIT = False
