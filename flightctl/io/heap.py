"""The garbage collector and a real-time loop: freeze the heap before the flight (:func:`frozen_heap`).

Why: a full (generation-2) pass of CPython's collector walks every tracked object while holding the interpreter
lock, so no thread of the process runs meanwhile. A warmed companion tracks about 150,000 objects (numpy, numba's
dispatchers, pymavlink's dialect, the flight's modules), and one pass over them costs 40-150 ms of CPU on a
2-core machine, longer beside other work: in a Dask worker such passes held the 200 Hz loop for 290-480 ms, past
the 0.3 s PX4 waits for a setpoint before its offboard-loss failsafe (COM_OF_LOSS_T; docs/real-drone.md §13).
:func:`gc.freeze` moves every object alive into a permanent generation that later passes skip; a pass then walks
only what the flight allocated since (a few thousand objects, about 1 ms).
"""

from __future__ import annotations

import gc
from contextlib import contextmanager

__all__ = ["freeze_heap", "frozen_heap"]


def freeze_heap() -> int:
    """Collect once, then freeze every object left (:func:`gc.freeze`); returns how many are frozen. Frozen
    objects are never collected: undo it with :func:`gc.unfreeze` once the real-time work is done."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


@contextmanager
def frozen_heap(enabled: bool = True):
    """Within the block, the heap as it was at entry is frozen (:func:`freeze_heap`), and thawed at exit.

    A process that froze objects itself before (``gc.get_freeze_count() > 0``) is left alone, so that the exit
    does not undo its freeze; so is everything when ``enabled`` is false."""
    mine = enabled and not gc.get_freeze_count()
    if mine:
        freeze_heap()
    try:
        yield
    finally:
        if mine:
            gc.unfreeze()
