"""The live driver flies with its heap frozen (flightctl.io.heap): a wall-clock flight freezes what the warmed
process holds before it waits for the autopilot, so that a full pass of the garbage collector walks only what
the flight allocated since, and thaws it when the flight ends; a lockstep flight, whose time does not run while
the collector does, leaves the heap alone."""

from __future__ import annotations

import gc

from flightctl import api
from flightctl.companion import Companion
from flightctl.io.heap import frozen_heap


def _watch_ticks(monkeypatch) -> list:
    """The number of frozen objects at each tick of any Companion."""
    seen = []
    tick = Companion._tick

    def watched(self):
        seen.append(gc.get_freeze_count())
        tick(self)

    monkeypatch.setattr(Companion, "_tick", watched)
    return seen


def test_a_wall_clock_flight_ticks_on_a_frozen_heap_and_thaws_it_after(monkeypatch):
    from tests.campaign.harness import fly

    seen = _watch_ticks(monkeypatch)
    assert gc.get_freeze_count() == 0
    r = fly(profile=None, opts_kw={"dry_run": True, "dry_run_duration_s": 1.0})     # the companion's wall clock
    assert r.exit_code == 0 and r.summary.completed, r.summary.message
    assert len(seen) > 100
    # numpy, numba's dispatchers, pymavlink, the flight's modules: frozen before the first tick
    assert min(seen) > 50_000, min(seen)
    assert gc.get_freeze_count() == 0                 # this process goes on: thawed


def test_a_lockstep_flight_leaves_the_heap_alone(monkeypatch):
    seen = _watch_ticks(monkeypatch)
    with api.connect(sitl="in-process") as vehicle:
        s = vehicle.fly(profile="short")
    assert s.completed, s.message
    assert seen and set(seen) == {0}


def test_a_heap_frozen_by_the_process_itself_is_left_frozen():
    gc.freeze()
    try:
        n = gc.get_freeze_count()
        with frozen_heap():
            assert gc.get_freeze_count() == n         # not collected and frozen again
        assert gc.get_freeze_count() == n             # and not thawed by the block
    finally:
        gc.unfreeze()
    with frozen_heap(enabled=False):
        assert gc.get_freeze_count() == 0
