"""Unit tests of the sans-IO MAVLink endpoint (sitl.endpoint): bytes in, events and bytes out, no sockets."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.endpoint import VehicleEndpoint
from sitl.telemetry import EARTH_RADIUS_M
from sitl.vehicle import SimVehicle
from tests.sitl.helpers import KEY, MavPeer, config

ACK = "COMMAND_ACK"


class Harness:
    """A vehicle, its endpoint on the 'onboard' profile, and a client peer."""

    def __init__(self, *overrides: str, signing_key: bytes | None = None, client_key: bytes | None = None,
                 profile: str = "onboard") -> None:
        self.cfg = config(*overrides)
        self.v = SimVehicle(self.cfg)
        self.ep = VehicleEndpoint(self.v, getattr(self.cfg.sitl.streams, profile), signing_key=signing_key,
                                  signing_timestamp=1_000_000_000 if signing_key else None)
        self.peer = MavPeer(signing_key=client_key)

    def feed(self, data: bytes | None = None, stream: bool = False):
        events = self.ep.receive(self.peer.take() if data is None else data, self.v.t_us, stream=stream)
        return events, self.out()

    def out(self) -> list:
        return self.peer.decode(self.ep.data_to_send())

    def step(self, seconds: float) -> list:
        """Advance the vehicle with telemetry; returns the messages sent meanwhile."""
        msgs = []
        for _ in range(int(round(seconds * 1e6 / self.v.control_period_us))):
            self.v.step_period()
            for ev in self.v.pop_events():
                self.ep.statustext(ev)
            self.ep.poll(self.v.t_us)
            msgs += self.out()
        return msgs

    def gcs_heartbeat(self) -> None:
        """Announce the client as a ground station (PX4 sends STATUSTEXT only to such a link)."""
        self.peer.mav.heartbeat_send(6, 8, 0, 0, 4)
        self.feed()

    def command(self, cmd: int, *params: float, target=(1, 1)):
        p = list(params) + [0.0] * (7 - len(params))
        self.peer.mav.command_long_send(target[0], target[1], cmd, 0, *p)
        return self.feed()


def of(msgs, name):
    return [m for m in msgs if m.get_type() == name]


# ------------------------------------------------------------------------------------------------ heartbeat
def test_px4_heartbeat_encoding():
    h = Harness()
    h.ep.poll(0)
    hb = of(h.out(), "HEARTBEAT")[0]
    assert (hb.type, hb.autopilot, hb.system_status, hb.mavlink_version) == (2, 12, 3, 3)
    assert hb.base_mode & 1 and not hb.base_mode & 128
    assert hb.custom_mode == (3 << 24) | (4 << 16)  # AUTO.LOITER
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    h.command(400, 1)
    h.v.step_period()
    h.ep.poll(h.v.t_us + 1_000_000)
    hb = of(h.out(), "HEARTBEAT")[0]
    assert hb.base_mode & 128 and hb.system_status == 4


def test_ardupilot_heartbeat_encoding():
    h = Harness("sitl.autopilot=ardupilot")
    h.ep.poll(0)
    hb = of(h.out(), "HEARTBEAT")[0]
    assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 3, 0)  # STABILIZE
    assert hb.base_mode & 1 and hb.base_mode & 16


def test_heartbeat_is_1hz_and_default_streams_follow_the_profile():
    h = Harness()
    h.ep.poll(0)
    h.out()
    msgs = h.step(4.0)
    assert len(of(msgs, "HEARTBEAT")) == 4
    assert len(of(msgs, "ATTITUDE")) == 400  # onboard profile: 100 Hz
    assert len(of(msgs, "HIGHRES_IMU")) == 200
    assert len(of(msgs, "LOCAL_POSITION_NED")) == pytest.approx(120, abs=1)
    assert len(of(msgs, "BATTERY_STATUS")) == 2               # 0.5 Hz, as real PX4's onboard mode
    assert len(of(msgs, "SCALED_PRESSURE")) == 4              # 1 Hz, likewise (was 10 Hz)


# ------------------------------------------------------------------------------------------------ commands
SUPPORTED = [
    (400, (1,), 0), (400, (0,), 0), (176, (1, 4, 3), 0), (22, (float("nan"),) * 7, 0), (21, (), 0), (20, (), 0),
    (511, (30, 20000), 0), (510, (30,), 0), (512, (148,), 0), (520, (1,), 0),
]


def test_every_supported_command_long_and_int_is_acknowledged():
    h = Harness()
    for cmd, params, result in SUPPORTED:
        ev, out = h.command(cmd, *params)
        acks = of(out, ACK)
        assert len(acks) == 1 and acks[0].command == cmd, (cmd, out)
        assert acks[0].result in (0, 1, 2, 4) and ev[0].command == cmd
        assert (acks[0].target_system, acks[0].target_component) == (255, 190)
    for cmd, params in [(176, (1, 4, 3)), (512, (245,)), (511, (31, -1))]:
        p = list(params) + [0.0] * (4 - len(params))
        h.peer.mav.command_int_send(1, 1, 5, cmd, 0, 0, *p[:4], 0, 0, 0.0)  # PX4: GLOBAL_INT frame only
        _, out = h.feed()
        acks = of(out, ACK)
        assert len(acks) == 1 and acks[0].command == cmd and acks[0].result == 0
    assert h.ep.counters.commands == len(SUPPORTED) + 3


@pytest.mark.parametrize("cmd", [31010, 183, 246, 300])
def test_unsupported_command_gets_unsupported(cmd):
    h = Harness()
    _, out = h.command(cmd, 1)
    assert [(a.command, a.result) for a in of(out, ACK)] == [(cmd, 3)]
    h.peer.mav.command_int_send(1, 1, 5, cmd, 0, 0, 1, 0, 0, 0, 0, 0, 0.0)
    _, out = h.feed()
    assert [(a.command, a.result) for a in of(out, ACK)] == [(cmd, 3)]


def test_invalid_parameters_are_denied():
    h = Harness()
    assert of(h.command(400, 3)[1], ACK)[0].result == 2
    assert of(h.command(176, 0, 4, 3)[1], ACK)[0].result == 2  # no custom-mode flag
    assert of(h.command(176, 1, 4, 9)[1], ACK)[0].result == 2  # AUTO.PRECLAND not emulated
    assert of(h.command(512, 99999)[1], ACK)[0].result == 2
    assert of(h.command(511, 999, 1000)[1], ACK)[0].result == 2


def test_offboard_mode_before_streaming_is_temporarily_rejected_when_armed():
    h = Harness()
    assert of(h.command(400, 1)[1], ACK)[0].result == 0  # armed in Hold
    ack = of(h.command(176, 1, 6)[1], ACK)[0]
    assert ack.result == 1  # MAV_RESULT_TEMPORARILY_REJECTED
    assert h.v.autopilot.mode.name == "AUTO.LOITER"


def test_request_message_sends_ack_then_autopilot_version():
    h = Harness()
    _, out = h.command(512, 148)
    assert [m.get_type() for m in out] == [ACK, "AUTOPILOT_VERSION"]
    av = out[1]
    # MAVLINK2 8192, PARAM_ENCODE_BYTEWISE 16, SET_ATTITUDE_TARGET 64; not the reserved bit 1024
    assert av.capabilities & 8192 and av.capabilities & 16 and av.capabilities & 64 and not av.capabilities & 1024
    assert av.flight_sw_version >> 24 == 1
    _, out = h.command(520, 1)
    assert [m.get_type() for m in out] == [ACK, "AUTOPILOT_VERSION"]
    _, out = h.command(512, 242)
    assert [m.get_type() for m in out] == [ACK, "HOME_POSITION"]
    ap = Harness("sitl.autopilot=ardupilot")
    av = ap.command(512, 148)[1][1]
    # ArduCopter 4.7.0 dev's capability bits (64495) of what the SITL implements: PARAM_FLOAT, COMMAND_INT,
    # SET_ATTITUDE_TARGET, MAVLINK2 (no PARAM_ENCODE_C_CAST, which ArduCopter does not announce either)
    assert av.capabilities == 2 | 8 | 64 | 8192 and av.capabilities & 64495 == av.capabilities
    assert (av.flight_sw_version >> 24, (av.flight_sw_version >> 16) & 0xFF, av.flight_sw_version & 0xFF) == (4, 7, 0)


def test_set_message_interval_changes_the_rate():
    h = Harness()
    h.ep.poll(0)
    h.out()
    assert of(h.command(511, 30, 100_000)[1], ACK)[0].result == 0  # ATTITUDE at 10 Hz
    assert len(of(h.step(2.0), "ATTITUDE")) == pytest.approx(20, abs=1)
    _, out = h.command(510, 30)
    assert of(out, "MESSAGE_INTERVAL")[0].interval_us == 100_000
    h.command(511, 30, -1)  # stop
    assert of(h.step(1.0), "ATTITUDE") == []
    h.command(511, 30, 0)  # default (100 Hz)
    assert len(of(h.step(1.0), "ATTITUDE")) == pytest.approx(100, abs=1)
    h.command(511, 245, 50_000)
    assert len(of(h.step(1.0), "EXTENDED_SYS_STATE")) == pytest.approx(20, abs=1)


def test_set_mode_message_is_acknowledged_like_the_autopilot_does():
    h = Harness()
    h.peer.mav.set_mode_send(1, 1, (6 << 24) | (4 << 16))
    _, out = h.feed()
    assert (of(out, ACK)[0].command, of(out, ACK)[0].result) == (176, 0)
    assert h.v.autopilot.mode.name == "AUTO.LAND"
    a = Harness("sitl.autopilot=ardupilot")
    a.peer.mav.set_mode_send(1, 1, 4)
    _, out = a.feed()
    assert of(out, ACK) == []  # ArduPilot discards SET_MODE's result: no COMMAND_ACK; the mode changes
    assert a.v.autopilot.mode.name == "GUIDED"


# ------------------------------------------------------------------------------------------------ params
def px4_int(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


def test_param_list_read_and_set():
    h = Harness()
    h.peer.mav.param_request_list_send(1, 1)
    _, out = h.feed()
    values = of(out, "PARAM_VALUE")
    names = [m.param_id for m in values]
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER"} <= set(names)
    assert len(names) == len(set(names)) == values[0].param_count
    assert [m.param_index for m in values] == list(range(len(values)))
    hover = values[names.index("MPC_THR_HOVER")]
    assert hover.param_value == pytest.approx(h.cfg.vehicle.mass_kg * 9.81 / h.cfg.vehicle.u1_max_n, rel=1e-6)
    act = values[names.index("COM_OBL_RC_ACT")]
    assert act.param_type == 6 and act.param_value == px4_int(0)  # PX4 packs int32 bytewise; its default 0
    h.peer.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
    _, out = h.feed()
    assert of(out, "PARAM_VALUE")[0].param_value == 1.0
    h.peer.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.25, 9)
    h.peer.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", px4_int(5), 6)
    ev, out = h.feed()
    assert [m.param_value for m in of(out, "PARAM_VALUE")] == [0.25, px4_int(5)]
    assert h.v.params["of_loss_timeout_s"] == 0.25 and h.v.params["of_loss_action"] == 5
    assert all(e.accepted for e in ev)


def test_param_set_out_of_range_or_read_only_replies_with_the_unchanged_value():
    h = Harness()
    h.gcs_heartbeat()
    h.peer.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", px4_int(42), 6)
    h.peer.mav.param_set_send(1, 1, b"MAV_SYS_ID", px4_int(7), 6)
    ev, out = h.feed()
    assert [m.param_value for m in of(out, "PARAM_VALUE")] == [px4_int(0), px4_int(1)]
    assert not any(e.accepted for e in ev) and h.ep.counters.rejected_param_sets == 2
    assert of(out, "STATUSTEXT")
    h.peer.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, 9)
    h.peer.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    _, out = h.feed()
    assert of(out, "PARAM_VALUE") == [] and h.ep.counters.unknown_param == 2


def test_ardupilot_params_cast_ints_and_use_native_units():
    h = Harness("sitl.autopilot=ardupilot")
    h.peer.mav.param_request_read_send(1, 1, b"GUID_OPTIONS", -1)
    h.peer.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
    h.peer.mav.param_request_read_send(1, 1, b"WPNAV_SPEED_UP", -1)
    _, out = h.feed()
    assert [m.param_value for m in of(out, "PARAM_VALUE")] == [0.0, 3.0, 250.0]
    h.peer.mav.param_set_send(1, 1, b"GUID_OPTIONS", 8.0, 6)
    h.feed()
    assert h.v.params["guid_options"] == 8


# ------------------------------------------------------------------------------------------------ robustness
def valid_command_frame(target_system: int = 1) -> bytes:
    p = MavPeer()
    p.mav.command_long_send(target_system, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    return p.take()


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_never_raise(data):
    h = Harness()
    h.ep.receive(data, 0)
    h.ep.receive(data, 0, stream=True)
    c = h.ep.counters
    assert c.datagrams_in == 2 and c.bytes_in == 2 * len(data)


def _split_by_hand(buf: bytes, final: bool) -> tuple:
    """The endpoint's own frame scanner as it was before it used flightctl's framer (the reference its counters are
    held to): ([(frame, msg_id, signed)], bytes used, counters)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    crcs = {m: cls.crc_extra for m, cls in mavlink.mavlink_map.items()}
    c = dict(truncated=0, garbage_bytes=0, bad_incompat_flags=0, unknown_msgid=0, bad_crc=0)
    n, i, frames = len(buf), 0, []
    while i < n:
        b = buf[i]
        if b in (0xFD, 0xFE):
            hdr = 10 if b == 0xFD else 6
            if n - i < hdr:
                if not final:
                    break
                c["truncated"] += 1
                c["garbage_bytes"] += n - i
                i = n
                break
            ln = buf[i + 1]
            if b == 0xFD:
                if buf[i + 2] & 0xFE:
                    c["bad_incompat_flags"] += 1
                    i += 1
                    continue
                signed = bool(buf[i + 2] & 1)
                size, msg_id = 12 + ln + (13 if signed else 0), buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
            else:
                size, msg_id, signed = 8 + ln, buf[i + 5], False
        else:
            j = min(j for j in (buf.find(b"\xfd", i), buf.find(b"\xfe", i), n) if j >= 0)
            c["garbage_bytes"] += j - i
            i = j
            continue
        if n - i < size:
            if not final:
                break
            c["truncated"] += 1
            c["garbage_bytes"] += 1
            i += 1
            continue
        if msg_id not in crcs:
            c["unknown_msgid"] += 1
            i += size
            continue
        end = i + hdr + ln
        if mavlink.x25crc(buf[i + 1:end] + bytes((crcs[msg_id],))).crc != (buf[end] | buf[end + 1] << 8):
            c["bad_crc"] += 1
            c["garbage_bytes"] += 1
            i += 1
            continue
        frames.append((buf[i:i + size], msg_id, signed))
        i += size
    return frames, i, c


