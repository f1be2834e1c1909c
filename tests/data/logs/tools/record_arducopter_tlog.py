"""Record a .tlog of the real ArduCopter SITL the way a ground station does: streams requested with
REQUEST_DATA_STREAM (Mission Planner's and MAVProxy's way; RAW_SENSORS gives RAW_IMU, SCALED_IMU2/3 and
SCALED_PRESSURE/2/3), a GUIDED take-off to 5 m, a few position moves, then LAND; every packet in both
directions written by pymavlink's own .tlog logger (``mavutil`` ``setup_logfile``).

Usage (the firmware must be running: start-arducopter 3 /tmp/ac3)::

    python tests/data/logs/tools/record_arducopter_tlog.py tcp:127.0.0.1:5790 out.tlog --raw-hz 50

It drives the vehicle with pymavlink only (not flightctl), so the log is what another program recorded.
"""

from __future__ import annotations

import argparse
import sys
import time

from pymavlink import mavutil


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("out")
    ap.add_argument("--raw-hz", type=int, default=50, help="RAW_SENSORS stream rate [Hz]")
    ap.add_argument("--other-hz", type=int, default=10, help="EXTRA1 / POSITION / EXTRA2 rates [Hz]")
    ap.add_argument("--ready-timeout", type=float, default=120.0)
    a = ap.parse_args(argv)
    m = mavutil.mavlink_connection(a.url, source_system=255, source_component=190)
    m.setup_logfile(a.out, mode="wb")
    m.wait_heartbeat(timeout=60)
    print("heartbeat from", m.target_system, m.target_component, flush=True)

    def streams():
        for sid, hz in ((mavutil.mavlink.MAV_DATA_STREAM_RAW_SENSORS, a.raw_hz),
                        (mavutil.mavlink.MAV_DATA_STREAM_EXTENDED_STATUS, 2),
                        (mavutil.mavlink.MAV_DATA_STREAM_EXTRA1, a.other_hz),
                        (mavutil.mavlink.MAV_DATA_STREAM_EXTRA2, a.other_hz),
                        (mavutil.mavlink.MAV_DATA_STREAM_POSITION, a.other_hz)):
            m.mav.request_data_stream_send(m.target_system, m.target_component, sid, hz, 1)

    def pump(seconds, until=None):
        t_end = time.monotonic() + seconds
        last_hb = 0.0
        while time.monotonic() < t_end:
            if time.monotonic() - last_hb > 1.0:
                m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                last_hb = time.monotonic()
            msg = m.recv_match(blocking=True, timeout=0.2)
            if msg is not None and until is not None and until(msg):
                return msg
        return None

    streams()
    t0 = time.monotonic()
    # ready: EKF using GPS (EKF_STATUS_REPORT flags: horizontal absolute position, bit 4)
    ok = pump(a.ready_timeout, lambda msg: msg.get_type() == "GPS_RAW_INT" and msg.fix_type >= 3
              and time.monotonic() - t0 > 30)
    if ok is None:
        print("not ready", file=sys.stderr)
        return 1
    streams()
    m.set_mode("GUIDED")
    pump(2)
    for attempt in range(20):
        m.arducopter_arm()
        if pump(2, lambda msg: msg.get_type() == "HEARTBEAT" and msg.type != 6
                and msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
            break
        pump(3)
    else:
        print("arming failed", file=sys.stderr)
        return 1
    print("armed", flush=True)
    m.mav.command_long_send(m.target_system, m.target_component, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF,
                            0, 0, 0, 0, 0, 0, 0, 5.0)
    pump(12)
    for n, e in ((5.0, 0.0), (5.0, 5.0), (0.0, 0.0)):          # local NED position targets, 5 m up
        m.mav.set_position_target_local_ned_send(0, m.target_system, m.target_component,
                                                 mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                 n, e, -5.0, 0, 0, 0, 0, 0, 0, 0, 0)
        pump(8)
    m.set_mode("LAND")
    pump(15)
    print("done", flush=True)
    m.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
