"""The wall clock and the wait on a link: the only module of flightctl that reads ``time`` or calls ``select``.

Everything else is given its time (``t_us``, ``now_us``) or takes one of these functions as an argument, so
that a flight can run on a replay clock or on lockstep markers with the same code (docs/architecture.md §1).
``tests/unit/test_layers.py`` holds the rest of the package to that.
"""

from __future__ import annotations

import datetime
import select
import time


def monotonic() -> float:
    """Monotonic wall-clock time [s] (arbitrary origin; for intervals and schedules)."""
    return time.monotonic()


def perf_counter() -> float:
    """The highest-resolution monotonic clock [s] (arbitrary origin; for measuring how long work took)."""
    return time.perf_counter()


def wall_us() -> int:
    """Unix time [us] (for the .tlog's record times)."""
    return time.time_ns() // 1000


def utc_now() -> datetime.datetime:
    """The current UTC date and time (for names of record directories)."""
    return datetime.datetime.now(datetime.timezone.utc)


def sleep(seconds: float) -> None:
    """Sleep ``seconds`` [s] of wall time."""
    time.sleep(seconds)


def wait_readable(fd: int, timeout_s: float) -> None:
    """Wait up to ``timeout_s`` [s] until file descriptor ``fd`` is readable.

    A link without a descriptor (``fd < 0``: an in-memory link) cannot be waited on: sleep at most 1 ms
    instead, so that a caller polling it neither spins nor oversleeps its next tick.
    """
    if fd >= 0:
        select.select([fd], [], [], timeout_s)
    else:
        time.sleep(min(timeout_s, 0.001))