@settings(max_examples=200, deadline=None, derandomize=True)
@given(pieces=st.lists(st.one_of(st.just(b"good"), st.binary(max_size=40),
                                 st.tuples(st.integers(0, 200), st.integers(0, 7)), st.integers(1, 50),
                                 st.sampled_from([b"\xfd\x02\x06", b"\xfe", b"\xfd"])), max_size=12),
       final=st.booleans())
def test_the_endpoint_splits_a_damaged_link_as_its_own_scanner_did(pieces, final):
    """On garbage, corrupted, cut frames, bad flags and unknown ids, the endpoint's split with flightctl's framer
    finds the same frames, consumes the same bytes and counts the same drops as its hand-written scanner did."""
    good = valid_command_frame()
    unknown = bytes([0xFD, 3, 0, 0, 0, 1, 1]) + (60_000).to_bytes(3, "little") + b"\x01\x02\x03\x00\x00"
    buf = b""
    for p in pieces:
        if p == b"good":
            buf += good
        elif isinstance(p, tuple):                       # a frame with one bit flipped
            b = bytearray(good)
            b[p[0] % len(b)] ^= 1 << p[1]
            buf += bytes(b)
        elif isinstance(p, int):                         # a cut frame, or the unknown id
            buf += good[:p] if p < 45 else unknown
        else:
            buf += p
    h = Harness()
    frames, used = h.ep._split(buf, final)
    want_frames, want_used, want = _split_by_hand(buf, final)
    assert frames == want_frames and used == want_used
    c = h.ep.counters
    assert {k: getattr(c, k) for k in want} == want


