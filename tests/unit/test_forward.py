"""The ground-station forwarder (flightctl.io.forward): its filter, one test per table row, and its sockets."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightctl.io.forward import (GCS_COMMANDS, GCS_MESSAGES, ForwardError, Forwarder, gcs_verdict,
                                  parse_forward_url)
from flightctl.mavlink.wire import parse_header


class _Buf:
    def __init__(self):
        self.data = b""

    def write(self, b):
        self.data += bytes(b)


def gcs():
    """A ground station's encoder (system 255): returns (mav, buffer)."""
    buf = _Buf()
    return mavlink.MAVLink(buf, 255, 190), buf


def frame(encode) -> bytes:
    mav, buf = gcs()
    mav.send(encode(mav))
    return buf.data


def verdict(packet: bytes):
    h = parse_header(packet)
    return gcs_verdict(h.msgid, packet[h.header_len:h.header_len + packet[1]])


# ------------------------------------------------------------------------------------------------ the filter
PASSING = {
    "HEARTBEAT": lambda m: m.heartbeat_encode(6, 8, 0, 0, 4),
    "SYSTEM_TIME": lambda m: m.system_time_encode(1_700_000_000_000_000, 0),
    "PING": lambda m: m.ping_encode(1, 2, 0, 0),
    "SET_MODE": lambda m: m.set_mode_encode(1, 1, 9),
    "PARAM_REQUEST_READ": lambda m: m.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1),
    "PARAM_REQUEST_LIST": lambda m: m.param_request_list_encode(1, 1),
    "MISSION_REQUEST": lambda m: m.mission_request_encode(1, 1, 0),
    "MISSION_REQUEST_LIST": lambda m: m.mission_request_list_encode(1, 1),
    "MISSION_ACK": lambda m: m.mission_ack_encode(1, 1, 0),
    "MISSION_REQUEST_INT": lambda m: m.mission_request_int_encode(1, 1, 0),
}


@pytest.mark.parametrize("name", sorted(PASSING))
def test_read_only_and_takeover_messages_pass(name):
    packet = frame(PASSING[name])
    assert GCS_MESSAGES[parse_header(packet).msgid] == name
    assert verdict(packet) is None


DROPPED = {
    "PARAM_SET": lambda m: m.param_set_encode(1, 1, b"GUID_OPTIONS", 0.0, 6),
    "REQUEST_DATA_STREAM": lambda m: m.request_data_stream_encode(1, 1, 0, 4, 1),
    "MANUAL_CONTROL": lambda m: m.manual_control_encode(1, 0, 0, 500, 0, 0),
    "RC_CHANNELS_OVERRIDE": lambda m: m.rc_channels_override_encode(1, 1, *([1500] * 8)),
    "SET_ATTITUDE_TARGET": lambda m: m.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.0),
    "SET_POSITION_TARGET_LOCAL_NED": lambda m: m.set_position_target_local_ned_encode(
        0, 1, 1, 1, 0, *([0.0] * 11)),
    "TIMESYNC": lambda m: m.timesync_encode(0, 123),
    "SET_ACTUATOR_CONTROL_TARGET": lambda m: m.set_actuator_control_target_encode(0, 0, 1, 1, [0.0] * 8),
    "RADIO_STATUS": lambda m: m.radio_status_encode(0, 0, 50, 0, 0, 0, 0),
}


@pytest.mark.parametrize("name", sorted(DROPPED))
def test_setpoints_rate_changes_param_writes_and_timesync_are_dropped(name):
    assert verdict(frame(DROPPED[name])) == name


def test_an_unlisted_message_is_dropped_by_id():
    assert verdict(frame(lambda m: m.log_request_list_encode(1, 1, 0, 0xFFFF))) == "message 117"


def _long(command, p1=0.0):
    return frame(lambda m: m.command_long_encode(1, 1, command, 0, p1, 0, 0, 0, 0, 0, 0))


@pytest.mark.parametrize("command", sorted(c for c, (_, only_zero) in GCS_COMMANDS.items() if not only_zero))
def test_takeover_and_query_commands_pass(command):
    assert verdict(_long(command, 1.0)) is None


def test_disarm_passes_arming_does_not():
    assert verdict(_long(400, 0.0)) is None      # param1 0: MAVLink 2 trims the zeros (a short payload)
    assert verdict(_long(400, 1.0)) == "arming"


@pytest.mark.parametrize("command", [22, 511, 246, 209])   # NAV_TAKEOFF, SET_MESSAGE_INTERVAL, REBOOT, MOTOR_TEST
def test_other_commands_are_dropped(command):
    assert verdict(_long(command, 1.0)) == f"command {command}"


