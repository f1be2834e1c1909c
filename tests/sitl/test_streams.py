"""GPS_RAW_INT and VFR_HUD: streamed by default the way PX4 does, and by ArduPilot only when asked.

Ground stations fill their GPS and HUD widgets from these two messages, MAVSDK's ``telemetry.gps_info`` reads
GPS_RAW_INT, and log tools (pymavlink's mavflighttime) find the time in the air from its ground speed.
"""

from __future__ import annotations

import math

import pytest

from sitl.telemetry import EARTH_RADIUS_M
from tests.sitl.test_endpoint import Harness, of

PX4_ONBOARD_HZ = {"GPS_RAW_INT": 10, "VFR_HUD": 10}     # params/sitl.yaml, PX4's 'onboard' mode
PX4_NORMAL_HZ = {"GPS_RAW_INT": 1, "VFR_HUD": 4}        # PX4's 'normal' mode


def _rates(h: Harness, seconds: float) -> dict:
    msgs = h.step(seconds)
    return {name: len(of(msgs, name)) / seconds for name in ("GPS_RAW_INT", "VFR_HUD")}, msgs


@pytest.mark.parametrize("profile,expected", [("onboard", PX4_ONBOARD_HZ), ("normal", PX4_NORMAL_HZ)])
def test_px4_streams_gps_raw_int_and_vfr_hud_by_default(profile, expected):
    h = Harness(profile=profile)
    h.ep.poll(0)
    h.out()
    rates, msgs = _rates(h, 4.0)
    assert rates == pytest.approx(expected, abs=0.25)
    gps = of(msgs, "GPS_RAW_INT")[-1]
    home = h.cfg.sitl.home
    assert gps.fix_type == 3 and gps.satellites_visible > 0
    # on the ground at home: the fix is home within the position noise (a few cm)
    assert gps.lat * 1e-7 == pytest.approx(home.lat_deg, abs=math.degrees(0.2 / EARTH_RADIUS_M))
    assert gps.lon * 1e-7 == pytest.approx(home.lon_deg, abs=1e-5)
    assert gps.alt * 1e-3 == pytest.approx(home.alt_amsl_m, abs=0.5)
    assert gps.vel < 50 and gps.eph > 0 and gps.time_usec > 0
    hud = of(msgs, "VFR_HUD")[-1]
    assert hud.alt == pytest.approx(home.alt_amsl_m, abs=0.5)
    assert abs(hud.climb) < 0.5 and hud.groundspeed < 0.5 and hud.throttle == 0
    assert hud.heading == pytest.approx(h.cfg.sitl.home.heading_deg % 360, abs=3)


def test_vfr_hud_reports_throttle_and_climb_in_a_takeoff():
    h = Harness()
    h.command(400, 1)                              # arm (Hold), then NAV_TAKEOFF to MIS_TAKEOFF_ALT
    h.command(22, *([float("nan")] * 7))
    msgs = h.step(3.0)
    hud = of(msgs, "VFR_HUD")
    assert max(m.climb for m in hud) > 0.5
    assert 20 <= max(m.throttle for m in hud) <= 100
    gps = of(msgs, "GPS_RAW_INT")
    assert gps[-1].alt > gps[0].alt + 1000         # [mm]


def test_ardupilot_sends_neither_until_asked():
    h = Harness("sitl.autopilot=ardupilot")
    h.ep.poll(0)
    h.out()
    rates, _ = _rates(h, 3.0)
    assert rates == {"GPS_RAW_INT": 0.0, "VFR_HUD": 0.0}


def test_ardupilot_request_data_stream_starts_and_stops_each_group():
    h = Harness("sitl.autopilot=ardupilot")
    h.ep.poll(0)
    h.out()
    # MAV_DATA_STREAM_EXTENDED_STATUS (2) holds GPS_RAW_INT
    h.peer.mav.request_data_stream_send(1, 1, 2, 4, 1)
    h.feed()
    rates, _ = _rates(h, 3.0)
    assert rates == pytest.approx({"GPS_RAW_INT": 4.0, "VFR_HUD": 0.0}, abs=0.34)
    # MAV_DATA_STREAM_EXTRA2 (11) holds VFR_HUD
    h.peer.mav.request_data_stream_send(1, 1, 11, 5, 1)
    h.feed()
    rates, _ = _rates(h, 3.0)
    assert rates == pytest.approx({"GPS_RAW_INT": 4.0, "VFR_HUD": 5.0}, abs=0.34)
    # start_stop = 0 stops a group; MAV_DATA_STREAM_ALL (0) names both
    h.peer.mav.request_data_stream_send(1, 1, 0, 2, 0)
    h.feed()
    rates, _ = _rates(h, 2.0)
    assert rates == {"GPS_RAW_INT": 0.0, "VFR_HUD": 0.0}


def test_ardupilot_set_message_interval_also_starts_gps_raw_int():
    h = Harness("sitl.autopilot=ardupilot")
    h.command(511, 24, 200_000)            # GPS_RAW_INT every 0.2 s
    rates, _ = _rates(h, 2.0)
    assert rates["GPS_RAW_INT"] == pytest.approx(5.0, abs=0.5)


def test_px4_ignores_request_data_stream():
    h = Harness()
    h.ep.poll(0)
    h.out()
    h.peer.mav.request_data_stream_send(1, 1, 0, 1, 0)
    h.feed()
    rates, _ = _rates(h, 2.0)
    assert rates == pytest.approx(PX4_ONBOARD_HZ, abs=0.5)
    assert h.ep.counters.unsupported_msg == 0
