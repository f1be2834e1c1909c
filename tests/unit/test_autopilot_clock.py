"""The live driver's autopilot clock (flightctl.autopilot_clock): TIMESYNC answers taken by the driver, not the
session; the tick's autopilot time from the offset, else from the telemetry clock, kept increasing."""

from __future__ import annotations

from flightctl.autopilot_clock import AutopilotClock
from flightctl.companion import Companion, CompanionOptions
from flightctl.config import load_config
from flightctl.io.link import LinkSpec
from flightctl.mavlink import events as ev
from flightctl.types import AttitudeSample

CFG = load_config()


def test_the_offset_of_an_answer_gives_the_ticks_time_and_the_telemetry_lag():
    c = AutopilotClock("timesync", wall_offset_us=1_000_000)
    assert c.tick_time_us(5_000, None, None) is None                 # no telemetry yet
    assert c.tick_time_us(5_000, 70_000, None) == 70_000              # no answer yet: the telemetry clock
    ts1 = c.request(10_000)
    assert ts1 == 1_010_000_000 and c.request(20_000) is None        # Unix time [ns]; one request a second
    # answered 2 ms later (round trip 2 ms); the autopilot's clock read 90 ms at the midpoint (tc1 in ns)
    c.on_timesync(90_000_000, ts1, 12_000, telemetry_now_us=85_000)
    # the autopilot's time at our 12 ms (1 ms after the midpoint) is 91 ms
    assert c.tick_time_us(12_000, 85_000, None) == 91_000
    assert c.lag_us == [6_000]                                       # the telemetry clock ran 6 ms behind
    assert c.tick_time_us(12_000, 85_000, 95_000) == 95_001          # never before the last tick
    c.on_timesync(1, 42, 13_000, 85_000)                             # someone else's answer: counted, no move
    s = c.summary()
    assert s["clock"] == "timesync" and s["requests"] == 1 and s["replies"] == 1 and s["unmatched"] == 1
    assert s["rtt_ms_p50"] == 2.0 and s["telemetry_clock_lag_ms_max"] == 6.0


def test_the_telemetry_clock_mode_never_takes_the_offset():
    c = AutopilotClock("telemetry", wall_offset_us=0)
    ts1 = c.request(0)
    c.on_timesync(90_000_000, ts1, 2_000, telemetry_now_us=85_000)
    assert c.tick_time_us(2_000, 85_000, None) == 85_000
    assert c.summary()["clock"] == "telemetry"


class _NoLink:
    spec = LinkSpec("no link", 0, "memory")

    def recv(self):
        return None

    def send(self, data):
        pass

    def fileno(self):
        return -1


def test_the_live_driver_takes_timesync_answers_and_the_session_does_not():
    """A live driver routes the session's TIMESYNC events to its clock (FlightSession.route); in lockstep the
    session takes them (the period markers) and the driver has no autopilot clock."""
    t = [1_000_000]
    comp = Companion(CFG, _NoLink(), CompanionOptions(), clock=lambda: t[0] * 1e-6, wall_us=lambda: t[0],
                     clock_us=lambda: t[0], log=lambda _: None)
    s = comp.session
    s.now_us = 1_000_000
    s.on_event(AttitudeSample(50_000, (0.0, 0.0, 0.0)))
    ts1 = comp.autopilot_clock.request(1_000_000)
    s.now_us = 1_004_000
    s.on_event(ev.Timesync(60_000_000, ts1))
    assert comp.autopilot_clock.timesync.rtt_ns == [4_000_000] and s.marker_us is None
    # the autopilot read 60 ms at the exchange's midpoint, 2 ms ago: the offset's time, not the telemetry's
    assert comp._tick_time_us(1_004_000) == 60_000 + 2_000
    lock = Companion(CFG, _NoLink(), CompanionOptions(tick_source="telemetry"), clock=lambda: 0.0,
                     wall_us=lambda: 0, clock_us=lambda: 0, log=lambda _: None)
    assert lock.autopilot_clock is None
    lock.session.on_event(AttitudeSample(50_000, (0.0, 0.0, 0.0)))
    lock.session.on_event(ev.Timesync(0, 25_000_000))
    assert lock.session.marker_pending and lock._tick_time_us(0) == 25_000



def test_the_link_delay_is_half_the_quickest_of_the_last_two_round_trips():
    """One slow exchange (a freeze, a host's hiccup) does not move it; a link that slowed down does, at its second
    slow exchange."""
    from flightctl.autopilot_clock import DELAY_WINDOW, one_way_delay_us

    assert DELAY_WINDOW == 2
    c = AutopilotClock("timesync", wall_offset_us=0)
    assert c.delay_us() is None
    now = 0
    for rtt_us in (2_000, 2_400, 400_000, 2_200, 220_000, 230_000):      # a 0.4 s freeze, then 110 ms each way
        c.timesync.request_now()
        ts1 = c.request(now)
        c.on_timesync(5_000_000_000, ts1, now + rtt_us, telemetry_now_us=None)
        now += 1_000_000
    assert [one_way_delay_us(c.timesync.rtt_ns[:k + 1]) for k in range(6)] == [1_000, 1_000, 1_200, 1_100, 1_100,
                                                                               110_000]
    assert c.delay_us() == 110_000
    assert one_way_delay_us([]) is None and one_way_delay_us([5_000_000], window=1) == 2_500


def test_late_telemetry_asks_for_round_trips_at_most_four_a_second_and_only_then():
    """Once a second is the schedule (what a replay of an earlier recording sends); telemetry older than the bound
    on the TIMESYNC clock asks for one at once, every 0.25 s while it stays late."""
    from flightctl.autopilot_clock import PROBE_INTERVAL_US, TIMESYNC_INTERVAL_US

    assert (TIMESYNC_INTERVAL_US, PROBE_INTERVAL_US) == (1_000_000, 250_000)
    c = AutopilotClock("timesync", wall_offset_us=0, probe_lag_us=60_000)
    ts1 = c.request(0, telemetry_now_us=None)
    c.on_timesync(1_000_000_000, ts1, 2_000, telemetry_now_us=None)        # offset: autopilot = ours + 999 ms
    fresh = lambda now: now + 999_000 - 10_000                              # noqa: E731 (10 ms old)
    late = lambda now: now + 999_000 - 110_000                              # noqa: E731 (110 ms old)
    sent = [now for now in range(5_000, 1_000_000, 5_000) if c.request(now, fresh(now)) is not None]
    assert sent == [] and c.probes == 0                                    # fresh: the schedule only
    c2 = AutopilotClock("timesync", wall_offset_us=0, probe_lag_us=60_000)
    ts1 = c2.request(0, telemetry_now_us=None)
    c2.on_timesync(1_000_000_000, ts1, 2_000, telemetry_now_us=None)
    sent = [now for now in range(300_000, 1_000_000, 5_000) if c2.request(now, late(now)) is not None]
    assert sent == [300_000, 550_000, 800_000] and c2.probes == 3
    none = AutopilotClock("timesync", wall_offset_us=0)                    # no probe_lag_us: the schedule only
    ts1 = none.request(0)
    none.on_timesync(1_000_000_000, ts1, 2_000, telemetry_now_us=None)
    assert all(none.request(now, late(now)) is None for now in range(5_000, 1_000_000, 5_000))