def test_command_int_is_read_with_its_own_layout():
    do_set_mode = frame(lambda m: m.command_int_encode(1, 1, 0, 176, 0, 0, 1, 4, 0, 0, 0, 0, 0.0))
    takeoff = frame(lambda m: m.command_int_encode(1, 1, 0, 22, 0, 0, 0, 0, 0, 0, 470000000, 85000000, 10.0))
    assert verdict(do_set_mode) is None
    assert verdict(takeoff) == "command 22"


def test_forward_urls():
    assert parse_forward_url("udpout:127.0.0.1:14550").kind == "udpout"
    assert parse_forward_url("udpin://0.0.0.0:14551").port == 14551
    for bad in ("tcp:1.2.3.4:5", "udpout:14550", "udpout:host:0", "udpout:host:x", ""):
        with pytest.raises(ForwardError, match="bad forward URL"):
            parse_forward_url(bad)


# ------------------------------------------------------------------------------------------------ sockets
def _recv(sock, timeout_s=2.0):
    sock.settimeout(timeout_s)
    return sock.recvfrom(65535)


def test_udpout_forwards_both_ways_with_the_filter():
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    fwd = Forwarder([f"udpout:127.0.0.1:{station.getsockname()[1]}"])
    try:
        fwd.to_gcs(b"\xfdautopilot bytes")
        data, addr = _recv(station)
        assert data == b"\xfdautopilot bytes" and addr[1] == fwd.local_ports[0]
        hb, arm, sat = frame(PASSING["HEARTBEAT"]), _long(400, 1.0), frame(DROPPED["SET_ATTITUDE_TARGET"])
        read = frame(PASSING["PARAM_REQUEST_READ"])
        station.sendto(b"junk" + hb + arm + sat + read[:-1] + b"\x00" + read, addr)  # a corrupted copy too
        end = time.monotonic() + 2.0
        got = []
        while not got and time.monotonic() < end:
            got = fwd.from_gcs()
        assert got == [hb + read]
        assert fwd.blocked == {"arming": 1, "SET_ATTITUDE_TARGET": 1}
        assert fwd.from_gcs_frames == 2 and fwd.garbage_bytes > 0
        assert fwd.stats()["to_gcs_datagrams"] == 1
    finally:
        fwd.close()
        station.close()


def test_queue_sends_nothing_until_flush_and_flushes_itself_when_full():
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    station.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    fwd = Forwarder([f"udpout:127.0.0.1:{station.getsockname()[1]}"])
    try:
        fwd.queue(b"\xfdone")
        fwd.queue(b"\xfdtwo")
        assert fwd.to_gcs_datagrams == 0
        assert fwd.flush() == []
        assert fwd.to_gcs_datagrams == 2
        assert [_recv(station)[0] for _ in range(2)] == [b"\xfdone", b"\xfdtwo"]
        for k in range(Forwarder.MAX_QUEUED):
            fwd.queue(b"\xfd%d" % k)
        assert fwd.to_gcs_datagrams == 2 + Forwarder.MAX_QUEUED     # a long wait with no tick: sent anyway
    finally:
        fwd.close()
        station.close()


def test_udpin_answers_the_station_that_talked_to_it():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    fwd = Forwarder([f"udpin:127.0.0.1:{port}"])
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    try:
        fwd.to_gcs(b"nobody yet")                   # no station heard: nothing sent
        assert fwd.to_gcs_datagrams == 0
        station.sendto(frame(PASSING["HEARTBEAT"]), ("127.0.0.1", port))
        end = time.monotonic() + 2.0
        while not fwd.from_gcs() and time.monotonic() < end:
            pass
        fwd.to_gcs(b"\xfdhello")
        assert _recv(station)[0] == b"\xfdhello"
    finally:
        fwd.close()
        station.close()


def test_a_port_in_use_is_one_clear_error():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        with pytest.raises(ForwardError, match="cannot open forward"):
            Forwarder([f"udpin:127.0.0.1:{taken.getsockname()[1]}"])


def test_the_companion_ignores_acks_addressed_to_a_ground_station():
    # with --forward, the autopilot's COMMAND_ACK to a ground station's command (target 255) reaches the
    # companion too: it must not be taken for the answer to the companion's own command
    from flightctl.companion import CompanionOptions
    from flightctl.config import load_config
    from flightctl.mavlink import events as ev
    from flightctl.session.flight import FlightSession

    comp = FlightSession(load_config(), CompanionOptions(), log=lambda line: None)
    comp.on_event(ev.CommandAck(1, 1, 176, 0, "ACCEPTED", 0, 0, 255, 190))
    assert comp.acks == {}
    ours = ev.CommandAck(1, 1, 176, 0, "ACCEPTED", 0, 0, 245, 191)
    comp.on_event(ours)
    broadcast = ev.CommandAck(1, 1, 400, 0, "ACCEPTED", 0, 0, 0, 0)     # an autopilot that names no target
    comp.on_event(broadcast)
    assert comp.acks == {176: ours, 400: broadcast}
