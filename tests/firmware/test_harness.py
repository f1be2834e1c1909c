"""The firmware harness: each build starts on a free instance number, speaks MAVLink, and is stopped."""

from __future__ import annotations

from pymavlink import mavutil

from tests.firmware import harness


def _heartbeat(url: str, timeout_s: float):
    conn = mavutil.mavlink_connection(url, source_system=245, source_component=191)
    try:
        return conn.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout_s)
    finally:
        conn.close()


def test_px4_sih_starts_speaks_mavlink_and_stops(px4_build, tmp_path):
    fw = harness.start_px4(px4_build, tmp_path / "px4")
    try:
        hb = _heartbeat(fw.url, 10.0)
        assert hb is not None, fw.log()[-2000:]
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    finally:
        fw.stop()
    assert not fw.alive()


def test_arducopter_starts_speaks_mavlink_and_stops(arducopter_build, tmp_path):
    fw = harness.start_arducopter(arducopter_build, tmp_path / "apm")
    try:
        hb = _heartbeat(fw.url, 20.0)
        assert hb is not None, fw.log()[-2000:]
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    finally:
        fw.stop()
    assert not fw.alive()


def test_two_instances_take_distinct_numbers(px4_build, tmp_path):
    a = harness.start_px4(px4_build, tmp_path / "a")
    try:
        b = harness.start_px4(px4_build, tmp_path / "b")
        try:
            assert a.instance != b.instance and a.url != b.url
        finally:
            b.stop()
    finally:
        a.stop()


def test_missing_firmware_gives_a_reason(monkeypatch, tmp_path):
    monkeypatch.setenv("FLIGHTCTL_PX4_BIN", str(tmp_path / "nope" / "px4"))
    assert harness.find_px4() is None
    assert "FLIGHTCTL_PX4_BIN" in harness.missing_reason("px4")