def test_garbage_truncated_and_corrupted_frames_are_counted_and_valid_frames_survive():
    h = Harness()
    good = valid_command_frame()
    corrupted = bytearray(good)
    corrupted[20] ^= 0xFF
    ev, out = h.feed(b"\x00\x01junk" + bytes(corrupted) + good + good[:15])
    c = h.ep.counters
    assert [e.command for e in ev] == [400] and of(out, ACK)[0].result == 0
    assert c.bad_crc >= 1 and c.truncated >= 1 and c.garbage_bytes >= 6 and c.frames_in == 1


def test_bad_incompat_flags_are_dropped():
    h = Harness()
    frame = bytearray(valid_command_frame())
    frame[2] = 0x04
    ev, _ = h.feed(bytes(frame))
    assert ev == [] and h.ep.counters.bad_incompat_flags == 1


def test_stream_input_reassembles_frames_split_across_chunks():
    h = Harness()
    frame = valid_command_frame()
    ev1, _ = h.feed(frame[:7], stream=True)
    ev2, out = h.feed(frame[7:] + frame[:3], stream=True)
    ev3, _ = h.feed(frame[3:], stream=True)
    assert ev1 == [] and [e.command for e in ev2 + ev3] == [400, 400]
    assert h.ep.counters.truncated == 0 and h.ep.counters.garbage_bytes == 0


