"""Unit tests of flightctl.mavlink.codec: decode, encode, modes, garbage handling, wrong system, signing.

Vehicle-side packets are made with a separate pymavlink MAVLink object (system 1, component 1), and
the companion's packets are parsed back with another, so each direction is checked against pymavlink
itself rather than against the codec.
"""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightctl.control.mapping import actuator_setpoint, attitude_setpoint, rates_setpoint
from flightctl.frames import euler_to_quaternion, quaternion_to_euler
from flightctl.mavlink import (ActuatorOutputs, BodyRates, Codec, CommandAck, ExtendedSysState, Heartbeat,
                               LocalPosition, ParamValue, RangeSample, StatusText, SysStatus, Timesync,
                               ardupilot_mode_name, ardupilot_mode_number, decode_px4_mode, px4_custom_mode,
                               px4_mode_from_name, signing_timestamp, timesync_offset_ns)
from flightctl.mavlink.codec import ARDUCOPTER_MODES
from flightctl.types import AttitudeSample, BaroSample, ImuSample, MagSample, PositionSample

KEY = bytes(range(32))
PAD = b"\x00" * 300  # enough non-marker bytes to complete any claimed frame and let the codec rescan


class _Sink:
    def __init__(self) -> None:
        self.last = b""

    def write(self, buf) -> None:
        self.last = bytes(buf)


