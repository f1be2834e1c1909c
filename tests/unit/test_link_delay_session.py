"""The link-delay failsafe in a flight session (flightctl.session): the measured delay reaches the failsafe on a
live link (not in lockstep, where there is no link delay), and arming is refused with one line when the link is
already too slow before it. The flights themselves: tests/campaign/test_flight_faults.py (latency cases)."""

from __future__ import annotations

import pytest

from flightctl.config import load_config
from flightctl.session.flight import FlightSession
from flightctl.session.options import CompanionError, CompanionOptions

CFG = load_config()


def _session(tick_source: str = "wall") -> FlightSession:
    return FlightSession(CFG, CompanionOptions(tick_source=tick_source), log=lambda line: None)


def _check(s) -> list:
    """Run the pre-arm check (a generator of the sequence's steps) to its end; the steps it yielded."""
    return list(s.sequence._check_link_delay())


def test_arming_is_refused_on_a_link_slower_than_the_bound():
    s = _session()
    assert _check(s) == []                              # not measured yet: no check
    s.link_delay_us, s.link_round_trips = 60_000, 1
    assert _check(s) == []                              # at the bound: flown, on one round trip
    s.link_delay_us, s.link_round_trips = 107_000, 2
    with pytest.raises(CompanionError, match=r"^refusing to arm: link too slow: one-way delay 0\.107 s > 0\.060 s "):
        _check(s)


def test_one_slow_round_trip_waits_for_a_second_before_refusing():
    s = _session()
    s.link_delay_us, s.link_round_trips = 107_000, 1
    steps = s.sequence._check_link_delay()
    wait = next(steps)                                  # one exchange says too slow: ask for a second opinion
    assert wait.what == "measuring the link's delay" and wait.timeout_s == 3.0 and not wait.until()
    s.link_delay_us, s.link_round_trips = 2_000, 2      # the second round trip was quick
    assert wait.until()
    with pytest.raises(StopIteration):
        steps.send(True)                                # flown


def test_lockstep_has_no_link_delay_check():
    s = _session("telemetry")
    s.link_delay_us = 500_000                   # (nothing sets it in lockstep; even so, no check)
    assert _check(s) == []


@pytest.mark.parametrize("tick_source,expected", [("wall", 0.107), ("telemetry", None)])
def test_the_failsafe_gets_the_measured_delay_on_a_live_link_only(tick_source, expected, monkeypatch):
    s = _session(tick_source)
    s.link_delay_us = 107_000
    seen = []
    monkeypatch.setattr(s.failsafe, "update", lambda inp: seen.append(inp) or type(s.failsafe).update(s.failsafe, inp))
    s._failsafe_step(1_000_000, 1_000_000)
    assert seen and seen[0].link_delay_s == expected
