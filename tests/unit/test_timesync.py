"""TIMESYNC round trips and clock offset (flightctl.mavlink.timesync)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightctl.mavlink.timesync import TimesyncEstimator


def _exchange(ts: TimesyncEstimator, t_us: int, offset_us: int, up_us: int, down_us: int) -> bool:
    """One request at our time t_us over a link with the given one-way delays to an autopilot whose clock
    is ours + offset_us; returns whether the reply was taken."""
    ts1 = ts.request(t_us)
    tc1 = (t_us + up_us + offset_us) * 1000            # the autopilot's clock when it answers [ns]
    return ts.on_reply(tc1, ts1, t_us + up_us + down_us)


def test_round_trip_and_offset_of_a_symmetric_link():
    ts = TimesyncEstimator()
    assert ts.offset_ns is None and ts.autopilot_now_us(5) is None and ts.due(0)
    assert _exchange(ts, 1_000_000, offset_us=-250_000, up_us=6_000, down_us=6_000)
    assert ts.rtt_ns == [12_000_000]
    assert ts.offset_ns == -250_000_000
    assert ts.autopilot_now_us(2_000_000) == 1_750_000
    assert not ts.due(1_999_999) and ts.due(2_000_000)


@settings(max_examples=50, deadline=None)
@given(offset=st.integers(-10**9, 10**9), base=st.integers(0, 10**6), queue=st.lists(st.integers(0, 30_000), min_size=2,
                                                                                  max_size=20))
def test_the_quickest_exchange_gives_the_offset(offset, base, queue):
    """Queueing delays only add to a 2 ms each-way path: the offset comes from the quickest round trip, and
    is then exact (the path is symmetric), whatever the other exchanges' extra delays on either leg."""
    ts = TimesyncEstimator(window=len(queue) + 1)
    t = 10_000_000
    _exchange(ts, t, offset, 2_000, 2_000)             # one exchange without queueing
    for k, extra in enumerate(queue):
        t += 1_000_000
        up, down = (2_000 + extra, 2_000) if k % 2 else (2_000, 2_000 + extra)
        _exchange(ts, t, offset, up, down)
    assert min(ts.rtt_ns) == 4_000_000
    assert ts.offset_ns == offset * 1000


def test_replies_to_no_request_of_ours_are_counted_not_taken():
    ts = TimesyncEstimator(max_pending=2)
    assert not ts.on_reply(123, 456, 1000)                         # never asked
    first = ts.request(0)
    ts.request(1_000_000)
    ts.request(2_000_000)                                          # the first is forgotten
    assert not ts.on_reply(5_000_000_000, first, 2_100_000)
    assert ts.unmatched == 2 and ts.rtt_ns == [] and ts.requests == 3
    with pytest.raises(ValueError):
        TimesyncEstimator(interval_us=0)


def test_a_paused_autopilot_clock_is_followed_at_the_next_exchange():
    """An autopilot stopped for 0.4 s whose clock paused meanwhile (the bundled SITL under SIGSTOP): its clock
    is then 0.4 s behind. The exchanges before the freeze had the quickest round trips, so the shortest-
    round-trip rule alone kept their offset for the whole window (the companion's clock ran 0.4 s ahead
    of the telemetry); the causality bounds show the step, and the next exchange's offset is taken."""
    ts = TimesyncEstimator()
    t = 1_000_000
    for _ in range(10):
        _exchange(ts, t, offset_us=-5_000, up_us=100, down_us=100)
        t += 1_000_000
    assert ts.offset_ns == -5_000_000 and ts.steps == 0
    _exchange(ts, t, offset_us=-405_000, up_us=150, down_us=150)      # a slower round trip, after the pause
    assert ts.offset_ns == -405_000_000 and ts.steps == 1
    _exchange(ts, t + 1_000_000, offset_us=-405_000, up_us=140, down_us=160)
    assert ts.steps == 1 and abs(ts.offset_ns + 405_000_000) <= 10_000


def test_asymmetric_queueing_is_no_clock_step():
    """Queueing on one leg moves an exchange's offset by up to half its extra delay, always within its own
    causality bounds: never a step."""
    ts = TimesyncEstimator()
    t = 0
    for k in range(40):
        extra = (k * 7919) % 30_000
        up, down = (100 + extra, 100) if k % 2 else (100, 100 + extra)
        _exchange(ts, t, offset_us=123_456, up_us=up, down_us=down)
        t += 1_000_000
    assert ts.steps == 0 and abs(ts.offset_ns - 123_456_000) <= min(ts.rtt_ns[-16:]) // 2
