"""Unit tests of flightctl.safety.crash (each crash sign) and flightctl.safety.commands (retry until confirmed)."""

from __future__ import annotations

import math

import pytest

from flightctl.safety.commands import RetriedCommand
from flightctl.safety.crash import CrashDetector, tilt_deg


def test_tilt():
    assert tilt_deg(0.0, 0.0) == 0.0
    assert tilt_deg(math.pi, 0.0) == pytest.approx(180.0)
    assert tilt_deg(math.radians(30), 0.0) == pytest.approx(30.0)


def test_flip_is_a_crash_and_normal_flight_is_not():
    c = CrashDetector()
    for k in range(100):
        c.on_attitude(k, math.radians(20) * math.sin(k), math.radians(15))
        c.on_position(k, 1.0, 0.5)
    assert not c.crashed
    c.on_attitude(200, math.radians(100), 0.0)
    assert c.reason == "crash: tilt 100 deg > 80 deg" and c.t_us == 200
    c.on_attitude(300, math.pi, 0.0)                   # the first sign is kept
    assert c.reason == "crash: tilt 100 deg > 80 deg"


def test_impact_near_the_ground_is_a_crash_a_fast_descent_high_up_is_not():
    c = CrashDetector()
    c.on_position(1, 2.0, 3.0)          # 3 m/s down at 2 m: not (yet) an impact
    assert not c.crashed
    c.on_position(2, 0.1, 3.1)
    assert c.reason == "crash: impact at 3.1 m/s descent"


def test_the_autopilots_crash_statustext():
    c = CrashDetector()
    c.on_statustext("Landing detected")
    assert not c.crashed
    c.on_statustext("Crash detected, motors stopped")
    assert c.reason == "crash: autopilot: Crash detected, motors stopped"
    d = CrashDetector()
    d.on_statustext("Crash: Disarming: AngErr=31>30, Accel=0.2<3.0")        # ArduCopter's crash check
    assert d.crashed


def test_disarm_in_the_air_is_a_crash_unless_asked_or_on_the_ground():
    c = CrashDetector()
    c.on_position(1, 2.3, 0.0)
    c.on_armed(True, on_ground=False, disarm_requested=False)
    c.on_armed(False, on_ground=False, disarm_requested=False)
    assert c.reason == "crash: disarmed in the air (2.3 m above home)"
    for on_ground, asked in ((True, False), (False, True)):
        d = CrashDetector()
        d.on_armed(True, on_ground, asked)
        d.on_armed(False, on_ground, asked)
        assert not d.crashed
    e = CrashDetector()
    e.on_armed(False, on_ground=False, disarm_requested=False)        # never armed: nothing to say
    assert not e.crashed


def test_retried_command_resends_until_confirmed_at_its_interval():
    cmd = RetriedCommand("land", interval_us=500_000, timeout_us=3_000_000)
    assert cmd.start(0)
    sends = [t for t in range(0, 2_000_000, 5_000) if cmd.poll(t, confirmed=False)]
    assert sends == [500_000, 1_000_000, 1_500_000]          # every 0.5 s, not every 5 ms tick
    assert not cmd.start(2_000_000 - 5_000) and cmd.pending  # asking again does not send more often
    assert cmd.poll(2_000_000, confirmed=False)
    assert not cmd.poll(2_005_000, confirmed=True) and cmd.state == "confirmed"
    assert not cmd.poll(3_000_000, confirmed=False)          # confirmed: never again
    assert cmd.start(4_000_000) and cmd.sends == 1           # a new request starts afresh


def test_retried_command_gives_up_after_its_timeout():
    cmd = RetriedCommand("disarm", interval_us=1_000_000, timeout_us=3_000_000)
    assert cmd.start(0)
    n = sum(cmd.poll(t, False) for t in range(0, 10_000_000, 5_000))
    assert n == 2 and cmd.state == "expired"                 # at 1 s and 2 s; given up at 3 s
    with pytest.raises(ValueError):
        RetriedCommand("x", 0, 1)
