"""The companion announces itself: HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER / MAV_AUTOPILOT_INVALID, at 1 Hz on
a live link (routers, ground stations and the autopilots' per-link handling rely on it). Flown against the
bundled SITL at real time; the heartbeats are read back from the flight's .tlog."""

from pymavlink import mavutil

from flightctl.cli import main


def test_live_flight_sends_onboard_controller_heartbeat_at_1_hz(tmp_path):
    rec = tmp_path / "f"
    assert main(["--realtime", "--profile", "short", "--record", str(rec)]) == 0
    m = mavutil.mavlink_connection(str(rec / "flight.tlog"), dialect="common")
    ours, last_t = [], None
    while True:
        msg = m.recv_match(blocking=False)
        if msg is None:
            break
        last_t = msg._timestamp
        if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 245:
            ours.append(msg)
    assert len(ours) >= 8, len(ours)            # a 10 s mission plus the start-up and the landing
    assert all(h.type == 18 and h.autopilot == 8 and h.system_status == 4 for h in ours)
    gaps = [b._timestamp - a._timestamp for a, b in zip(ours, ours[1:])]
    assert all(0.9 <= g <= 1.2 for g in gaps), gaps
    assert last_t - ours[-1]._timestamp < 1.5          # kept up to the end of the flight
