"""kill -9 of a real companion process flying the bundled ArduPilot SITL (a separate process, real time, over
UDP on 127.0.0.1) with body-rate setpoints (issue 17 F7): the vehicle must level and hold, not crash.

The companion's port is looked up by binding port 0 and closing it just before the SITL is started (a window in
which another process could take it; the test then fails at the companion's bind, it does not pass wrongly).

kill -9 of a real process is the point, so this runs in real time; what a loaded machine stretches is not
asserted: the kill goes in 1.3 s after the mission started on the vehicle's state (the autopilot's end of
spool-up: ArduCopter sends no takeoff text), about 1 s after lift-off; every wait is bounded, and
the vehicle is watched for 6 s of the SITL's own time (its ATTITUDE timestamps), not of the wall clock."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time

from tests.integration.test_companion import _Lines

_SITL = """
import sys
from flightctl.config import load_config
from sitl.server import SitlServer, UdpLinkSpec
cfg = load_config(overrides=["sitl.autopilot=ardupilot"])
SitlServer(cfg, lockstep=False, speed=1.0, udp_links=[UdpLinkSpec("offboard", "127.0.0.1", int(sys.argv[1]), 0,
           "onboard")], tcp_port=0, stats_interval_s=0.0, duration_s=float(sys.argv[2])).run()
"""


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_kill_9_of_the_companion_on_ardupilot_rates_output_levels_and_holds(tmp_path):
    from pymavlink import mavutil

    port = _free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    sitl = subprocess.Popen([sys.executable, "-c", _SITL, str(port), "600"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    comp = mon = None
    try:
        comp = subprocess.Popen([sys.executable, "-m", "flightctl", "--connect", f"udpin:127.0.0.1:{port}",
                                 "--no-record", "--output", "rates"], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        lines = _Lines(comp.stdout)
        assert lines.wait_for("offboard: flying", 180.0), "".join(lines.lines)
        # ArduCopter sends no takeoff text: the mission starts once the autopilot reports its spool-up done
        # (EXTENDED_SYS_STATE left ON_GROUND) and the vehicle lifts off about 0.3 s later (the SITL runs in real
        # time); the kill comes 1 s after that, where the old imitation's takeoff text put it
        time.sleep(1.3)                                   # mid-mission: in the air, on body-rate setpoints
        assert comp.poll() is None and not any("failsafe" in ln for ln in lines.lines), "".join(lines.lines)
        comp.send_signal(signal.SIGKILL)
        comp.wait(timeout=30)
        # listen where the companion listened: the SITL keeps sending there
        mon = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
        end = time.monotonic() + 120.0                    # a bound only: the watch is in the SITL's time
        max_tilt_deg, texts, armed, last_tilt = 0.0, [], None, None
        t0_ms = t_ms = None
        while time.monotonic() < end and (t0_ms is None or t_ms - t0_ms < 6000):
            m = mon.recv_match(blocking=True, timeout=0.5)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "ATTITUDE":
                t_ms = m.time_boot_ms
                t0_ms = t_ms if t0_ms is None else t0_ms
                last_tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(m.roll) * math.cos(m.pitch)))))
                max_tilt_deg = max(max_tilt_deg, last_tilt)
            elif kind == "STATUSTEXT":
                texts.append(m.text)
            elif kind == "HEARTBEAT" and m.get_srcSystem() == 1:
                armed = bool(m.base_mode & 128)
        assert t0_ms is not None and t_ms - t0_ms >= 6000, (t0_ms, t_ms)   # watched 6 s of the SITL's time
        assert not any("crash" in t.lower() for t in texts), texts
        # the GUID_TIMEOUT that levelled it is the one the companion set (its STATUSTEXT may come before the
        # monitor could listen, 0.2 s after the kill)
        guid_timeout = None
        for _ in range(20):
            mon.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
            m = mon.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is not None and m.param_id.rstrip("\x00") == "GUID_TIMEOUT":
                guid_timeout = m.param_value
                break
        assert guid_timeout is not None and abs(guid_timeout - 0.2) < 1e-3, guid_timeout
        assert armed is True and last_tilt is not None and last_tilt < 5.0 and max_tilt_deg < 30.0, \
            (armed, last_tilt, max_tilt_deg, texts)
    finally:
        for p in (comp, sitl):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        if mon is not None:
            mon.close()
