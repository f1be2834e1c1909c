"""The probe's reading of a mode change (tests/conformance/probe.py, Probe.heartbeat_after_switch), on a scripted
link: no autopilot, no sockets, the vehicle's clock in its ATTITUDE time stamps.

Real PX4 acknowledged DO_SET_MODE (OFFBOARD, in the air) and then sent one more heartbeat with the mode from
before the change (AUTO.LOITER, base_mode 157) in one of two full-suite runs; the probe took that heartbeat as
the mode after the change, and the conformance comparison failed on it.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from tests.conformance import probe as P  # noqa: E402

LOITER = (4 << 16) | (3 << 24)
OFFBOARD = 6 << 16


class ScriptedLink:
    """A blocking recv_match returns the next scripted message (None when they run out), a non-blocking one
    nothing: one message arrives at a time, as on a link that is not behind. Sends go nowhere."""

    def __init__(self, msgs) -> None:
        self.msgs = list(msgs)
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=191)
        self.mav.send = lambda *a, **k: None

    def recv_match(self, blocking=False, timeout=None):
        return self.msgs.pop(0) if self.msgs and blocking else None


def _decode(msg):
    """A message as it comes off the wire from the autopilot (system 1, component 1)."""
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mavlink.MAVLink(None)
    return dec.parse_char(msg.pack(enc))


def heartbeat(custom_mode: int, base_mode: int):
    return _decode(mavlink.MAVLink_heartbeat_message(2, 12, base_mode, custom_mode, 4, 3))


def attitude(t_s: float):
    return _decode(mavlink.MAVLink_attitude_message(int(t_s * 1000), 0, 0, 0, 0, 0, 0))


def _probe(msgs, vt_ack=10.0) -> P.Probe:
    p = P.Probe("udpin:127.0.0.1:0", "px4")
    p.m = ScriptedLink(msgs)
    p.hb_next = float("inf")
    first = heartbeat(LOITER, 157)
    p._handle(first, 0.0)               # the autopilot's identity and the mode before the change
    p._handle(attitude(vt_ack), 0.0)    # the vehicle's clock at the ACK
    return p


def _clock(t0, t1):
    return [attitude(t0 + 0.02 * i) for i in range(int(round((t1 - t0) / 0.02)))]


def test_a_heartbeat_still_showing_the_old_mode_right_after_the_ack_is_not_the_mode_after_the_change():
    msgs = _clock(10.0, 10.1) + [heartbeat(LOITER, 157)] + _clock(10.1, 11.1) + [heartbeat(OFFBOARD, 129)]
    p = _probe(msgs)
    hb = p.heartbeat_after_switch("AUTO.LOITER")
    assert hb is not None and p.mode_name(hb) == "OFFBOARD" and hb.base_mode == 129
    assert p.stale_heartbeats == 1


def test_a_mode_that_did_not_change_shows_in_the_next_heartbeat_past_the_settling_time():
    msgs = _clock(10.0, 10.1) + [heartbeat(LOITER, 157)] + _clock(10.1, 11.1) + [heartbeat(LOITER, 157)]
    p = _probe(msgs)
    hb = p.heartbeat_after_switch("AUTO.LOITER")
    assert hb is not None and p.mode_name(hb) == "AUTO.LOITER"


def test_a_heartbeat_with_the_new_mode_is_taken_at_once():
    msgs = _clock(10.0, 10.06) + [heartbeat(OFFBOARD, 129)] + _clock(10.06, 11.0) + [heartbeat(LOITER, 157)]
    p = _probe(msgs)
    hb = p.heartbeat_after_switch("AUTO.LOITER")
    assert hb is not None and p.mode_name(hb) == "OFFBOARD" and p.stale_heartbeats == 0


def test_the_old_mode_after_the_settling_time_is_the_answer():
    msgs = _clock(10.0, 10.6) + [heartbeat(LOITER, 157)] + _clock(10.6, 11.0) + [heartbeat(OFFBOARD, 129)]
    p = _probe(msgs)
    hb = p.heartbeat_after_switch("AUTO.LOITER")
    assert hb is not None and p.mode_name(hb) == "AUTO.LOITER"


def test_the_probe_decodes_available_modes_whatever_dialect_the_process_chose():
    """mavutil's dialect is process-wide: after another test opened a connection with dialect="common" (which
    does not know AVAILABLE_MODES), the probe in the same pytest process missed ArduCopter's answer."""
    import socket
    import threading

    from pymavlink import mavutil
    from pymavlink.dialects.v20 import all as mav_all

    from tests.conformance.targets import free_port

    port = free_port()
    previous = mavutil.mavlink.__name__.rsplit(".", 1)[-1]
    mavutil.set_dialect("common")
    stop = threading.Event()

    def autopilot():
        enc = mav_all.MAVLink(None, srcSystem=1, srcComponent=1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(100):
                if stop.is_set():
                    return
                for msg in (mav_all.MAVLink_heartbeat_message(2, 3, 81, 0, 3, 3),
                            mav_all.MAVLink_available_modes_message(1, 1, 0, 0, 0, b"STABILIZE")):
                    s.sendto(msg.pack(enc), ("127.0.0.1", port))
                stop.wait(0.05)

    th = threading.Thread(target=autopilot, daemon=True)
    p = P.Probe(f"udpin:127.0.0.1:{port}", "ardupilot")
    try:
        th.start()
        p.connect(3.0)
        assert p.pump(2.0, until=lambda: "AVAILABLE_MODES" in p.other)
    finally:
        stop.set()
        th.join(5)
        p.close()
        mavutil.set_dialect(previous)