class Peer:
    """One side of a link made of plain pymavlink: pack messages to bytes, parse bytes to messages."""

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        self.sink = _Sink()
        self.mav = mavlink2.MAVLink(self.sink, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True

    def pack(self, msg) -> bytes:
        self.mav.send(msg)
        return self.sink.last

    def parse(self, data: bytes) -> list:
        return [m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


def px4_heartbeat(v: Peer, custom_mode: int, armed: bool = True) -> bytes:
    base = 1 | (128 if armed else 0)
    return v.pack(v.mav.heartbeat_encode(2, 12, base, custom_mode, 4))


def attitude(v: Peer, t_ms: int = 1234, rpy=(0.1, -0.2, 1.5), pqr=(0.01, 0.02, -0.03)) -> bytes:
    return v.pack(v.mav.attitude_encode(t_ms, *rpy, *pqr))


def codec() -> Codec:
    return Codec(target_system=1, target_component=1)


def of(events, cls) -> list:
    return [e for e in events if isinstance(e, cls)]


# --------------------------------------------------------------------------------------------- modes
def test_px4_custom_mode_layout():
    assert px4_custom_mode(6) == 6 << 16
    assert px4_custom_mode(4, 6) == (6 << 24) | (4 << 16)
    assert decode_px4_mode(6 << 16) == "OFFBOARD"
    assert decode_px4_mode((6 << 24) | (4 << 16)) == "AUTO.LAND"
    assert decode_px4_mode(px4_custom_mode(4, 3)) == "AUTO.LOITER"
    assert decode_px4_mode(px4_custom_mode(3)) == "POSCTL"
    assert decode_px4_mode(px4_custom_mode(42)) == "PX4(42.0)"
    with pytest.raises(ValueError):
        px4_custom_mode(256)


@pytest.mark.parametrize("name", ["MANUAL", "ALTCTL", "POSCTL", "POSCTL.ORBIT", "ACRO", "OFFBOARD", "STABILIZED",
                                  "AUTO.READY", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION", "AUTO.RTL",
                                  "AUTO.LAND", "AUTO.PRECLAND", "TERMINATION"])
def test_px4_mode_names_round_trip(name):
    assert decode_px4_mode(px4_custom_mode(*px4_mode_from_name(name))) == name


def test_ardupilot_modes_round_trip():
    assert ardupilot_mode_number("GUIDED_NOGPS") == 20 and ardupilot_mode_number("LAND") == 9
    assert ardupilot_mode_name(4) == "GUIDED" and ardupilot_mode_name(99) == "ArduPilot(99)"
    for number, name in ARDUCOPTER_MODES.items():
        assert ardupilot_mode_number(name) == number
    with pytest.raises(ValueError):
        ardupilot_mode_number("WARP")


# ------------------------------------------------------------------------------------- heartbeats
def test_px4_heartbeat_decodes_kind_armed_and_mode():
    v, c = Peer(), codec()
    ev = c.feed(px4_heartbeat(v, px4_custom_mode(6)) + px4_heartbeat(v, px4_custom_mode(4, 6), armed=False)
                + px4_heartbeat(v, px4_custom_mode(3)))
    hb = of(ev, Heartbeat)
    assert [h.mode for h in hb] == ["OFFBOARD", "AUTO.LAND", "POSCTL"]
    assert [h.armed for h in hb] == [True, False, True]
    assert all(h.autopilot == "PX4" and h.is_autopilot and (h.sysid, h.compid) == (1, 1) for h in hb)
    assert [h.in_offboard for h in hb] == [True, False, False]
    assert [h.in_land_mode for h in hb] == [False, True, False]


def test_ardupilot_heartbeat_decodes_copter_modes():
    v, c = Peer(), codec()
    ev = c.feed(b"".join(v.pack(v.mav.heartbeat_encode(2, 3, 1 | 128, n, 4)) for n in (20, 9, 5)))
    hb = of(ev, Heartbeat)
    assert [h.mode for h in hb] == ["GUIDED_NOGPS", "LAND", "LOITER"]
    assert [h.in_offboard for h in hb] == [True, False, False] and hb[1].in_land_mode
    assert hb[0].autopilot == "ArduPilot"


# ---------------------------------------------------------------------------------- sensor samples
def test_highres_imu_to_imu_sample_with_message_time_and_fields_updated():
    v, c = Peer(), Codec(target_system=1, baro_from="HIGHRES_IMU")
    acc, gyro = (0.1, -0.2, -9.81), (0.01, -0.02, 0.03)
    full = v.pack(v.mav.highres_imu_encode(123_456_789, *acc, *gyro, 0, 0, 0, 1013.0, 0, 12.5, 20.0, 0x1FFF))
    gyro_only = v.pack(v.mav.highres_imu_encode(123_460_000, *acc, *gyro, 0, 0, 0, 1013.0, 0, 12.5, 20.0, 0x38))
    ev = c.feed(full + gyro_only)
    imu = of(ev, ImuSample)
    assert len(imu) == 1 and imu[0].t_us == 123_456_789
    assert imu[0].gyro_frd_rad_s == pytest.approx(gyro, rel=1e-6)
    assert imu[0].accel_frd_m_s2 == pytest.approx(acc, rel=1e-6)
    assert of(ev, BaroSample) == [BaroSample(123_456_789, 12.5)]  # pressure_alt only where bit 11 is set


def test_without_mag_the_imu_gives_no_mag_sample():
    """Codec(mag=False) (the companion's with the Kalman filter): HIGHRES_IMU gives its ImuSample and
    BaroSample, no MagSample and no verdict on its magnetometer fields, on every receive path; the message is
    counted as by the default codec."""
    v = Peer()
    acc, gyro = (0.1, -0.2, -9.8), (0.01, 0.02, 0.03)
    frames = [v.pack(v.mav.highres_imu_encode(1_000_000, *acc, *gyro, 0.2, 0.0, 0.4, 1013.0, 0, 12.5, 20.0, 0x1FFF)),
              v.pack(v.mav.highres_imu_encode(1_005_000, *acc, *gyro, float("nan"), 0.0, 0.4, 1013.0, 0, 12.5, 20.0,
                                              0x1FFF))]
    for feed in (lambda c: c.feed(b"".join(frames)), lambda c: [e for f in frames for e in c.feed_packet(f)]):
        full = Codec(target_system=1, target_component=1, baro_from="HIGHRES_IMU")
        lean = Codec(target_system=1, target_component=1, baro_from="HIGHRES_IMU", mag=False)
        ev_full, ev_lean = feed(full), feed(lean)
        assert len(of(ev_full, MagSample)) == 1 and of(ev_lean, MagSample) == []
        assert ev_lean == [e for e in ev_full if not isinstance(e, MagSample)]
        assert len(of(ev_lean, ImuSample)) == len(of(ev_lean, BaroSample)) == 2
        assert full.stats.rx_invalid == 1 and lean.stats.rx_invalid == 0      # the NaN magnetometer: not read
        assert lean.stats.rx_messages == full.stats.rx_messages == 2


def test_attitude_to_sample_and_body_rates():
    v, c = Peer(), codec()
    ev = c.feed(attitude(v, 4321, (0.1, -0.2, 1.5), (0.01, 0.02, -0.03)))
    (a,), (r,) = of(ev, AttitudeSample), of(ev, BodyRates)
    assert a.t_us == r.t_us == 4_321_000
    assert a.euler_rad == pytest.approx((0.1, -0.2, 1.5), rel=1e-6)
    assert r.rates_frd_rad_s == pytest.approx((0.01, 0.02, -0.03), rel=1e-6)


def test_attitude_quaternion_to_euler():
    v, c = Peer(), codec()
    q = euler_to_quaternion(0.2, -0.1, -2.5)
    ev = c.feed(v.pack(v.mav.attitude_quaternion_encode(77, *q, 0.1, 0.2, 0.3)))
    (a,) = of(ev, AttitudeSample)
    assert a.t_us == 77_000
    assert a.euler_rad == pytest.approx(quaternion_to_euler(*q), abs=1e-6)
    assert a.euler_rad == pytest.approx((0.2, -0.1, -2.5), abs=1e-6)
    assert of(ev, BodyRates)[0].rates_frd_rad_s == pytest.approx((0.1, 0.2, 0.3), rel=1e-6)


def test_without_body_rates_the_attitude_messages_give_the_sample_only():
    """Codec(body_rates=False) (the companion's): ATTITUDE and ATTITUDE_QUATERNION give their AttitudeSample,
    and no BodyRates, on every receive path; the other events and every counter are those of the default
    codec, bad messages included (a non-finite one is still dropped and counted)."""
    v = Peer()
    q = euler_to_quaternion(0.2, -0.1, -2.5)
    frames = [attitude(v, 10), v.pack(v.mav.attitude_quaternion_encode(10, *q, 0.1, 0.2, 0.3)),
              v.pack(v.mav.local_position_ned_encode(10, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3)),
              attitude(v, 20, (float("nan"), 0.0, 0.0)),
              v.pack(v.mav.attitude_quaternion_encode(20, 0.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3))]
    for feed in (lambda c: c.feed(b"".join(frames)), lambda c: c.feed(b"".join(frames), datagram=True),
                 lambda c: [e for f in frames for e in c.feed_packet(f)]):
        full, lean = codec(), Codec(target_system=1, target_component=1, body_rates=False)
        ev_full, ev_lean = feed(full), feed(lean)
        assert len(of(ev_full, BodyRates)) == 2 and of(ev_lean, BodyRates) == []
        assert ev_lean == [e for e in ev_full if not isinstance(e, BodyRates)]
        assert len(of(ev_lean, AttitudeSample)) == 2
        assert lean.stats == full.stats and lean.stats.rx_invalid == 2


def test_local_position_ned():
    v = Peer()
    pkt = v.pack(v.mav.local_position_ned_encode(5000, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3))
    ev = codec().feed(pkt)
    assert of(ev, PositionSample) == [PositionSample(5_000_000, 1.0, 2.0)]
    (lp,) = of(ev, LocalPosition)
    assert lp.pos_ned_m == pytest.approx((1, 2, -3)) and lp.vel_ned_m_s == pytest.approx((0.1, 0.2, -0.3))
    assert lp.alt_m == pytest.approx(3.0) and of(ev, BaroSample) == []
    ev = Codec(target_system=1, baro_from="LOCAL_POSITION_NED").feed(pkt)
    assert of(ev, BaroSample) == [BaroSample(5_000_000, 3.0)]


def test_altitude_local_to_baro_and_nan_is_dropped_and_counted():
    v, c = Peer(), codec()
    ev = c.feed(v.pack(v.mav.altitude_encode(9_999_000, 100.0, 500.0, 1.25, 1.2, 0.0, 1.3))
                + v.pack(v.mav.altitude_encode(10_000_000, 100.0, 500.0, float("nan"), 1.2, 0.0, 1.3)))
    assert of(ev, BaroSample) == [BaroSample(9_999_000, 1.25)]
    assert c.stats.rx_invalid == 1 and c.stats.rx_by_type["ALTITUDE"] == 2


def test_distance_sensor_downward_in_metres():
    v, c = Peer(), codec()
    down = v.pack(v.mav.distance_sensor_encode(300, 10, 400, 123, 0, 7, 25, 0))
    fwd = v.pack(v.mav.distance_sensor_encode(301, 10, 400, 123, 0, 8, 0, 0))
    out_of_range = v.pack(v.mav.distance_sensor_encode(302, 10, 400, 500, 0, 7, 25, 0))
    ev = c.feed(down + fwd + out_of_range)
    r = of(ev, RangeSample)
    assert r[0] == RangeSample(300_000, 1.23, 0.10, 4.00, 7, True)
    assert len(r) == 2 and not r[1].in_range


def test_timestamps_come_from_the_message_not_the_arrival_order():
    v, c = Peer(), codec()
    ev = c.feed(attitude(v, 2000) + attitude(v, 1000) + attitude(v, 2000))
    assert [a.t_us for a in of(ev, AttitudeSample)] == [2_000_000, 1_000_000, 2_000_000]


# -------------------------------------------------------------------------------- status messages
def test_status_messages_decode():
    v, c = Peer(), codec()
    raw_int = struct.unpack("<f", struct.pack("<i", 12345))[0]
    data = b"".join([
        v.pack(v.mav.command_ack_encode(176, 4, 0, 0, 245, 191)),
        v.pack(v.mav.statustext_encode(4, b"Arming denied: not level")),
        v.pack(v.mav.param_value_encode(b"MPC_THR_HOVER", 0.42, 9, 900, 12)),
        v.pack(v.mav.param_value_encode(b"COM_OBL_RC_ACT", raw_int, 6, 900, 13)),
        v.pack(v.mav.extended_sys_state_encode(0, 1)),
        v.pack(v.mav.sys_status_encode(0x10000003, 0x10000003, 0x00000003, 250, 16800, -1, 87, 12, 0, 0, 0, 0, 0)),
        v.pack(v.mav.timesync_encode(0, 123_456_789)),
        v.pack(v.mav.actuator_output_status_encode(1_000_000, 4, [0.5, 0.6, 0.7, 0.8] + [0.0] * 28)),
        v.pack(v.mav.servo_output_raw_encode(2_000_000, 0, *range(1100, 1900, 100))),
    ])
    ev = c.feed(data)
    (ack,) = of(ev, CommandAck)
    assert (ack.command, ack.result, ack.result_name, ack.accepted) == (176, 4, "FAILED", False)
    assert (ack.target_system, ack.target_component) == (245, 191)
    (txt,) = of(ev, StatusText)
    assert (txt.severity, txt.severity_name, txt.text) == (4, "WARNING", "Arming denied: not level")
    hover, ival = of(ev, ParamValue)
    assert hover.name == "MPC_THR_HOVER" and hover.value == pytest.approx(0.42) and hover.param_type == 9
    assert (hover.count, hover.index) == (900, 12)
    assert ival.as_int(bytewise=True) == 12345
    (ess,) = of(ev, ExtendedSysState)
    assert ess.on_ground and ess.landed_state_name == "ON_GROUND"
    (sys,) = of(ev, SysStatus)
    assert sys.prearm_ok is False and sys.unhealthy_mask == 0x10000000 and not sys.healthy
    assert sys.voltage_v == pytest.approx(16.8) and sys.load_pct == pytest.approx(25.0)
    assert sys.battery_remaining_pct == 87 and sys.drop_rate_comm_pct == pytest.approx(0.12)
    (ts,) = of(ev, Timesync)
    assert ts.is_request and ts.ts1_ns == 123_456_789
    aos, sor = of(ev, ActuatorOutputs)
    assert aos.source == "ACTUATOR_OUTPUT_STATUS" and aos.values == pytest.approx((0.5, 0.6, 0.7, 0.8))
    assert aos.t_us == 1_000_000
    assert sor.source == "SERVO_OUTPUT_RAW" and sor.values[:8] == tuple(float(x) for x in range(1100, 1900, 100))
    assert sor.t_us == 2_000_000
    assert c.stats.rx_messages == 9 and c.stats.rx_dropped == 0


def test_px4_bytewise_int_params_survive_nan_bit_patterns():
    """-1 and a signalling-NaN pattern as INT32: decoded from the raw bytes, not the float."""
    v, c = Peer(), codec()
    for value in (-1, 0x7F800001):
        raw = struct.pack("<i", value) if value < 0 else struct.pack("<I", value)
        pkt = bytearray(v.pack(v.mav.param_value_encode(b"X", 1.0, 6, 1, 0)))
        # write the raw int bytes into the payload's first field and fix the CRC
        pkt[10:14] = raw
        crc = mavlink2.x25crc(bytes(pkt[1:-2]))
        crc.accumulate(struct.pack("B", mavlink2.MAVLink_param_value_message.crc_extra))
        pkt[-2:] = struct.pack("<H", crc.crc)
        (pv,) = of(c.feed(bytes(pkt)), ParamValue)
        assert pv.as_int(bytewise=True) == struct.unpack("<i", raw)[0]


def test_timesync_offset():
    assert timesync_offset_ns(now_ns=1_000, tc1_ns=10_500, ts1_ns=0) == (10_000, 1_000)


# ------------------------------------------------------------------------------------------ encode
def test_rates_setpoint_encodes_type_mask_128():
    c, ap = codec(), Peer(sysid=1)
    sp = rates_setpoint((0.1, -0.2, 0.3), 0.55, 12_345_678)
    (m,) = ap.parse(c.encode_setpoint(sp))
    assert m.get_type() == "SET_ATTITUDE_TARGET" and m.type_mask == 128
    assert (m.target_system, m.target_component) == (1, 1) and m.time_boot_ms == 12_345
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == pytest.approx((0.1, -0.2, 0.3), rel=1e-6)
    assert m.thrust == pytest.approx(0.55) and (m.get_srcSystem(), m.get_srcComponent()) == (245, 191)


def test_attitude_setpoint_encodes_type_mask_7_or_3_with_yaw_feedforward():
    c, ap = codec(), Peer()
    sp = attitude_setpoint((0.1, -0.05, 1.57), 0.5, 1_000_000)
    (m,) = ap.parse(c.encode_setpoint(sp))
    assert m.type_mask == 7 and list(m.q) == pytest.approx(sp.q_wxyz, abs=1e-7)
    sp = attitude_setpoint((0.1, -0.05, 1.57), 0.5, 1_000_000, yaw_rate_ff_rad_s=0.25)
    (m,) = ap.parse(c.encode_setpoint(sp))
    assert m.type_mask == 3 and m.body_yaw_rate == pytest.approx(0.25)
    assert m.type_mask & 128 == 0 and m.type_mask & 4 == 0  # attitude used; yaw rate used as feed-forward


def test_actuator_setpoint_encodes_group_0():
    c, ap = codec(), Peer()
    (m,) = ap.parse(c.encode_setpoint(actuator_setpoint((0.1, -0.2, 0.3, 0.5, 0, 0, 0, 0), 7_000_001)))
    assert m.get_type() == "SET_ACTUATOR_CONTROL_TARGET" and m.group_mlx == 0 and m.time_usec == 7_000_001
    assert list(m.controls) == pytest.approx([0.1, -0.2, 0.3, 0.5, 0, 0, 0, 0], abs=1e-7)


def test_commands_encode():
    c, ap = codec(), Peer()
    cases = [
        (c.arm(), 400, [1, 0]), (c.arm(force=True), 400, [1, 21196]), (c.disarm(force=True), 400, [0, 21196]),
        (c.set_mode_px4("OFFBOARD"), 176, [1, 6, 0]), (c.set_mode_px4("AUTO.LAND"), 176, [1, 4, 6]),
        (c.set_mode_px4("AUTO.LOITER"), 176, [1, 4, 3]), (c.set_mode_ardupilot("GUIDED_NOGPS"), 176, [1, 20]),
        (c.set_mode_ardupilot("LAND"), 176, [1, 9]), (c.set_message_interval(105, 5000), 511, [105, 5000]),
        (c.request_message(148), 512, [148, 0]),
    ]
    for data, command, params in cases:
        (m,) = ap.parse(data)
        assert m.get_type() == "COMMAND_LONG" and m.command == command
        got = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
        assert got == pytest.approx(params + [0] * (7 - len(params)))
        assert (m.target_system, m.target_component) == (1, 1)


def test_params_heartbeat_timesync_encode():
    c, ap = codec(), Peer()
    (m,) = ap.parse(c.param_request_read("MPC_THR_HOVER"))
    assert m.get_type() == "PARAM_REQUEST_READ" and m.param_id == "MPC_THR_HOVER" and m.param_index == -1
    (m,) = ap.parse(c.param_set("GUID_OPTIONS", 8.0, param_type=2))
    assert (m.param_id, m.param_value, m.param_type) == ("GUID_OPTIONS", 8.0, 2)
    (m,) = ap.parse(c.param_set("COM_OBL_RC_ACT", -1, param_type=6, bytewise=True))
    assert struct.pack("<f", m.param_value) == struct.pack("<i", -1)
    with pytest.raises(ValueError, match="signalling-NaN"):
        c.param_set("X", 0x7F800001, param_type=6, bytewise=True)
    with pytest.raises(ValueError, match="does not fit"):
        c.param_set("X", 2**31, param_type=6, bytewise=True)
    (m,) = ap.parse(c.heartbeat())
    assert (m.type, m.autopilot) == (18, 8)
    (m,) = ap.parse(c.timesync(0, 42))
    assert (m.tc1, m.ts1) == (0, 42)


def test_sequence_numbers_and_tx_counters():
    c, ap = codec(), Peer()
    seqs = [ap.parse(c.heartbeat())[0].get_seq() for _ in range(3)]
    assert seqs == [0, 1, 2]
    assert c.stats.tx_messages == 3 and c.stats.tx_by_type == {"HEARTBEAT": 3}


def test_companion_packets_round_trip_through_a_codec():
    """encode -> feed: a second codec playing the vehicle counts every type we send."""
    c = codec()
    rx = Codec(target_system=245)
    data = b"".join([c.encode_setpoint(rates_setpoint((0, 0, 0), 0.5, 0)), c.arm(), c.set_mode_px4("OFFBOARD"),
                     c.param_request_read("MPC_THR_HOVER"), c.param_set("A", 1.0), c.heartbeat(), c.timesync(0, 1),
                     c.encode_setpoint(actuator_setpoint((0,) * 8, 0))])
    ev = rx.feed(data)
    assert rx.stats.rx_by_type == {"SET_ATTITUDE_TARGET": 1, "COMMAND_LONG": 2, "PARAM_REQUEST_READ": 1,
                                   "PARAM_SET": 1, "HEARTBEAT": 1, "TIMESYNC": 1, "SET_ACTUATOR_CONTROL_TARGET": 1}
    assert [type(e) for e in ev] == [Heartbeat, Timesync] and rx.stats.rx_dropped == 0


# -------------------------------------------------------------------------------- garbage handling
def _valid_stream(v: Peer) -> tuple:
    data = attitude(v, 1) + px4_heartbeat(v, 6 << 16) + attitude(v, 2)
    return data, 3


@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(garbage=st.binary(max_size=600))
def test_random_bytes_never_raise(garbage):
    c = codec()
    c.feed(garbage)
    c.feed(garbage[: len(garbage) // 2])
    assert c.stats.rx_bytes == len(garbage) + len(garbage) // 2


@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(garbage=st.binary(min_size=1, max_size=400), split=st.integers(0, 1000))
def test_valid_frames_embedded_in_garbage_are_decoded(garbage, split):
    v, c = Peer(), codec()
    good, n = _valid_stream(v)
    stream = garbage + good + PAD
    k = split % len(stream)
    ev = c.feed(stream[:k]) + c.feed(stream[k:])
    assert [a.t_us for a in of(ev, AttitudeSample)] == [1000, 2000]
    assert len(of(ev, Heartbeat)) == 1
    assert c.stats.rx_garbage + c.stats.rx_bad_crc + c.stats.rx_unknown > 0


def test_truncated_frame_then_valid_frames():
    v, c = Peer(), codec()
    good, _ = _valid_stream(v)
    truncated = attitude(v, 99)[:-5]
    ev = c.feed(truncated + good + PAD)
    assert [a.t_us for a in of(ev, AttitudeSample)] == [1000, 2000]
    assert c.stats.rx_bad_crc >= 1


def test_frames_split_across_feeds_reassemble():
    v, c = Peer(), codec()
    good, _ = _valid_stream(v)
    ev = []
    for i in range(len(good)):
        ev += c.feed(good[i:i + 1])
    assert [a.t_us for a in of(ev, AttitudeSample)] == [1000, 2000] and c.stats.rx_dropped == 0


def test_every_single_bit_flip_is_dropped_counted_and_the_next_frame_survives():
    v = Peer()
    frame = attitude(v, 5)
    follow = attitude(v, 6)
    for i in range(len(frame) * 8):
        bad = bytearray(frame)
        bad[i // 8] ^= 1 << (i % 8)
        c = codec()
        ev = c.feed(bytes(bad) + follow + PAD)
        assert [a.t_us for a in of(ev, AttitudeSample)] == [6000], f"bit {i}"
        assert c.stats.rx_garbage + c.stats.rx_bad_crc + c.stats.rx_unknown >= 1, f"bit {i}"


def test_unknown_message_id_is_counted_and_rescanned():
    v, c = Peer(), codec()
    payload = b"\x01\x02\x03"
    header = bytes([0xFD, len(payload), 0, 0, 0, 1, 1]) + (60_000).to_bytes(3, "little")
    unknown = header + payload + b"\x00\x00"
    ev = c.feed(unknown + attitude(v, 8))
    assert c.stats.rx_unknown == 1 and [a.t_us for a in of(ev, AttitudeSample)] == [8000]


# ----------------------------------------------------------------------------------- wrong system
def test_wrong_system_is_dropped_and_counted():
    v1, v2 = Peer(sysid=1), Peer(sysid=2)
    c = codec()
    ev = c.feed(attitude(v2, 1) + px4_heartbeat(v2, 6 << 16) + attitude(v1, 2))
    assert [a.t_us for a in of(ev, AttitudeSample)] == [2000] and of(ev, Heartbeat) == []
    assert c.stats.rx_wrong_system == 2 and c.stats.rx_messages == 1


def test_target_zero_locks_onto_the_first_autopilot_heartbeat():
    gcs, ap, other = Peer(sysid=255, compid=190), Peer(sysid=7, compid=1), Peer(sysid=8, compid=1)
    c = Codec(target_system=0)
    c.feed(gcs.pack(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4)))
    assert c.target_system == 0  # a ground station does not lock the codec
    c.feed(px4_heartbeat(ap, 6 << 16))
    assert (c.target_system, c.target_component) == (7, 1)
    ev = c.feed(attitude(other, 1) + attitude(ap, 2))
    assert [a.t_us for a in of(ev, AttitudeSample)] == [2000] and c.stats.rx_wrong_system == 1
    (m,) = Peer().parse(c.arm())
    assert (m.target_system, m.target_component) == (7, 1)


# ------------------------------------------------------------------------------------------ signing
def _signed_vehicle(key: bytes) -> Peer:
    v = Peer()
    v.mav.signing.secret_key = key
    v.mav.signing.sign_outgoing = True
    v.mav.signing.timestamp = signing_timestamp(1_700_000_000_000_000)
    return v


def test_signed_link_accepts_good_and_rejects_bad_signatures():
    t0 = signing_timestamp(1_700_000_000_000_000)
    c = codec()
    c.setup_signing(KEY, initial_timestamp=t0)
    ev = c.feed(attitude(_signed_vehicle(KEY), 1))
    assert len(of(ev, AttitudeSample)) == 1
    ev = c.feed(attitude(_signed_vehicle(bytes(32)), 2) + attitude(Peer(), 3))  # wrong key, unsigned
    assert of(ev, AttitudeSample) == [] and c.stats.rx_bad_signature == 2
    c.setup_signing(KEY, initial_timestamp=t0, allow_unsigned=True)
    assert len(of(c.feed(attitude(Peer(), 4)), AttitudeSample)) == 1


def test_outgoing_packets_are_signed():
    c = codec()
    c.setup_signing(KEY, initial_timestamp=signing_timestamp(1_700_000_000_000_000), link_id=3)
    pkt = c.heartbeat()
    assert pkt[2] & 0x01 and len(pkt) == 10 + pkt[1] + 2 + 13
    ap = Peer()
    ap.mav.signing.secret_key = KEY
    (m,) = ap.parse(pkt)
    assert m.get_signed() and m.get_link_id() == 3
    with pytest.raises(ValueError):
        c.setup_signing(b"short", initial_timestamp=0)


def test_signing_timestamp_epoch():
    assert signing_timestamp(1_420_070_400_000_000) == 0
    assert signing_timestamp(1_420_070_401_000_000) == 100_000


def test_datagram_mode_does_not_let_garbage_swallow_the_next_datagram():
    """A garbage datagram ending in a frame header (0xFD + a large length) must not eat the valid
    datagram that follows when the link is datagram-based."""
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    class _B:
        data = b""

        def write(self, b):
            self.data += b

    buf = _B()
    m = mav2.MAVLink(buf, srcSystem=1, srcComponent=1)
    m.heartbeat_send(2, 12, 1, 0, 3)
    valid = buf.data
    trap = b"\x00\x01\xfd\xff\x00\x00\x07\x01\x01"          # a v2 header claiming a 255-byte payload
    stream, dgram = Codec(), Codec()
    assert stream.feed(trap) == [] and dgram.feed(trap, datagram=True) == []
    assert dgram.stats.rx_garbage_bytes > 0
    assert len(dgram.feed(valid, datagram=True)) == 1       # decoded at once
    assert stream.feed(valid) == []                          # swallowed as the trap's payload


# ------------------------------------------------------------------------- datagram fast path
_F32 = st.floats(-1e6, 1e6, allow_nan=False, width=32)


def _sensor_frames(v: Peer, t: int, vals: list, zero_tail: bool) -> bytes:
    """One datagram with the fast-path messages (and a message without handler) carrying vals."""
    a = [0.0] * 6 if zero_tail else vals[:6]       # zeros at the end: MAVLink 2 truncates the payload
    m = v.mav
    return b"".join([
        v.pack(m.highres_imu_encode(t, *vals[:9], *a[:4], 0x1FFF if not zero_tail else 0x003F)),
        v.pack(m.attitude_encode(t // 1000, *vals[:6])),
        v.pack(m.local_position_ned_encode(t // 1000, *vals[3:9])),
        v.pack(m.altitude_encode(t, *vals[:5], 0.0 if zero_tail else vals[5])),
        v.pack(m.timesync_encode(t * 1000, t)),
        v.pack(m.global_position_int_encode(t // 1000, 1, 2, 3, 4, 5, 6, 7, 8)),
        v.pack(m.attitude_quaternion_encode(t // 1000, 1.0, *vals[:3], *vals[3:6], vals[5:9])),
        v.pack(m.distance_sensor_encode(t // 1000, 10, 4000, 150, 0, 1, 25, 0, 0.1, 0.2, vals[:4], 90)),
        v.pack(m.sys_status_encode(1, 2, 3, 400, 12000, 150, 80, 5, 0, 0, 0, 0, 0)),
        v.pack(m.extended_sys_state_encode(0, 2)),
        v.pack(m.actuator_output_status_encode(t, 4, [abs(x) % 1.0 for x in vals] + [0.0] * 23)),
        v.pack(m.servo_output_raw_encode(t % 2**32, 0, 1000, 1100, 1200, 1300, 0, 0, 0, 0)),
        v.pack(m.command_ack_encode(400, 0, 0, 0, 245, 191)),
        v.pack(m.param_value_encode(b"MPC_THR_HOVER", vals[0], 9, 100, 3)),
        v.pack(m.statustext_encode(4, b"Preflight Fail: test")),
    ])


@settings(max_examples=40, deadline=None, derandomize=True)
@given(t=st.integers(1, 2**40), vals=st.lists(_F32, min_size=9, max_size=9), zero_tail=st.booleans())
def test_datagram_fast_path_gives_the_events_and_counters_of_pymavlinks_decode(t, vals, zero_tail):
    """The whole-datagram path decodes the handled messages (array fields too) by their struct layout: the
    events, the counters and the bytes handed to the recorder equal those of the byte-by-byte parser,
    which hands every frame to pymavlink's decode."""
    v = Peer()
    data = _sensor_frames(v, t, vals, zero_tail)
    fast, careful = codec(), codec()
    rec_fast, rec_careful = [], []
    fast.on_message_bytes, careful.on_message_bytes = rec_fast.append, rec_careful.append
    ev_fast = fast.feed(data, datagram=True)
    ev_careful = []
    for i in range(len(data)):
        ev_careful += careful.feed(data[i:i + 1])
    assert ev_fast == ev_careful and len(ev_fast) >= 10
    assert fast.stats.rx_by_type == careful.stats.rx_by_type
    assert fast.stats.rx_messages == careful.stats.rx_messages == 15
    assert rec_fast == rec_careful and b"".join(rec_fast) == data


def test_datagram_fast_path_bad_crc_is_counted_and_the_rest_decodes():
    """A fast-path frame with a wrong CRC sends the datagram to the careful parser: that frame is counted
    as a bad CRC, the others in the datagram are decoded, the next datagram takes the fast path again."""
    v, c = Peer(), codec()
    good = _sensor_frames(v, 5000, [0.1 * k for k in range(9)], False)
    bad = bytearray(good)
    bad[20] ^= 0x40                                  # inside the first frame (HIGHRES_IMU) payload
    ev = c.feed(bytes(bad), datagram=True)
    assert c.stats.rx_bad_crc == 1
    # ATTITUDE and ATTITUDE_QUATERNION both give one
    assert [type(e).__name__ for e in ev].count("AttitudeSample") == 2 and not of(ev, ImuSample)
    ev2 = c.feed(_sensor_frames(v, 10000, [0.1 * k for k in range(9)], False), datagram=True)
    assert len(of(ev2, ImuSample)) == 1 and c.stats.rx_bad_crc == 1


@settings(max_examples=25, deadline=None, derandomize=True)
@given(t=st.integers(1, 2**40), vals=st.lists(_F32, min_size=9, max_size=9), zero_tail=st.booleans())
def test_fast_decoder_field_views_equal_pymavlinks_messages(t, vals, zero_tail):
    """Field for field, every frame the fast path decodes itself gives pymavlink's decoded message (arrays
    as lists of all their values, truncated MAVLink 2 payloads zero-padded)."""
    from flightctl.mavlink.codec import _payload_fields
    from flightctl.mavlink.wire import FRAME, parse_header, scan

    v, c = Peer(), codec()
    data = _sensor_frames(v, t, vals, zero_tail)
    ofs, checked = 0, 0
    while ofs < len(data):
        h = parse_header(data, ofs)
        frame = data[ofs:ofs + h.size]
        spec = c._fast.get(h.msgid)
        if spec is not None and spec[2] is not None:
            assert scan(data, ofs, len(data), c._crcs)[0] == FRAME
            view = _payload_fields(data, ofs + 10, data[ofs + 1], spec)
            want = mavlink2.MAVLink(None).decode(bytearray(frame)).to_dict()
            want.pop("mavpackettype")
            assert view._asdict() == want, spec[0]
            checked += 1
        ofs += h.size
    assert checked == 12     # GLOBAL_POSITION_INT too (an altitude source); not the three pymavlink decodes


def _frames(data: bytes) -> list:
    from flightctl.mavlink.wire import parse_header

    out, ofs = [], 0
    while ofs < len(data):
        size = parse_header(data, ofs).size
        out.append(data[ofs:ofs + size])
        ofs += size
    return out


_RX_COUNTERS = ("rx_bytes", "rx_messages", "rx_by_type", "rx_bad_crc", "rx_garbage", "rx_garbage_bytes", "rx_unknown",
                "rx_bad_signature", "rx_wrong_system", "rx_invalid", "rx_parser_errors")


@settings(max_examples=40, deadline=None, derandomize=True)
@given(t=st.integers(1, 2**40), vals=st.lists(_F32, min_size=9, max_size=9), zero_tail=st.booleans(),
       target=st.sampled_from([0, 1, 2]))
def test_feed_packet_gives_the_events_and_counters_of_feed(t, vals, zero_tail, target):
    """The replay's per-record decoder (feed_packet: the fast path, messages without handler only counted,
    HEARTBEAT and text messages by pymavlink's decode) gives, packet by packet, the events and the counters
    of the careful byte-by-byte parser, from the target system, another one, or with no target yet."""
    v, other = Peer(), Peer(sysid=2)
    frames = (_frames(_sensor_frames(v, t, vals, zero_tail)) + [px4_heartbeat(v, 6 << 16)]
              + _frames(_sensor_frames(other, t + 1, vals, zero_tail)))
    fast, checked, careful = Codec(target_system=target), Codec(target_system=target), Codec(target_system=target)
    checked.packets_crc_checked = True      # a replay's records: the reader checked their CRCs
    for frame in frames:
        want = careful.feed(frame)
        assert fast.feed_packet(frame) == want and checked.feed_packet(frame) == want, frame[:10].hex()
        for name in _RX_COUNTERS:
            assert getattr(fast.stats, name) == getattr(careful.stats, name) == getattr(checked.stats, name), name
    assert fast.target_system == careful.target_system == checked.target_system


@settings(max_examples=60, deadline=None, derandomize=True)
@given(body=st.binary(min_size=11, max_size=300), extra=st.integers(0, 255))
def test_frame_crc_is_pymavlinks_x25_with_or_without_fastcrc(body, extra):
    """wire.frame_crc and crc_ok (fastcrc's CRC-16/MCRF4XX called directly when pymavlink uses it) equal
    pymavlink's pure-Python X.25 over the frame after its marker plus CRC_EXTRA, on either branch."""
    from pymavlink.generator.mavcrc import x25crc_slow

    from flightctl.mavlink import wire

    frame = bytes([0xFD, min(len(body) - 9, 255)]) + body
    head = frame[:10 + frame[1]]
    want = x25crc_slow(head[1:] + bytes((extra,))).crc
    saved = wire._MCRF4XX
    try:
        for fn in (saved, None):
            wire._MCRF4XX = fn
            assert wire.frame_crc(head, extra) == want
            full = head + struct.pack("<H", want)
            assert wire.crc_ok(full, 0, 10, 7, {7: extra}) is True
            assert wire.crc_ok(full, 0, 10, 7, {7: extra ^ 1}) is False
            assert wire.crc_ok(full, 0, 10, 8, {7: extra}) is None
    finally:
        wire._MCRF4XX = saved


def test_feed_packet_drops_and_counts_bad_records():
    """feed_packet on a damaged record: a bad CRC of a decoded message, an unknown message id, a packet with
    no start marker or cut inside its header are dropped and counted; the next good packet decodes."""
    v, c = Peer(), codec()
    good = attitude(v, 7)
    bad = bytearray(good)
    bad[12] ^= 0x10
    assert c.feed_packet(bytes(bad)) == [] and c.stats.rx_bad_crc == 1
    header = bytes([0xFD, 3, 0, 0, 0, 1, 1]) + (60_000).to_bytes(3, "little")
    assert c.feed_packet(header + b"\x01\x02\x03\x00\x00") == [] and c.stats.rx_unknown == 1
    assert c.feed_packet(b"\x00" + good[1:]) == [] and c.feed_packet(good[:5]) == []
    assert c.stats.rx_garbage == 2 and c.stats.rx_garbage_bytes == len(good) + 5
    assert [a.t_us for a in of(c.feed_packet(good), AttitudeSample)] == [7000] and c.stats.rx_messages == 1


@settings(max_examples=30, deadline=None, derandomize=True)
@given(vals=st.lists(st.one_of(st.just(0.0), _F32), min_size=8, max_size=8), t=st.integers(0, 2**40))
def test_setpoint_encoder_gives_pymavlinks_bytes(vals, t):
    """SET_ATTITUDE_TARGET and SET_ACTUATOR_CONTROL_TARGET packed without a message object are the bytes
    pymavlink's send produces (trailing-zero truncation, sequence numbers through their wrap), with the
    same counters; a codec with a send callback takes pymavlink's path."""
    check_setpoint_encoder(codec(), codec(), vals, t)
    # no target known yet: the payloads end in zeros, which MAVLink 2 truncates
    check_setpoint_encoder(Codec(target_system=0, target_component=0), Codec(target_system=0, target_component=0),
                           vals, t)


def check_setpoint_encoder(fast, slow, vals, t):
    slow._mav.send_callback = lambda *a, **k: None          # forces pymavlink's send
    for k in range(260):
        q = (1.0, 0.0, 0.0, 0.0) if k % 2 else tuple(vals[:4])
        a = fast.set_attitude_target(t // 1000 + k, 128 if k % 3 else 7, q, vals[4:7], vals[7])
        b = slow.set_attitude_target(t // 1000 + k, 128 if k % 3 else 7, q, vals[4:7], vals[7])
        assert a == b
        a = fast.set_actuator_control_target(t + k, vals)
        b = slow.set_actuator_control_target(t + k, vals)
        assert a == b
    assert fast.stats.tx_by_type == slow.stats.tx_by_type and fast.stats.tx_bytes == slow.stats.tx_bytes
    assert fast._mav.seq == slow._mav.seq and fast._mav.total_bytes_sent == slow._mav.total_bytes_sent


# --------------------------------------------------------------------------- the one framer vs pymavlink
class _ParsedByPymavlink(Codec):
    """The codec framed by pymavlink's own parser, as it was before the one framer: ``parse_char`` with
    ``robust_parsing``, a rejected frame's bytes after its start marker put back in front of the parser, a
    datagram's unfinished frame dropped. The reference the framer (flightctl.mavlink.wire.scan) is held to."""

    def feed(self, data: bytes, datagram: bool = False) -> list:
        m, st, events = self._mav, self.stats, []
        m.robust_parsing = True
        st.rx_bytes += len(data)
        chunk = bytes(data)
        while True:
            msg = m.parse_char(chunk)
            chunk = b""
            if msg is None:
                left = len(m.buf) - m.buf_index
                if datagram and left > 0:
                    st.rx_garbage += 1
                    st.rx_garbage_bytes += left
                    m.buf, m.buf_index, m.expected_length = bytearray(), 0, mavlink2.HEADER_LEN_V1 + 2
                return events
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                reason = str(msg.reason)
                if reason == "Bad prefix":
                    st.rx_garbage += 1
                    st.rx_garbage_bytes += len(msg.data)
                elif reason == "Invalid signature":
                    st.rx_bad_signature += 1
                else:
                    st.rx_bad_crc += 1
                    self._put_back(bytes(msg.data))
                continue
            if mtype.startswith("UNKNOWN_"):
                if not self._take_extra(bytes(msg.get_msgbuf()), events):
                    st.rx_unknown += 1
                    self._put_back(bytes(msg.get_msgbuf()))
                continue
            try:
                self._dispatch(msg, events)
            except Exception:
                st.rx_parser_errors += 1

    def _put_back(self, frame: bytes) -> None:
        m = self._mav
        m.buf = bytearray(frame[1:]) + m.buf[m.buf_index:]
        m.buf_index, m.expected_length = 0, mavlink2.HEADER_LEN_V1 + 2


def _damaged_link(seed: int, n_pieces: int) -> bytes:
    """Frames of every kind the codec reads (and one it does not know), MAVLink 1, other systems, garbage with
    start markers in it, frames with a flipped byte, cut frames and bad incompat flags, in a seeded order."""
    import random

    rng = random.Random(seed)
    v, other = Peer(), Peer(sysid=2)
    vals = [rng.uniform(-100, 100) for _ in range(9)]
    good = _frames(_sensor_frames(v, 1000 + seed, vals, rng.random() < 0.5)) + [px4_heartbeat(v, 6 << 16)]
    v1 = Peer()
    v1.mav.WIRE_PROTOCOL_VERSION = "1.0"
    pieces = []
    for _ in range(n_pieces):
        f = rng.choice(good)
        r = rng.random()
        if r < 0.45:
            pieces.append(f)
        elif r < 0.55:
            pieces.append(rng.choice(_frames(_sensor_frames(other, 7, vals, False))))
        elif r < 0.65:
            pieces.append(bytes(rng.choice((0x00, 0x55, 0xFD, 0xFE, 0x01)) for _ in range(rng.randint(1, 30))))
        elif r < 0.75:
            b = bytearray(f)
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            pieces.append(bytes(b))
        elif r < 0.83:
            pieces.append(f[:rng.randrange(1, len(f))])
        elif r < 0.88:
            b = bytearray(f)
            b[2] |= 0x02                                   # an incompat flag MAVLink 2 does not define
            pieces.append(bytes(b))
        elif r < 0.93:
            pieces.append(bytes([0xFD, 3, 0, 0, 0, 1, 1]) + (60_000).to_bytes(3, "little") + b"\x01\x02\x03\x00\x00")
        else:
            pieces.append(v1.pack(v1.mav.attitude_encode(5, *vals[:6])))
    return b"".join(pieces)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 30), datagram=st.booleans(), chunk=st.integers(1, 200),
       target=st.sampled_from([0, 1]))
def test_the_framer_gives_the_events_and_counters_of_pymavlinks_parser(seed, n, datagram, chunk, target):
    """On a damaged link (garbage, cut and corrupted frames, bad flags, unknown ids, MAVLink 1, another system),
    fed as datagrams or as stream chunks of any size, the codec's framer gives the events, the counters and the
    recorded bytes that pymavlink's own parser gives."""
    data = _damaged_link(seed, n)
    ours, ref = Codec(target_system=target), _ParsedByPymavlink(target_system=target)
    rec_ours, rec_ref = [], []
    ours.on_message_bytes, ref.on_message_bytes = rec_ours.append, rec_ref.append
    ev_ours, ev_ref = [], []
    for i in range(0, len(data), chunk):
        ev_ours += ours.feed(data[i:i + chunk], datagram=datagram)
        ev_ref += ref.feed(data[i:i + chunk], datagram=datagram)
    assert ev_ours == ev_ref
    assert rec_ours == rec_ref
    for name in _RX_COUNTERS:
        assert getattr(ours.stats, name) == getattr(ref.stats, name), name
    assert ours.target_system == ref.target_system


def test_the_reference_parser_is_not_the_framer():
    # the comparison above means something only if the two differ somewhere a damaged link reaches: the plain
    # pymavlink parser (no put-back) loses the frames behind a spurious start marker, the framer does not
    v = Peer()
    data = b"\xfd\x20" + attitude(v, 7) + PAD[:40]
    plain = Codec(target_system=1)
    m = plain._mav
    m.robust_parsing = True
    lost = [x for x in (m.parse_buffer(data) or []) if x.get_type() == "ATTITUDE"]
    assert lost == [] and of(Codec(target_system=1).feed(data, datagram=True), AttitudeSample)
