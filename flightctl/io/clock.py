"""The wall clock and the wait on a file descriptor: the only reads of time and the only ``select`` of a flight.

The live driver (:class:`flightctl.companion.Companion`) takes these as its defaults; every layer below it is
handed times as arguments, and a replay or a lockstep run replaces them with its own time.
"""

from __future__ import annotations

import select
import time

#: the monotonic clock [s] (the live driver's snapshots are taken from it)
monotonic_s = time.monotonic


def unix_us() -> int:
    """Unix time now [us] (read once per flight, to date the .tlog records)."""
    return time.time_ns() // 1000


def wait_readable(fd: int, timeout_s: float) -> None:
    """Wait up to timeout_s [s] until file descriptor ``fd`` is readable; without one (fd < 0), sleep up to 1 ms."""
    if fd >= 0:
        select.select([fd], [], [], timeout_s)
    else:
        time.sleep(min(timeout_s, 0.001))