def test_mavlink1_frames_are_accepted():
    from pymavlink.dialects.v10 import ardupilotmega as v1
    from tests.sitl.helpers import Outbox

    box = Outbox()
    m = v1.MAVLink(box, 255, 190)
    m.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    ev, out = Harness().feed(box.take())
    assert [e.command for e in ev] == [400] and of(out, ACK)[0].result == 0


def test_messages_for_another_system_are_ignored_and_counted():
    h = Harness()
    ev, out = h.feed(valid_command_frame(target_system=7))
    assert ev == [] and out == [] and h.ep.counters.other_target == 1
    ev, out = h.feed(valid_command_frame(target_system=0))  # broadcast
    assert [e.command for e in ev] == [400]
    h.peer.mav.set_attitude_target_send(0, 9, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
    ev, _ = h.feed()
    assert ev == [] and h.ep.counters.other_target == 2


def test_unknown_message_ids_are_skipped():
    h = Harness()
    frame = bytearray(valid_command_frame())
    frame[7:10] = (0xEE, 0xEE, 0x0E)
    ev, _ = h.feed(bytes(frame) + valid_command_frame())
    assert [e.command for e in ev] == [400] and h.ep.counters.unknown_msgid == 1


# ------------------------------------------------------------------------------------------------ signing
def test_signing_rejects_unsigned_and_badly_signed_and_accepts_signed():
    h = Harness(signing_key=KEY)
    ev, out = h.feed(valid_command_frame())
    assert ev == [] and out == [] and h.ep.counters.unsigned_rejected == 1
    h.peer.mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
    h.feed()
    assert h.ep.counters.unsigned_rejected == 2 and h.v.autopilot.stream.last_us is None
    bad = MavPeer(signing_key=bytes(32))
    bad.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    ev, _ = h.feed(bad.take())
    assert ev == [] and h.ep.counters.bad_signature == 1
    good = MavPeer(signing_key=KEY)
    good.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    frame = good.take()
    ev = h.ep.receive(frame, h.v.t_us)
    assert [e.command for e in ev] == [400] and h.v.autopilot.armed
    raw = h.ep.data_to_send()[0]
    assert raw[0] == 0xFD and raw[2] & 1  # the reply is signed
    ev, _ = h.feed(frame)  # replay
    assert ev == [] and h.ep.counters.bad_signature == 2
    radio = MavPeer()
    radio.mav.radio_status_send(100, 100, 100, 0, 0, 0, 0)
    h.feed(radio.take())
    assert h.ep.counters.unsigned_rejected == 2  # RADIO_STATUS may be unsigned


def test_signing_key_must_have_32_bytes():
    cfg = config()
    with pytest.raises(ValueError):
        VehicleEndpoint(SimVehicle(cfg), cfg.sitl.streams.onboard, signing_key=b"short", signing_timestamp=1)


# ------------------------------------------------------------------------------------------------ telemetry
def test_telemetry_comes_from_the_noisy_sensors_not_the_truth():
    h = Harness()
    h.ep.poll(0)
    h.out()
    msgs = h.step(2.0)
    xs = np.array([m.x for m in of(msgs, "LOCAL_POSITION_NED")])
    rolls = np.array([m.roll for m in of(msgs, "ATTITUDE")])
    accz = np.array([m.zacc for m in of(msgs, "HIGHRES_IMU")])
    assert h.v.dyn.x[0] == 0.0 and h.v.dyn.x[6] == 0.0  # truth: at rest at the origin
    assert 0.01 < xs.std() < 0.04  # position sensor sigma 0.02 m
    assert 0.005 < rolls.std() < 0.02  # AHRS sigma 0.01 rad
    assert accz.mean() == pytest.approx(-9.81, abs=0.1) and 0.1 < accz.std() < 0.3
    quiet = Harness("sitl.faults.sensor_noise_scale=0")
    quiet.ep.poll(0)
    q = of(quiet.step(0.5), "LOCAL_POSITION_NED")
    assert all(m.x == 0.0 and m.y == 0.0 and m.z == 0.0 for m in q)


def test_time_fields_are_simulation_time():
    h = Harness()
    h.step(1.0)
    h.v.step_period()
    _, out = h.command(512, 30)
    _, out2 = h.command(512, 105)
    t_us = h.v.t_us
    s = h.v.sensed
    assert s.att_t_us == t_us == 1_005_000  # the 200 Hz AHRS sampled at this tick
    assert of(out, "ATTITUDE")[0].time_boot_ms == 1005
    assert of(out2, "HIGHRES_IMU")[0].time_usec == 1_005_000
    h.peer.mav.timesync_send(0, 123456789)
    _, out = h.feed()
    ts = of(out, "TIMESYNC")[0]
    assert (ts.tc1, ts.ts1) == (t_us * 1000, 123456789)


def test_global_position_is_about_the_configured_home():
    h = Harness("sitl.home.lat_deg=10.0", "sitl.home.lon_deg=20.0", "sitl.home.alt_amsl_m=100.0",
                "sitl.faults.sensor_noise_scale=0")
    h.v.dyn.reset((10.0, 5.0, -3.0), (0.0, 0.0, 0.0))
    h.v.dyn.on_ground = False
    h.v.sensors.ticks_per_sample("gyro", 1000.0)
    h.v._sample(0)
    h.ep.poll(0)
    out = h.out()
    g = of(out, "GLOBAL_POSITION_INT")[0]
    assert g.lat == round((10.0 + math.degrees(10.0 / EARTH_RADIUS_M)) * 1e7)
    assert g.lon == round((20.0 + math.degrees(5.0 / (EARTH_RADIUS_M * math.cos(math.radians(10))))) * 1e7)
    assert g.alt == 103_000 and g.relative_alt == 3000
    home = of(out, "HOME_POSITION")[0]
    assert (home.latitude, home.longitude, home.altitude) == (100_000_000, 200_000_000, 100_000)
    d = of(out, "DISTANCE_SENSOR")[0]
    assert d.current_distance == 300 and d.orientation == 25
    assert of(out, "ALTITUDE")[0].altitude_amsl == pytest.approx(103.0)


def test_sys_status_health_bits_follow_sensor_dropouts():
    h = Harness("sitl.faults.sensor_dropout_prob=1.0")
    h.gcs_heartbeat()
    h.ep.poll(0)
    h.out()
    msgs = h.step(1.0)
    st_ = of(msgs, "SYS_STATUS")[-1]
    assert st_.onboard_control_sensors_present & 0x1 and not st_.onboard_control_sensors_health & 0x1
    assert not st_.onboard_control_sensors_health & 0x10000000  # pre-arm fails
    assert "sensors unhealthy" in h.v.autopilot.arm(h.v.t_us).reason
    assert any("unhealthy" in m.text for m in of(msgs, "STATUSTEXT"))
    ok = Harness()
    ok.ep.poll(0)
    s = of(ok.out(), "SYS_STATUS")[0]
    want = 1 | 2 | 4 | 8 | 32 | 0x200000 | 0x10000000
    assert s.onboard_control_sensors_health & want == want


def test_statustext_long_text_is_chunked():
    from sitl.autopilot import StatusText

    h = Harness()
    h.gcs_heartbeat()
    h.ep.statustext(StatusText(4, "x" * 120, 0))
    texts = of(h.out(), "STATUSTEXT")
    assert [m.chunk_seq for m in texts] == [0, 1, 2] and len({m.id for m in texts}) == 1 and texts[0].id > 0
    assert "".join(m.text for m in texts) == "x" * 120 + "\t"  # PX4's texts end in a tab


def test_home_position_is_sent_when_arming_moves_home():
    h = Harness()
    h.ep.poll(0)
    h.out()
    h.command(400, 1)
    h.ep.poll(h.v.t_us)
    assert of(h.out(), "HOME_POSITION")


def v2_frame(msg_cls, payload: bytes, sysid: int = 255, compid: int = 190, seq: int = 0) -> bytes:
    """A MAVLink 2 frame with an arbitrary payload and a correct checksum."""
    from pymavlink.dialects.v20 import ardupilotmega as ml

    mid = msg_cls.id
    head = bytes((0xFD, len(payload), 0, 0, seq, sysid, compid, mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16))
    crc = ml.x25crc(head[1:] + payload + bytes((msg_cls.crc_extra,))).crc
    return head + payload + struct.pack("<H", crc)


def test_thrust_body_extension_is_read_from_the_payload():
    from pymavlink.dialects.v20 import ardupilotmega as ml

    h = Harness()
    # SET_ATTITUDE_TARGET wire order: time_boot_ms, q[4], body rates[3], thrust, target sys/comp, type_mask,
    # then the MAVLink 2 extension thrust_body[3]
    payload = struct.pack("<I4f3ffBBB3f", 0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9, 1, 1, 7 | 32, 0.0, 0.0, -0.3)
    ev, _ = h.feed(v2_frame(ml.MAVLink_set_attitude_target_message, payload))
    assert ev[0].applied
    assert h.v.autopilot.external_setpoint.thrust == pytest.approx(0.3)
    payload = struct.pack("<I4f3ffBBB", 0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9, 1, 1, 7)
    ev, _ = h.feed(v2_frame(ml.MAVLink_set_attitude_target_message, payload, seq=1))
    assert h.v.autopilot.external_setpoint.thrust == pytest.approx(0.9)


def test_mission_request_list_gets_an_empty_mission_and_ping_a_reply():
    h = Harness()
    h.peer.mav.mission_request_list_send(1, 1, 0)
    h.peer.mav.ping_send(42, 7, 0, 0)
    _, out = h.feed()
    assert of(out, "MISSION_COUNT")[0].count == 0
    ping = of(out, "PING")[0]
    assert (ping.time_usec, ping.seq, ping.target_system) == (42, 7, 255)


ADVERSARIAL = st.sampled_from([0.0, 1.0, -1.0, 0.5, 4.0, 6.0, 21196.0, 2989.0, 148.0, 30.0, 2.0 ** 31, 1e30,
                               -1e30, float("nan"), float("inf"), -float("inf")])


@settings(max_examples=150, deadline=None)
@given(cmd=st.sampled_from([400, 176, 22, 21, 20, 511, 510, 512, 520, 0, 1, 65535]),
       params=st.lists(ADVERSARIAL, min_size=7, max_size=7), mask=st.integers(0, 255),
       q=st.lists(ADVERSARIAL, min_size=4, max_size=4), personality=st.sampled_from(["px4", "ardupilot"]))
def test_valid_frames_with_adversarial_values_never_raise_and_commands_get_one_ack(cmd, params, mask, q,
                                                                                 personality):
    h = Harness(f"sitl.autopilot={personality}")
    h.peer.mav.command_long_send(1, 1, cmd, 0, *params)
    h.peer.mav.set_attitude_target_send(0, 1, 1, mask, q, *params[:3], params[3])
    h.peer.mav.set_actuator_control_target_send(0, 0, 1, 1, params + [0.0])
    h.peer.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", params[4], 9)
    h.peer.mav.set_mode_send(1, int(mask), 6 << 16)
    _, out = h.feed()
    assert [a.command for a in of(out, ACK)] == ([cmd, 176] if personality == "px4" else [cmd])
    h.step(0.05)  # and the loops survive whatever was accepted
    assert all(map(math.isfinite, h.v.dyn.x))
