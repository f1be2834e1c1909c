"""TickSchedule: the one tick schedule every driver's wait runs on (flightctl.session.schedule)."""

from __future__ import annotations

from flightctl.session.schedule import TickSchedule


def test_ticks_one_period_apart_from_the_waits_start():
    s = TickSchedule(1_000, 5_000, anchored=True)
    due = [s.next_us]
    for tick_start in (1_000, 6_000, 11_000):
        s.ticked(tick_start)
        due.append(s.next_us)
    assert due == [1_000, 6_000, 11_000, 16_000]


def test_an_unanchored_schedule_restarts_at_the_first_message_once():
    s = TickSchedule(1_000, 5_000, anchored=False)
    s.anchor(None)                                    # nothing received yet: unchanged
    assert (s.next_us, s.anchored) == (1_000, False)
    s.anchor(2_345)
    assert (s.next_us, s.anchored) == (2_345, True)
    s.anchor(9_999)                                   # anchored: a later message changes nothing
    assert s.next_us == 2_345


def test_an_anchored_schedule_ignores_the_first_message():
    s = TickSchedule(1_000, 5_000, anchored=True)
    s.anchor(2_345)
    assert s.next_us == 1_000


def test_a_driver_that_fell_behind_resumes_without_a_burst():
    s = TickSchedule(0, 5_000, anchored=True)
    s.ticked(4_000)                 # on time: next at 5,000
    assert s.next_us == 5_000
    s.ticked(30_000)                # this tick ran 25 ms late: 10,000 < 30,000 - 5,000, so resume at 30,000
    assert s.next_us == 30_000
    s.ticked(34_000)                # less than a period behind: keep the phase
    assert s.next_us == 35_000
