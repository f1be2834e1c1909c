"""Sans-IO MAVLink 2 codec of the companion: bytes in -> typed events, setpoints and commands -> bytes.

No sockets and no clock: :meth:`Codec.feed` takes the bytes of a datagram (or any chunk of a serial
stream) and returns events, and every ``encode``/command method returns the bytes of one packet for
the caller to send (and to log in the .tlog). It wraps pymavlink's generated ``MAVLink`` object of the
``ardupilotmega`` v2.0 dialect (a superset of ``common``), imported directly so that it does not
depend on, or change, ``pymavlink.mavutil``'s process-global dialect.

Receiving
---------
* Framing is the one framer, :func:`flightctl.mavlink.wire.scan` (pymavlink's frame layout and X.25 CRC), for
  datagrams, stream chunks and .tlog records alike, so garbage, truncated frames and bad-CRC frames never
  raise; they are dropped and counted in :class:`CodecStats`. As pymavlink's own parser does, a frame rejected
  for its CRC, flags or id is rescanned from the byte after its start marker, so valid frames embedded in
  garbage are still decoded (a spurious start byte in garbage cannot swallow the real frames after it).
  Message ids outside the dialect cannot be CRC-checked, so they are counted and rescanned the same way.
  pymavlink's ``decode`` reads HEARTBEAT, text messages, MAVLink 1 and signed frames and checks signatures;
  the other messages are read by their pymavlink struct layouts (:func:`_fast_table`).
* Messages from a system other than the target are dropped and counted (``rx_wrong_system``). With
  ``target_system=0`` the codec locks onto the first HEARTBEAT from an autopilot.
* Timestamps come from the message (time_boot_ms x 1000, or time_usec), on the autopilot's clock.

Sensor messages become :mod:`flightctl.types` samples, the rest :mod:`flightctl.mavlink.events`:

=========================  ==========================================================================
HIGHRES_IMU                ImuSample (gyro FRD rad/s, accel FRD m/s^2) when fields_updated has bits 0-5;
                           MagSample (xmag..zmag, gauss) with bits 6-8;
                           BaroSample from pressure_alt (bit 11) if ``baro_from='HIGHRES_IMU'``
ATTITUDE                   AttitudeSample (roll, pitch, yaw) + BodyRates (rollspeed..)
ATTITUDE_QUATERNION        AttitudeSample via frames.quaternion_to_euler + BodyRates
LOCAL_POSITION_NED         PositionSample (x, y) + LocalPosition; BaroSample (-z) if
                           ``baro_from='LOCAL_POSITION_NED'``
ALTITUDE                   BaroSample (altitude_local) if ``baro_from='ALTITUDE'`` (the default)
GLOBAL_POSITION_INT        BaroSample (relative_alt, mm -> m) if ``baro_from='GLOBAL_POSITION_INT'``
ATTITUDE_TARGET            AttitudeTarget (the autopilot's own attitude target; ArduPilot integrates
                           body-rate setpoints into it)
RAW_IMU, SCALED_IMU,       ImuSample and MagSample where no HIGHRES_IMU comes (ArduPilot): mg, mrad/s,
SCALED_IMU2, SCALED_IMU3   mgauss (:func:`ardupilot_imu_si`); one IMU, the lowest instance seen
SCALED_PRESSURE, _2, _3    BaroSample where no ALTITUDE comes (ArduPilot) and ``baro_from='ALTITUDE'``:
                           the height above the first sample from hPa and cdegC (:func:`pressure_height_m`)
DISTANCE_SENSOR            RangeSample [m] when orientation is MAV_SENSOR_ROTATION_PITCH_270 (down)
HEARTBEAT                  Heartbeat (autopilot kind, armed, decoded mode)
COMMAND_ACK, STATUSTEXT,   CommandAck, StatusText, ParamValue, ExtendedSysState, SysStatus, Timesync
PARAM_VALUE, EXTENDED_SYS_STATE, SYS_STATUS, TIMESYNC
ACTUATOR_OUTPUT_STATUS,    ActuatorOutputs
SERVO_OUTPUT_RAW
=========================  ==========================================================================

Messages with non-finite sensor fields are dropped and counted (``rx_invalid``), and so are attitudes no
autopilot sends: ATTITUDE angles outside the ranges MAVLink defines (roll and yaw in [-pi, pi], pitch in
[-pi/2, pi/2], a float's rounding allowed), body rates beyond :data:`BODY_RATE_MAX_RAD_S` (past any gyro's
range), an ATTITUDE_QUATERNION that is not a unit quaternion, a LOCAL_POSITION_NED beyond
:data:`LOCAL_POSITION_MAX_M` or faster than :data:`VELOCITY_MAX_M_S`. Such a value is damage on the link, not a
flip or an impact: passed on it would have tripped the crash detector (a roll of 1e30 rad is no tilt, a descent
at 1e30 m/s no impact). A real flip stays in range (roll near pi) and is passed on.

Sending
-------
SET_ATTITUDE_TARGET (rates: type_mask 128; attitude: 7, or 3 with yaw-rate feed-forward),
SET_ACTUATOR_CONTROL_TARGET group 0, COMMAND_LONG (arm/disarm, DO_SET_MODE, SET_MESSAGE_INTERVAL,
REQUEST_MESSAGE), PARAM_REQUEST_READ, PARAM_SET, HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) and TIMESYNC.

Signing
-------
pymavlink's ``MAVLink`` object has no ``setup_signing`` (that method belongs to ``mavutil``'s
connections, which also read the wall clock for the initial timestamp); :meth:`Codec.setup_signing`
sets the same fields and takes the initial timestamp as an argument (:func:`signing_timestamp`).
Rejected signatures are counted in ``rx_bad_signature`` (signing failures must be loud).
"""

from __future__ import annotations

import functools
import math
import struct
from collections import namedtuple
from dataclasses import dataclass, field
from math import isfinite
from types import SimpleNamespace

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightctl.autopilots.ardupilot import attitude_type_mask
from flightctl.frames import quaternion_to_euler
from flightctl.frozen import maker
from flightctl.mavlink.events import (ActuatorOutputs, AttitudeTarget, AutopilotEvent, AutopilotVersion, BodyRates,
                                      CommandAck, ExtendedSysState, Heartbeat, LocalPosition, ParamValue, RangeSample,
                                      StatusText, SysStatus, Timesync)
from flightctl.mavlink.wire import (BAD_CRC, FRAME, GARBAGE, MAGIC_V2, PARTIAL, SCAN_NAMES, UNKNOWN, crc_extras,
                                   crc_ok, frame_crc, parse_header, scan)
from flightctl.types import (ActuatorSetpoint, AttitudeSample, AttitudeSetpoint, BaroSample, ImuSample, MagSample,
                             PositionSample, RatesSetpoint, Setpoint)

#: ATTITUDE's angle ranges (MAVLink: roll and yaw -pi..pi, pitch -pi/2..pi/2), with room for a float's rounding
ROLL_MAX_RAD = YAW_MAX_RAD = math.pi + 1e-3
PITCH_MAX_RAD = 0.5 * math.pi + 1e-3
#: body rates beyond any gyro's range (the common 2000 deg/s is 34.9 rad/s) [rad/s]
BODY_RATE_MAX_RAD_S = 50.0
#: an ATTITUDE_QUATERNION further than this from unit length is damage (autopilots send normalised ones;
#: a damaged component is far off, 1e30 or 0)
QUATERNION_NORM_TOL = 0.1
#: a LOCAL_POSITION_NED further than this from its origin [m] (the Earth's half circumference is 2e7 m), or
#: faster than this [m/s] (no multicopter, nor any autopilot's estimate of one), is damage
LOCAL_POSITION_MAX_M = 2.0e7
VELOCITY_MAX_M_S = 1000.0

DIALECT = mavlink2

# --------------------------------------------------------------------------------------- constants
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_SENSOR_ROTATION_PITCH_270 = 25
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
MAV_PARAM_TYPE_REAL32 = 9
ARM_FORCE_MAGIC = 21196.0

ATTITUDE_TARGET_IGNORE_ROLL_RATE = 1
ATTITUDE_TARGET_IGNORE_PITCH_RATE = 2
ATTITUDE_TARGET_IGNORE_YAW_RATE = 4
ATTITUDE_TARGET_IGNORE_THRUST = 64
ATTITUDE_TARGET_IGNORE_ATTITUDE = 128
TYPE_MASK_RATES = ATTITUDE_TARGET_IGNORE_ATTITUDE                        # 128
TYPE_MASK_ATTITUDE = 7                                                   # ignore the three body rates
TYPE_MASK_ATTITUDE_YAW_FF = ATTITUDE_TARGET_IGNORE_ROLL_RATE | ATTITUDE_TARGET_IGNORE_PITCH_RATE  # 3

HIGHRES_IMU_ACCEL_GYRO_BITS = 0x3F      # fields_updated bits 0-2 (xacc..zacc) and 3-5 (xgyro..zgyro)
HIGHRES_IMU_MAG_BITS = 0x1C0            # fields_updated bits 6-8 (xmag..zmag)
HIGHRES_IMU_PRESSURE_ALT_BIT = 1 << 11
BARO_SOURCES = ("ALTITUDE", "HIGHRES_IMU", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT")
SIGNING_EPOCH_UNIX_S = 1420070400       # 2015-01-01T00:00:00Z

# ------------------------------------------------------------------- ArduPilot IMU and pressure (pure)
#: ArduPilot's GRAVITY_MSS [m/s^2]: RAW_IMU / SCALED_IMU* accelerations are accel * 1000 / GRAVITY_MSS [mg]
ARDUPILOT_GRAVITY_MSS = 9.80665
#: IMU and barometer messages of ArduPilot, by instance (0 = the primary sensor)
ARDUPILOT_IMU_RANK = {"RAW_IMU": 0, "SCALED_IMU": 0, "SCALED_IMU2": 1, "SCALED_IMU3": 2}
ARDUPILOT_PRESSURE_RANK = {"SCALED_PRESSURE": 0, "SCALED_PRESSURE2": 1, "SCALED_PRESSURE3": 2}
_MG_TO_M_S2 = ARDUPILOT_GRAVITY_MSS / 1000.0
#: ISA troposphere: temperature lapse rate [K/m] and the exponent R L / g of p(h)
_ISA_LAPSE_K_M, _ISA_EXPONENT = 0.0065, 0.190263


def ardupilot_imu_si(xacc, yacc, zacc, xgyro, ygyro, zgyro, xmag, ymag, zmag) -> tuple:
    """ArduPilot's RAW_IMU / SCALED_IMU* integers in SI: ((gyro FRD [rad/s]), (specific force FRD [m/s^2]),
    (magnetic field FRD [gauss])).

    ArduPilot fills both messages the same way (GCS_Common.cpp ``send_raw_imu`` / ``send_scaled_imu``):
    acceleration [mg] = accel [m/s^2] x 1000 / 9.80665, rate [mrad/s] = gyro [rad/s] x 1000, and the
    compass field in milligauss; body frame FRD, (0, 0, -1000) mg at rest (a specific force)."""
    return ((xgyro * 1e-3, ygyro * 1e-3, zgyro * 1e-3), (xacc * _MG_TO_M_S2, yacc * _MG_TO_M_S2, zacc * _MG_TO_M_S2),
            (xmag * 1e-3, ymag * 1e-3, zmag * 1e-3))


def pressure_height_m(press_hpa: float, ref_hpa: float, ref_temp_c: float) -> float:
    """Height [m, up] of static pressure ``press_hpa`` above the level where it was ``ref_hpa`` [hPa],
    in an ISA troposphere whose temperature there is ``ref_temp_c`` [degC]:
    h = T_ref / L (1 - (p / p_ref)^(R L / g)), L = 0.0065 K/m."""
    t_k = ref_temp_c + 273.15
    if not 150.0 < t_k < 400.0:          # an implausible temperature (a sensor without one): ISA's 15 degC
        t_k = 288.15
    return t_k / _ISA_LAPSE_K_M * (1.0 - (press_hpa / ref_hpa) ** _ISA_EXPONENT)


# ------------------------------------------------------------------------------------ mode helpers
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
                  8: "RATTITUDE", 9: "SIMPLE", 10: "TERMINATION"}
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 7: "RTGS",
                      8: "FOLLOW_TARGET", 9: "PRECLAND", 10: "VTOL_TAKEOFF"}
PX4_POSCTL_SUB_MODES = {0: "POSCTL", 1: "POSCTL.ORBIT", 2: "POSCTL.SLOW"}
ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
                    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
                    17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL",
                    22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
                    28: "TURTLE"}
# MAV_TYPE values flown by ArduCopter (quad, coaxial, helicopter, hexa, octo, tri, dodeca, deca)
_COPTER_TYPES = frozenset({2, 3, 4, 13, 14, 15, 29, 35})


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 HEARTBEAT custom_mode: main mode in byte 2, sub mode in byte 3 (``main << 16 | sub << 24``)."""
    if not (0 <= main <= 255 and 0 <= sub <= 255):
        raise ValueError(f"PX4 main and sub modes are bytes, got {main!r}, {sub!r}")
    return (main << 16) | (sub << 24)


def decode_px4_mode(custom_mode: int) -> str:
    """PX4 mode name from a HEARTBEAT custom_mode: 'OFFBOARD', 'AUTO.LAND', 'AUTO.LOITER', 'POSCTL', ...

    Unknown values come back as ``'PX4(main.sub)'``.
    """
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == 4:
        return f"AUTO.{PX4_AUTO_SUB_MODES[sub]}" if sub in PX4_AUTO_SUB_MODES else f"PX4({main}.{sub})"
    if main == 3:
        return PX4_POSCTL_SUB_MODES.get(sub, f"PX4({main}.{sub})")
    if main in PX4_MAIN_MODES:
        return PX4_MAIN_MODES[main]
    return f"PX4({main}.{sub})"


def px4_mode_from_name(name: str) -> tuple:
    """(main, sub) of a PX4 mode name as :func:`decode_px4_mode` writes it, e.g. 'AUTO.LAND' -> (4, 6)."""
    for main, n in PX4_MAIN_MODES.items():
        if n == name and main not in (3, 4):
            return main, 0
    for sub, n in PX4_POSCTL_SUB_MODES.items():
        if n == name:
            return 3, sub
    if name.startswith("AUTO."):
        for sub, n in PX4_AUTO_SUB_MODES.items():
            if n == name[5:]:
                return 4, sub
    raise ValueError(f"unknown PX4 mode {name!r}")


def ardupilot_mode_name(mode_number: int) -> str:
    """ArduCopter mode name of a custom_mode number (4 -> 'GUIDED', 20 -> 'GUIDED_NOGPS', 9 -> 'LAND')."""
    return ARDUCOPTER_MODES.get(mode_number, f"ArduPilot({mode_number})")


def ardupilot_mode_number(name: str) -> int:
    """ArduCopter custom_mode number of a mode name ('GUIDED_NOGPS' -> 20)."""
    for number, n in ARDUCOPTER_MODES.items():
        if n == name:
            return number
    raise ValueError(f"unknown ArduCopter mode {name!r}")


def autopilot_kind(autopilot_id: int) -> str:
    """'PX4', 'ArduPilot', 'none' (MAV_AUTOPILOT_INVALID) or 'other' for a MAV_AUTOPILOT value."""
    return {MAV_AUTOPILOT_PX4: "PX4", MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot",
            MAV_AUTOPILOT_INVALID: "none"}.get(autopilot_id, "other")


def decode_mode(autopilot_id: int, mav_type: int, base_mode: int, custom_mode: int) -> str:
    """Mode name from HEARTBEAT fields (PX4 main/sub modes; ArduCopter mode numbers).

    Returns 'UNKNOWN' when the custom-mode flag is clear, and a raw form such as
    ``'ArduPilot(type 10, mode 4)'`` for vehicles other than copters.
    """
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "UNKNOWN"
    if autopilot_id == MAV_AUTOPILOT_PX4:
        return decode_px4_mode(custom_mode)
    if autopilot_id == MAV_AUTOPILOT_ARDUPILOTMEGA:
        if mav_type in _COPTER_TYPES:
            return ardupilot_mode_name(custom_mode)
        return f"ArduPilot(type {mav_type}, mode {custom_mode})"
    return f"custom({custom_mode})"


def signing_timestamp(unix_time_us: int) -> int:
    """MAVLink 2 signing timestamp (10 us units since 2015-01-01 UTC) of a Unix time [us]."""
    return max(0, (int(unix_time_us) - SIGNING_EPOCH_UNIX_S * 1_000_000) // 10)


#: tc1 of the companion's marker records in its own .tlog (never transmitted; :meth:`Codec.tick_marker`)
MARKER_TC1 = {"tick": -1, "timeout": -2, "stop": -3}


def timesync_offset_ns(now_ns: int, tc1_ns: int, ts1_ns: int) -> tuple:
    """Clock offset and round trip from a TIMESYNC reply to our request (ts1 = our send time).

    Parameters
    ----------
    now_ns : int
        Our clock when the reply arrived [ns].
    tc1_ns : int
        The remote clock when it replied [ns].
    ts1_ns : int
        Our clock when we sent the request (echoed back) [ns].

    Returns
    -------
    (offset_ns, rtt_ns)
        remote_time ~= our_time + offset_ns, assuming a symmetric path.
    """
    rtt = now_ns - ts1_ns
    return tc1_ns - (ts1_ns + rtt // 2), rtt


def _enum_name(enum: str, value: int, prefix: str) -> str:
    entry = mavlink2.enums.get(enum, {}).get(value)
    return entry.name[len(prefix):] if entry is not None and entry.name.startswith(prefix) else str(value)


# ------------------------------------------------------------------------------------------ stats
@dataclass
class CodecStats:
    """Receive and send counters (mutable, owned by one :class:`Codec`).

    Attributes
    ----------
    rx_bytes : int
        Bytes fed.
    rx_messages : int
        Valid messages from the target system (decoded into events or not).
    rx_by_type : dict
        Message name -> count of valid messages from the target system.
    rx_bad_crc : int
        Frames dropped for a bad CRC, a bad length or invalid incompat flags.
    rx_garbage : int, rx_garbage_bytes : int
        Runs (and their bytes) skipped while looking for a start marker.
    rx_unknown : int
        Frames with a message id outside the dialect.
    rx_bad_signature : int
        Frames rejected by MAVLink 2 signing.
    rx_wrong_system : int
        Valid messages from another system, dropped.
    rx_invalid : int
        Valid messages dropped because a sensor field was not finite.
    rx_parser_errors : int
        Unexpected exceptions inside pymavlink (caught; the parser is reset).
    tx_messages, tx_bytes : int
        Packets and bytes encoded.
    tx_by_type : dict
        Message name -> count encoded.
    last_error : str or None
        The last drop reason, for diagnostics.
    """

    rx_bytes: int = 0
    rx_messages: int = 0
    rx_by_type: dict = field(default_factory=dict)
    rx_bad_crc: int = 0
    rx_garbage: int = 0
    rx_garbage_bytes: int = 0
    rx_unknown: int = 0
    rx_bad_signature: int = 0
    rx_wrong_system: int = 0
    rx_invalid: int = 0
    rx_parser_errors: int = 0
    tx_messages: int = 0
    tx_bytes: int = 0
    tx_by_type: dict = field(default_factory=dict)
    last_error: str | None = None

    @property
    def rx_dropped(self) -> int:
        """Frames and messages dropped for any reason (garbage runs included)."""
        return (self.rx_bad_crc + self.rx_garbage + self.rx_unknown + self.rx_bad_signature
                + self.rx_wrong_system + self.rx_invalid + self.rx_parser_errors)


class _Sink:
    """In-memory 'file' for pymavlink's MAVLink.send: keeps the last packet."""

    __slots__ = ("last",)

    def __init__(self) -> None:
        self.last = b""

    def write(self, buf: bytes) -> None:
        self.last = bytes(buf)


#: the per-sample events, positional in field order, at about half their constructors' cost (flightctl.frozen)
_make_imu, _make_mag, _make_attitude, _make_position, _make_baro = (
    maker(ImuSample), maker(MagSample), maker(AttitudeSample), maker(PositionSample), maker(BaroSample))
_make_local_position, _make_timesync = maker(LocalPosition), maker(Timesync)

#: a named tuple from an iterable of its fields (``_make`` without its Python-level call and length check)
_new_tuple = tuple.__new__


def _payload_fields(data, start: int, plen: int, spec: tuple):
    """The field view of a handled message's payload of plen bytes at data[start], as pymavlink's
    ``decode`` reads it: zero-padded to the message's size (MAVLink 2 truncates trailing zeros), unpacked
    by its struct layout (wire order, the order of its ``ordered_fieldnames``), an array field's values as
    a list. ``spec`` is the message's entry of :func:`_fast_table`."""
    _, _, unpacker, names, layout, view, zeros = spec
    if plen >= unpacker.size:              # the whole payload (and maybe extensions we do not know): no copy
        values = unpacker.unpack_from(data, start)
    else:                                  # (zeros: the message's size in zero bytes)
        values = unpacker.unpack(bytes(data[start:start + plen]) + zeros[plen:])
    if layout is not None:
        values = [values[i] if n == 0 else list(values[i:i + n]) for _, i, n in layout]
    if view is not None:        # (the named tuple's _make without its length check: the layout has the count)
        return _new_tuple(view, values)
    return SimpleNamespace(**dict(zip(names, values)))


#: handled messages that the whole-frame fast path leaves to pymavlink's ``decode``: HEARTBEAT (it can lock
#: the codec onto its target, :meth:`Codec._dispatch`) and COMMAND_ACK (their events carry the sender's
#: ids); and every message with a text field (pymavlink terminates it; :func:`_fast_table`)
_SLOW_TYPES = ("HEARTBEAT", "COMMAND_ACK")


#: Messages that PX4 main sends on its onboard link which pymavlink 2.4.50's dialect does not define (they
#: are in current MAVLink common/development): msgid -> (name, CRC_EXTRA, wire-order fields as (name, struct
#: code, count)). Without them each such frame could not be CRC-checked or skipped by its length, so its
#: bytes were rescanned one by one and counted as garbage (2.3-2.8 kB per PX4 flight). The CRC_EXTRA values
#: were computed from the field lists (MAVLink's rule: X.25 over "NAME type name ..." in wire order) and
#: checked against frames captured from PX4 SITL (all but EVENT, which that capture did not contain).
EXTRA_MESSAGES = {
    8: ("LINK_NODE_STATUS", 117, (("timestamp", "Q", 1), ("tx_rate", "I", 1), ("rx_rate", "I", 1),
                                  ("messages_sent", "I", 1), ("messages_received", "I", 1),
                                  ("messages_lost", "I", 1), ("rx_parse_err", "H", 1), ("tx_overflows", "H", 1),
                                  ("rx_overflows", "H", 1), ("tx_buf", "B", 1), ("rx_buf", "B", 1))),
    380: ("TIME_ESTIMATE_TO_TARGET", 232, (("safe_return", "i", 1), ("land", "i", 1), ("mission_next_item", "i", 1),
                                           ("mission_end", "i", 1), ("commanded_action", "i", 1))),
    410: ("EVENT", 160, (("id", "I", 1), ("event_time_boot_ms", "I", 1), ("sequence", "H", 1),
                         ("destination_component", "B", 1), ("destination_system", "B", 1), ("log_levels", "B", 1),
                         ("arguments", "B", 40))),
    411: ("CURRENT_EVENT_SEQUENCE", 106, (("sequence", "H", 1), ("flags", "B", 1))),
    435: ("AVAILABLE_MODES", 134, ()),      # counted only (not decoded: no field list needed)
    436: ("CURRENT_MODE", 193, ()),
}


def _extra_spec(name: str, crc_extra: int, fields: tuple, handled: frozenset) -> tuple:
    """The :func:`_fast_table` entry of an :data:`EXTRA_MESSAGES` message (decoded only when handled)."""
    if name not in handled or not fields:
        return (name, crc_extra, None, None, None, None, None)
    unpacker = struct.Struct("<" + "".join(f"{n}{c}" if n > 1 else c for _, c, n in fields))
    names = tuple(f[0] for f in fields)
    layout, start = [], 0
    for fname, _, n in fields:
        layout.append((fname, start, 0 if n == 1 else n))
        start += n
    layout = tuple(layout) if any(n > 1 for _, _, n in fields) else None
    return (name, crc_extra, unpacker, names, layout, namedtuple(f"{name}_fields", names), bytes(unpacker.size))


@functools.lru_cache(maxsize=4)
def _fast_table(handled: frozenset) -> tuple:
    """(table, CRC_EXTRA by msgid) of the whole-frame fast path. The table: msgid -> (type, CRC_EXTRA,
    struct layout, field names, array layout, field view class, zero payload) for every message type in
    ``handled`` that the fast path decodes itself, and (type, CRC_EXTRA, None, None, None, None, None) for
    every message of the dialect not in it (counted only).
    Field names are in wire order, the order of the unpacked values; the array layout is None without
    array fields, else one (name, first value, count) per field, count 0 for a scalar (pymavlink's
    ``decode`` groups an array's values into a list); the view class is a named tuple of the fields (None:
    SimpleNamespace); the zero payload is the message's full payload size in zero bytes (what MAVLink 2's
    truncation removed). Built once per set of types (the codecs share both dicts; nothing changes them)."""
    table = {}
    for msgid, cls in mavlink2.mavlink_map.items():
        name = cls.msgname
        if name not in handled:
            table[msgid] = (name, cls.crc_extra, None, None, None, None, None)
            continue
        if name in _SLOW_TYPES or "s" in cls.unpacker.format:       # "s": a char array
            continue
        names = tuple(cls.ordered_fieldnames)
        layout = None
        if sum(cls.lengths) != len(cls.lengths):
            layout, start = [], 0
            for fname, n in zip(names, cls.lengths):
                layout.append((fname, start, 0 if n == 1 else n))
                start += n
            layout = tuple(layout)
        try:                                   # the field view: a named tuple (attribute access, cheap to make)
            view = namedtuple(f"{name}_fields", names)
        except ValueError:                     # a field name a named tuple cannot take
            view = None
        table[msgid] = (name, cls.crc_extra, cls.unpacker, names, layout, view, bytes(cls.unpacker.size))
    for msgid, (name, crc_extra, fields) in EXTRA_MESSAGES.items():
        if msgid not in mavlink2.mavlink_map:      # (a newer pymavlink may define them itself)
            table[msgid] = _extra_spec(name, crc_extra, fields, handled)
    return table, {msgid: spec[1] for msgid, spec in table.items()}


@functools.lru_cache(maxsize=4)
def _framer_crcs(handled: frozenset) -> dict:
    """CRC_EXTRA by msgid of every message the framer accepts: pymavlink's dialect and :data:`EXTRA_MESSAGES`."""
    return {**crc_extras(), **_fast_table(handled)[1]}


# ------------------------------------------------------------------------------------------ codec
class Codec:
    """The companion's sans-IO MAVLink 2 codec.

    Parameters
    ----------
    source_system, source_component : int
        Our ids (defaults 245 and 191 = MAV_COMP_ID_ONBOARD_COMPUTER; pick a system id that no
        ground station on the link uses).
    target_system, target_component : int
        The autopilot. ``target_system=0`` locks onto the first autopilot HEARTBEAT;
        ``target_component=0`` takes that heartbeat's component.
    baro_from : str
        Which message feeds BaroSample: 'ALTITUDE' (altitude_local; default), 'HIGHRES_IMU'
        (pressure_alt) or 'LOCAL_POSITION_NED' (-z; ArduPilot does not stream ALTITUDE by default).
    body_rates : bool
        ATTITUDE and ATTITUDE_QUATERNION give a BodyRates event besides their AttitudeSample (default);
        False leaves it out (the companion, which does not use it). The messages are checked and
        counted the same either way.
    mag : bool
        HIGHRES_IMU's magnetometer fields (when its fields_updated says so) give a MagSample (default);
        False leaves them out, unread (a user whose estimator has no use for them, as the companion with
        the Kalman filter: a fifth of the events of a flight). The message is counted the same either way.
    """

    def __init__(self, source_system: int = 245, source_component: int = 191, target_system: int = 0,
                 target_component: int = 0, baro_from: str = "ALTITUDE", body_rates: bool = True,
                 mag: bool = True, auto_target: bool = True) -> None:
        if baro_from not in BARO_SOURCES:
            raise ValueError(f"baro_from must be one of {BARO_SOURCES}, got {baro_from!r}")
        self._sink = _Sink()
        self._mav = mavlink2.MAVLink(self._sink, srcSystem=source_system, srcComponent=source_component)
        self._signing = self._mav.signing        # (pymavlink keeps this one object; setup_signing fills it in)
        self._marker_mav = None
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        #: with target_system 0, lock onto the first autopilot HEARTBEAT (False: the user chooses and sets
        #: target_system itself, e.g. the companion, which also looks at MAV_TYPE and the component)
        self.auto_target = bool(auto_target)
        #: every system and component whose valid HEARTBEAT arrived, target or not: (sysid, compid) ->
        #: (MAV_AUTOPILOT, MAV_TYPE) (how a user sees that two autopilots share the link)
        self.heard: dict = {}
        self.baro_from = baro_from
        #: ATTITUDE and ATTITUDE_QUATERNION also give a BodyRates event (False: the AttitudeSample only, for
        #: a user that has no use for them, as the companion; a fifth of the events of a flight)
        self.body_rates = bool(body_rates)
        #: HIGHRES_IMU also gives a MagSample (False: not read, for a user that has no use for it)
        self.mag = bool(mag)
        self.stats = CodecStats()
        #: optional callback receiving the raw bytes of every valid message from the target
        #: system (e.g. a .tlog writer), called before the message is decoded
        self.on_message_bytes = None
        #: the packets given to :meth:`feed_packet` are records whose CRC their reader has checked already
        #: (a replay: :func:`flightctl.io.tlog.scan_tlog` keeps no record with a wrong CRC), so the fast path
        #: does not compute it again; as for the messages without handler, which it never checks
        self.packets_crc_checked = False
        #: ArduCopter drops a SET_ATTITUDE_TARGET whose body-rate fields are partly used: attitude setpoints
        #: then use all three rates or none (flightctl.autopilots.ardupilot.attitude_type_mask)
        self.rate_fields_all_or_none = False
        self._handlers = {
            "HIGHRES_IMU": self._highres_imu, "ATTITUDE": self._attitude,
            "ATTITUDE_QUATERNION": self._attitude_quaternion, "LOCAL_POSITION_NED": self._local_position,
            "ALTITUDE": self._altitude, "DISTANCE_SENSOR": self._distance_sensor, "HEARTBEAT": self._heartbeat,
            "COMMAND_ACK": self._command_ack, "STATUSTEXT": self._statustext, "PARAM_VALUE": self._param_value,
            "EXTENDED_SYS_STATE": self._extended_sys_state, "SYS_STATUS": self._sys_status,
            "TIMESYNC": self._timesync, "ACTUATOR_OUTPUT_STATUS": self._actuator_output_status,
            "SERVO_OUTPUT_RAW": self._servo_output_raw, "GLOBAL_POSITION_INT": self._global_position_int,
            "ATTITUDE_TARGET": self._attitude_target, "EVENT": self._event,
            "AUTOPILOT_VERSION": self._autopilot_version,
            **{name: functools.partial(self._ap_imu, name) for name in ARDUPILOT_IMU_RANK},
            **{name: functools.partial(self._ap_pressure, name) for name in ARDUPILOT_PRESSURE_RANK},
        }
        self._ap_imu_from = self._ap_baro_from = None      # the ArduPilot IMU / barometer message used
        self._ap_baro_ref = None                            # (hPa, degC) of its first sample
        #: the fast path's table by msgid and the CRC_EXTRA by msgid (:func:`_fast_table`, shared by the codecs)
        self._fast, self._fast_crc_extra = _fast_table(frozenset(self._handlers))
        #: the framer's CRC_EXTRA by msgid: the whole dialect and EXTRA_MESSAGES
        self._crcs = _framer_crcs(frozenset(self._handlers))
        self._rx = b""                     # the bytes of a stream's unfinished frame, until the next chunk

    # ------------------------------------------------------------------------------------ signing
    def setup_signing(self, secret_key: bytes, initial_timestamp: int, link_id: int = 0,
                      sign_outgoing: bool = True, allow_unsigned=False) -> None:
        """Enable MAVLink 2 signing (what ``mavutil.mavfile.setup_signing`` does, without the clock).

        Parameters
        ----------
        secret_key : bytes
            32-byte shared key.
        initial_timestamp : int
            Signing timestamp to start from, 10 us units since 2015-01-01 (:func:`signing_timestamp`).
        link_id : int
            Our link id, 0..255.
        sign_outgoing : bool
            Sign the packets we encode.
        allow_unsigned : bool or callable
            Accept unsigned (or badly signed) incoming messages: True, False, or ``f(msg_id) -> bool``.
        """
        if len(secret_key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(secret_key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"link_id must be 0..255, got {link_id}")
        s = self._mav.signing
        s.secret_key = bytes(secret_key)
        s.sign_outgoing = bool(sign_outgoing)
        s.link_id = int(link_id)
        s.timestamp = int(initial_timestamp)
        if callable(allow_unsigned):
            s.allow_unsigned_callback = lambda _mav, msg_id: bool(allow_unsigned(msg_id))
        elif allow_unsigned:
            s.allow_unsigned_callback = lambda _mav, _msg_id: True
        else:
            s.allow_unsigned_callback = None

    def disable_signing(self) -> None:
        """Stop signing and stop checking signatures."""
        s = self._mav.signing
        s.secret_key, s.sign_outgoing, s.allow_unsigned_callback, s.link_id = None, False, None, 0

    # ------------------------------------------------------------------------------------ receive
    def feed(self, data: bytes, datagram: bool = False) -> list:
        """Parse a chunk of received bytes; never raises.

        Parameters
        ----------
        data : bytes
            A datagram or any piece of a byte stream; frames may span calls.
        datagram : bool
            ``data`` is one whole UDP datagram: no frame continues into the next one, so whatever
            partial frame is left at its end is dropped (counted as garbage). Without this, a garbage
            datagram ending in a frame header would swallow the start of the next, valid datagram.

        Returns
        -------
        list
            Events in arrival order: flightctl.types samples and flightctl.mavlink.events objects.
        """
        self.stats.rx_bytes += len(data)
        buf = self._rx + bytes(data) if self._rx else bytes(data)
        events: list = []
        used = self._frames(buf, 0, self._crcs, events, datagram)
        self._rx = b"" if datagram else buf[used:]
        return events

    def _frames(self, buf: bytes, ofs: int, crcs, events: list, final: bool) -> int:
        """Decode every frame of ``buf`` from ``ofs`` on (the framer, :func:`flightctl.mavlink.wire.scan`), drop
        and count the rest; return the offset where an unfinished frame starts (``len(buf)`` if ``final``:
        it is dropped, counted as garbage). As pymavlink's parser does, a frame whose CRC, id or flags are
        wrong is rescanned from the byte after its start marker (a spurious marker in garbage must not
        swallow the real frames after it)."""
        st, n = self.stats, len(buf)
        fast = self._fast if self._signing.secret_key is None else {}      # (signing on: every frame is checked)
        handlers, accept = self._handlers, self._accept
        while ofs < n:
            what, size, msgid, src, hlen = scan(buf, ofs, n, crcs)
            if what == FRAME:
                spec = fast.get(msgid) if hlen == 10 and not buf[ofs + 2] & 1 else None
                if spec is None:
                    ofs = self._frame(buf, ofs, size, msgid, src, hlen, events)
                    continue
                mtype = spec[0]          # the usual case, inline: what _frame does for it
                try:
                    if accept(mtype, src):
                        if self.on_message_bytes is not None:
                            self.on_message_bytes(buf[ofs:ofs + size])
                        if spec[2] is not None:
                            handlers[mtype](_payload_fields(buf, ofs + 10, buf[ofs + 1], spec), events)
                except Exception as exc:  # a malformed field in a valid frame: drop that message only
                    st.rx_parser_errors += 1
                    st.last_error = f"{mtype}: {exc!r}"
                ofs += size
            elif what == GARBAGE:
                st.rx_garbage += 1
                st.rx_garbage_bytes += size
                st.last_error = "Bad prefix"
                ofs += size
            elif what == PARTIAL or ofs + size > n:      # (flags are judged on the whole frame, as pymavlink does)
                if not final:
                    return ofs
                st.rx_garbage += 1
                st.rx_garbage_bytes += n - ofs
                return n
            else:
                if what == UNKNOWN or (what == BAD_CRC and msgid not in mavlink2.mavlink_map):  # (an EXTRA id)
                    st.rx_unknown += 1
                    st.last_error = f"unknown message id {msgid}"
                else:
                    st.rx_bad_crc += 1
                    st.last_error = f"{SCAN_NAMES[what]} in msgID {msgid}"
                ofs += 1
        return ofs

    def _frame(self, buf: bytes, ofs: int, size: int, msgid: int, src: int, hlen: int, events: list) -> int:
        """Decode the whole frame at ``buf[ofs]`` into ``events``; return the offset to go on from.

        An unsigned v2 frame of a type in :attr:`_fast` is read by its own struct layout straight into a field
        view (:func:`_payload_fields`), or only counted when the codec has no handler for it; anything else
        (HEARTBEAT, text messages, MAVLink 1, signed frames, any frame while signing is on) goes through
        pymavlink's ``decode``, which also checks signatures."""
        st = self.stats
        spec = (self._fast.get(msgid) if hlen == 10 and not buf[ofs + 2] & 1 and self._signing.secret_key is None
                else None)
        if spec is not None:
            mtype = spec[0]
            try:
                if self._accept(mtype, src):
                    if self.on_message_bytes is not None:
                        self.on_message_bytes(buf[ofs:ofs + size])
                    if spec[2] is not None:
                        self._handlers[mtype](_payload_fields(buf, ofs + 10, buf[ofs + 1], spec), events)
            except Exception as exc:  # a malformed field in a valid frame: drop that message only
                st.rx_parser_errors += 1
                st.last_error = f"{mtype}: {exc!r}"
            return ofs + size
        try:
            msg = self._mav.decode(bytearray(buf[ofs:ofs + size]))
        except mavlink2.MAVError as exc:
            text = str(exc.message)
            st.last_error = text
            if "signature" in text.lower():       # the frame is consumed (pymavlink's parser does the same)
                st.rx_bad_signature += 1
                return ofs + size
            st.rx_bad_crc += 1
            return ofs + 1
        except Exception as exc:  # pymavlink should raise only MAVError; never let anything out
            st.rx_parser_errors += 1
            st.last_error = f"parser: {exc!r}"
            return ofs + size
        try:
            self._dispatch(msg, events)
        except Exception as exc:  # a malformed field in a valid frame: drop that message only
            st.rx_parser_errors += 1
            st.last_error = f"{msg.get_type()}: {exc!r}"
        return ofs + size

    def feed_packet(self, packet: bytes) -> list:
        """Decode one whole MAVLink packet (a .tlog record); never raises.

        The same framer and decoder as :meth:`feed`, on a packet that is one frame by construction: a record
        that is not (no start marker, cut inside its header) is one garbage run, one whose length disagrees
        with its header a bad frame, and nothing in it is rescanned. With :attr:`packets_crc_checked` the CRC
        their reader checked is not computed again. Results and counters are those :meth:`feed` gives for the
        same (whole, valid) packet.

        Parameters
        ----------
        packet : bytes
            One complete v1 or v2 frame (start marker to CRC, plus the signature if any).

        Returns
        -------
        list
            The events of the message (empty for unhandled, foreign or invalid ones).
        """
        events: list = []
        st = self.stats
        n = len(packet)
        st.rx_bytes += n
        what, size, msgid, src, hlen = (scan(packet, 0, n, None if self.packets_crc_checked else self._crcs)
                                        if n else (PARTIAL, 0, -1, -1, -1))
        if what == FRAME and size == n:
            spec = self._fast.get(msgid) if hlen == 10 and not packet[2] & 1 else None
            if spec is not None and self._signing.secret_key is None and self.on_message_bytes is None:
                mtype = spec[0]         # the replay's usual case, inline
                try:
                    if self._accept(mtype, src) and spec[2] is not None:
                        self._handlers[mtype](_payload_fields(packet, 10, packet[1], spec), events)
                except Exception as exc:
                    st.rx_parser_errors += 1
                    st.last_error = f"{mtype}: {exc!r}"
                return events
            self._frame(packet, 0, size, msgid, src, hlen, events)
            return events
        if what == GARBAGE or (what == PARTIAL and (hlen < 0 or n < hlen + 2)):
            st.rx_garbage += 1
            st.rx_garbage_bytes += n
            st.last_error = "Bad prefix"
        elif what == UNKNOWN or (what == BAD_CRC and msgid not in mavlink2.mavlink_map):
            st.rx_unknown += 1
            st.last_error = f"unknown message id {msgid}"
        else:                    # a bad CRC or flags, or a length that is not the header's
            st.rx_bad_crc += 1
            st.last_error = f"{SCAN_NAMES[what]} in msgID {msgid}"
        return events

    def _dispatch(self, msg, events: list) -> None:
        st = self.stats
        mtype = msg.get_type()
        if mtype.startswith("UNKNOWN_"):       # an EXTRA_MESSAGES id pymavlink does not know (MAVLink 1, signed)
            if self._take_extra(bytes(msg.get_msgbuf()), events):
                return
            st.rx_unknown += 1
            st.last_error = f"unknown message id {mtype[8:]}"
            return
        src = msg.get_srcSystem()
        if mtype == "HEARTBEAT":
            self.heard[(src, msg.get_srcComponent())] = (msg.autopilot, msg.type)
        if (self.target_system == 0 and self.auto_target and mtype == "HEARTBEAT"
                and msg.autopilot != MAV_AUTOPILOT_INVALID):
            self.target_system = src
            if self.target_component == 0:
                self.target_component = msg.get_srcComponent()
        if not self._accept(mtype, src):
            return
        if self.on_message_bytes is not None:
            self.on_message_bytes(bytes(msg.get_msgbuf()))
        handler = self._handlers.get(mtype)
        if handler is not None:
            handler(msg, events)

    def _take_extra(self, frame: bytes, events: list) -> bool:
        """A whole frame (from the stream parser) of an :data:`EXTRA_MESSAGES` id that pymavlink does not
        know: CRC-checked with our CRC_EXTRA, counted, recorded and (EVENT) decoded like any other message.
        False when it is not such a frame or its CRC is wrong (the caller then rescans it)."""
        try:
            h = parse_header(frame)
        except ValueError:
            return False
        if h is None or h.msgid not in EXTRA_MESSAGES or h.header_len != 10 or len(frame) < h.size:
            return False
        spec = self._fast.get(h.msgid)
        if spec is None or not crc_ok(frame, 0, 10, h.msgid, self._fast_crc_extra):
            return False
        if self._accept(spec[0], h.sysid):
            if self.on_message_bytes is not None:
                self.on_message_bytes(frame[:h.size])
            if spec[2] is not None:
                self._handlers[spec[0]](_payload_fields(frame, 10, frame[1], spec), events)
        return True

    def _accept(self, mtype: str, src: int) -> bool:
        """Count a valid message of type mtype from system src: False (counted as from the wrong
        system) unless src is the target, or no target is known yet."""
        st = self.stats
        if self.target_system != 0 and src != self.target_system:
            st.rx_wrong_system += 1
            st.last_error = f"{mtype} from system {src}, expected {self.target_system}"
            return False
        st.rx_messages += 1
        st.rx_by_type[mtype] = st.rx_by_type.get(mtype, 0) + 1
        return True

    def _invalid(self, mtype: str, why: str = "non-finite field") -> None:
        self.stats.rx_invalid += 1
        self.stats.last_error = f"{mtype}: {why}"

    # sensor messages ------------------------------------------------------------------------------
    # (the handlers' finite checks are spelled out, math.isfinite per value: a helper taking *values, as
    # before, cost four times as much)
    def _highres_imu(self, m, ev: list) -> None:
        t_us = int(m.time_usec)
        updated = m.fields_updated
        if (updated & HIGHRES_IMU_ACCEL_GYRO_BITS) == HIGHRES_IMU_ACCEL_GYRO_BITS:
            gx, gy, gz, ax, ay, az = m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc
            if not (isfinite(gx) and isfinite(gy) and isfinite(gz) and isfinite(ax) and isfinite(ay)
                    and isfinite(az)):
                self._invalid("HIGHRES_IMU")
                return
            ev.append(_make_imu(t_us, (gx, gy, gz), (ax, ay, az)))
        if self.mag and (updated & HIGHRES_IMU_MAG_BITS) == HIGHRES_IMU_MAG_BITS:
            mx, my, mz = m.xmag, m.ymag, m.zmag
            if isfinite(mx) and isfinite(my) and isfinite(mz):
                ev.append(_make_mag(t_us, (mx, my, mz)))
            else:
                self._invalid("HIGHRES_IMU")
        if self.baro_from == "HIGHRES_IMU" and updated & HIGHRES_IMU_PRESSURE_ALT_BIT:
            if isfinite(m.pressure_alt):
                ev.append(_make_baro(t_us, float(m.pressure_alt)))
            else:
                self._invalid("HIGHRES_IMU")

    def _ap_imu(self, mtype: str, m, ev: list) -> None:
        """RAW_IMU, SCALED_IMU, SCALED_IMU2, SCALED_IMU3 (ArduPilot): used only without HIGHRES_IMU, and
        only the lowest instance seen (RAW_IMU and SCALED_IMU carry the same IMU 0 twice)."""
        if self.stats.rx_by_type.get("HIGHRES_IMU"):
            return
        rank = ARDUPILOT_IMU_RANK[mtype]
        cur = self._ap_imu_from
        if cur is not None and mtype != cur:
            if rank >= ARDUPILOT_IMU_RANK[cur]:
                return
        self._ap_imu_from = mtype
        vals = (m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag, m.ymag, m.zmag)
        t_us = int(m.time_usec) if mtype == "RAW_IMU" else int(m.time_boot_ms) * 1000
        gyro, acc, mag = ardupilot_imu_si(*vals)
        ev.append(_make_imu(t_us, gyro, acc))
        if self.mag and (m.xmag or m.ymag or m.zmag):       # all zero: no compass (ArduPilot sends zeros)
            ev.append(_make_mag(t_us, mag))

    def _ap_pressure(self, mtype: str, m, ev: list) -> None:
        """SCALED_PRESSURE, _2, _3 (ArduPilot): a BaroSample, the height above the first sample, when the
        barometer comes from ALTITUDE and none comes; only the lowest instance seen."""
        if self.baro_from != "ALTITUDE" or self.stats.rx_by_type.get("ALTITUDE"):
            return
        cur = self._ap_baro_from
        if cur is not None and mtype != cur:
            if ARDUPILOT_PRESSURE_RANK[mtype] >= ARDUPILOT_PRESSURE_RANK[cur]:
                return
            self._ap_baro_ref = None
        p, temp_c = float(m.press_abs), m.temperature * 0.01
        if not (isfinite(p) and p > 0.0):
            self._invalid(mtype)
            return
        self._ap_baro_from = mtype
        if self._ap_baro_ref is None:
            self._ap_baro_ref = (p, temp_c)
        ev.append(_make_baro(int(m.time_boot_ms) * 1000, pressure_height_m(p, *self._ap_baro_ref)))

    def _attitude(self, m, ev: list) -> None:
        roll, pitch, yaw, p, q, r = m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed
        if not (isfinite(roll) and isfinite(pitch) and isfinite(yaw) and isfinite(p) and isfinite(q)
                and isfinite(r)):
            self._invalid("ATTITUDE")
            return
        if not (-ROLL_MAX_RAD <= roll <= ROLL_MAX_RAD and -PITCH_MAX_RAD <= pitch <= PITCH_MAX_RAD
                and -YAW_MAX_RAD <= yaw <= YAW_MAX_RAD and -BODY_RATE_MAX_RAD_S <= p <= BODY_RATE_MAX_RAD_S
                and -BODY_RATE_MAX_RAD_S <= q <= BODY_RATE_MAX_RAD_S
                and -BODY_RATE_MAX_RAD_S <= r <= BODY_RATE_MAX_RAD_S):
            self._invalid("ATTITUDE", "angle or rate out of range")     # damage, not a flip (module docstring)
            return
        t_us = int(m.time_boot_ms) * 1000
        ev.append(_make_attitude(t_us, (roll, pitch, yaw)))
        if self.body_rates:
            ev.append(BodyRates(t_us, (p, q, r)))

    def _attitude_quaternion(self, m, ev: list) -> None:
        w, x, y, z = m.q1, m.q2, m.q3, m.q4
        p, q, r = m.rollspeed, m.pitchspeed, m.yawspeed
        norm = math.sqrt(w * w + x * x + y * y + z * z) \
            if isfinite(w) and isfinite(x) and isfinite(y) and isfinite(z) else float("nan")
        if not (isfinite(p) and isfinite(q) and isfinite(r) and isfinite(norm)):
            self._invalid("ATTITUDE_QUATERNION")
            return
        if not (abs(norm - 1.0) <= QUATERNION_NORM_TOL and -BODY_RATE_MAX_RAD_S <= p <= BODY_RATE_MAX_RAD_S
                and -BODY_RATE_MAX_RAD_S <= q <= BODY_RATE_MAX_RAD_S
                and -BODY_RATE_MAX_RAD_S <= r <= BODY_RATE_MAX_RAD_S):
            self._invalid("ATTITUDE_QUATERNION", "not a unit quaternion, or rate out of range")
            return
        t_us = int(m.time_boot_ms) * 1000
        ev.append(_make_attitude(t_us, quaternion_to_euler(w / norm, x / norm, y / norm, z / norm)))
        if self.body_rates:
            ev.append(BodyRates(t_us, (p, q, r)))

    def _local_position(self, m, ev: list) -> None:
        x, y, z, vx, vy, vz = m.x, m.y, m.z, m.vx, m.vy, m.vz
        if not (isfinite(x) and isfinite(y) and isfinite(z) and isfinite(vx) and isfinite(vy) and isfinite(vz)):
            self._invalid("LOCAL_POSITION_NED")
            return
        if not (-LOCAL_POSITION_MAX_M <= x <= LOCAL_POSITION_MAX_M and -LOCAL_POSITION_MAX_M <= y <= LOCAL_POSITION_MAX_M
                and -LOCAL_POSITION_MAX_M <= z <= LOCAL_POSITION_MAX_M and -VELOCITY_MAX_M_S <= vx <= VELOCITY_MAX_M_S
                and -VELOCITY_MAX_M_S <= vy <= VELOCITY_MAX_M_S and -VELOCITY_MAX_M_S <= vz <= VELOCITY_MAX_M_S):
            self._invalid("LOCAL_POSITION_NED", "position or velocity out of range")   # damage, not an impact
            return
        t_us = int(m.time_boot_ms) * 1000
        ev.append(_make_position(t_us, x, y))
        ev.append(_make_local_position(t_us, (x, y, z), (vx, vy, vz)))
        if self.baro_from == "LOCAL_POSITION_NED":
            ev.append(_make_baro(t_us, -z))

    def _altitude(self, m, ev: list) -> None:
        if self.baro_from != "ALTITUDE":
            return
        if not isfinite(m.altitude_local):
            self._invalid("ALTITUDE")
            return
        ev.append(_make_baro(int(m.time_usec), float(m.altitude_local)))

    def _global_position_int(self, m, ev: list) -> None:
        if self.baro_from != "GLOBAL_POSITION_INT":
            return
        ev.append(_make_baro(int(m.time_boot_ms) * 1000, 1e-3 * m.relative_alt))

    def _attitude_target(self, m, ev: list) -> None:
        q = tuple(float(c) for c in m.q)
        rates = (float(m.body_roll_rate), float(m.body_pitch_rate), float(m.body_yaw_rate))
        if not (all(isfinite(c) for c in q + rates) and abs(math.sqrt(sum(c * c for c in q)) - 1.0) < 0.01):
            self._invalid("ATTITUDE_TARGET")
            return
        ev.append(AttitudeTarget(int(m.time_boot_ms) * 1000, q, rates, float(m.thrust)))

    def _distance_sensor(self, m, ev: list) -> None:
        if m.orientation != MAV_SENSOR_ROTATION_PITCH_270:
            return
        d, lo, hi = 0.01 * m.current_distance, 0.01 * m.min_distance, 0.01 * m.max_distance
        ev.append(RangeSample(int(m.time_boot_ms) * 1000, d, lo, hi, int(m.id), lo <= d <= hi))

    def _actuator_output_status(self, m, ev: list) -> None:
        n = min(int(m.active), len(m.actuator))
        ev.append(ActuatorOutputs(int(m.time_usec), "ACTUATOR_OUTPUT_STATUS", tuple(m.actuator[:n]), 0,
                                  int(m.active)))

    def _servo_output_raw(self, m, ev: list) -> None:
        vals = tuple(float(getattr(m, f"servo{i}_raw")) for i in range(1, 17))
        ev.append(ActuatorOutputs(int(m.time_usec), "SERVO_OUTPUT_RAW", vals, int(m.port), 16))

    # status messages ------------------------------------------------------------------------------
    def _heartbeat(self, m, ev: list) -> None:
        ev.append(Heartbeat(
            sysid=m.get_srcSystem(), compid=m.get_srcComponent(), autopilot=autopilot_kind(m.autopilot),
            autopilot_id=m.autopilot, mav_type=m.type, base_mode=m.base_mode, custom_mode=m.custom_mode,
            system_status=m.system_status, armed=bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
            mode=decode_mode(m.autopilot, m.type, m.base_mode, m.custom_mode)))

    def _command_ack(self, m, ev: list) -> None:
        ev.append(CommandAck(m.get_srcSystem(), m.get_srcComponent(), m.command, m.result,
                             _enum_name("MAV_RESULT", m.result, "MAV_RESULT_"), m.progress, m.result_param2,
                             m.target_system, m.target_component))

    def _statustext(self, m, ev: list) -> None:
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("ascii", errors="replace")
        ev.append(StatusText(m.get_srcSystem(), m.get_srcComponent(), m.severity,
                             _enum_name("MAV_SEVERITY", m.severity, "MAV_SEVERITY_"), text.rstrip("\x00")))

    def _autopilot_version(self, m, ev: list) -> None:
        ev.append(AutopilotVersion(m.get_srcSystem() if hasattr(m, "get_srcSystem") else 0, int(m.capabilities),
                                   int(m.flight_sw_version)))

    def _event(self, m, ev: list) -> None:
        ev.append(AutopilotEvent(int(m.id), int(m.event_time_boot_ms), int(m.sequence), int(m.log_levels) & 0x0F,
                                 bytes(m.arguments)))

    def _param_value(self, m, ev: list) -> None:
        buf = bytes(m.get_msgbuf())
        header_len = 10 if buf[0] == mavlink2.PROTOCOL_MARKER_V2 else 6
        raw = buf[header_len:header_len + min(4, buf[1])].ljust(4, b"\x00")  # param_value is the first field
        ev.append(ParamValue(m.param_id, float(m.param_value), m.param_type, m.param_count, m.param_index, raw))

    def _extended_sys_state(self, m, ev: list) -> None:
        ev.append(ExtendedSysState(m.landed_state,
                                   _enum_name("MAV_LANDED_STATE", m.landed_state, "MAV_LANDED_STATE_"),
                                   m.vtol_state))

    def _sys_status(self, m, ev: list) -> None:
        present, enabled, health = (m.onboard_control_sensors_present, m.onboard_control_sensors_enabled,
                                    m.onboard_control_sensors_health)
        unhealthy = present & enabled & ~health
        prearm = None
        if present & enabled & MAV_SYS_STATUS_PREARM_CHECK:
            prearm = bool(health & MAV_SYS_STATUS_PREARM_CHECK)
        ev.append(SysStatus(present, enabled, health, unhealthy, prearm, m.load / 10.0,
                            None if m.voltage_battery == 0xFFFF else m.voltage_battery / 1000.0,
                            m.battery_remaining, m.drop_rate_comm / 100.0))

    def _timesync(self, m, ev: list) -> None:
        ev.append(_make_timesync(int(m.tc1), int(m.ts1)))

    # --------------------------------------------------------------------------------------- send
    def _pack_fast(self, cls, values: tuple) -> bytes | None:
        """The bytes pymavlink's ``send`` would produce for message class ``cls`` with its fields in wire
        order (``values``, arrays flattened), without building a message object: the payload packed by
        the message's struct layout with the trailing zeros MAVLink 2 truncates removed, a v2 header with
        the link's next sequence number, pymavlink's X.25 CRC with the message's CRC_EXTRA; the sequence
        number and pymavlink's send counters advance as ``send`` advances them. None (nothing changed)
        when signing is on or a send callback is set: :meth:`_pack` then lets pymavlink do it."""
        m = self._mav
        if m.signing.sign_outgoing or m.send_callback is not None:
            return None
        payload = cls.unpacker.pack(*values)
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:
            n -= 1
        msgid = cls.id
        frame = bytes((MAGIC_V2, n, 0, 0, m.seq, m.srcSystem, m.srcComponent,
                       msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16)) + payload[:n]
        frame += struct.pack("<H", frame_crc(frame, cls.crc_extra))
        m.seq = (m.seq + 1) % 256
        m.total_packets_sent += 1
        m.total_bytes_sent += len(frame)
        st = self.stats
        st.tx_messages += 1
        st.tx_bytes += len(frame)
        name = cls.msgname
        st.tx_by_type[name] = st.tx_by_type.get(name, 0) + 1
        return frame

    def _pack(self, msg) -> bytes:
        self._mav.send(msg)
        st = self.stats
        st.tx_messages += 1
        st.tx_bytes += len(self._sink.last)
        name = msg.get_type()
        st.tx_by_type[name] = st.tx_by_type.get(name, 0) + 1
        return self._sink.last

    def set_attitude_target(self, time_boot_ms: int, type_mask: int, q_wxyz, body_rates_frd_rad_s,
                            thrust_norm: float) -> bytes:
        """SET_ATTITUDE_TARGET (82) to the target.

        Parameters
        ----------
        time_boot_ms : int
            Our time [ms] (wrapped to 32 bits).
        type_mask : int
            ATTITUDE_TARGET_TYPEMASK bits (128 rates, 7 attitude, 3 attitude + yaw-rate feed-forward).
        q_wxyz : tuple of 4 float
            Attitude (w, x, y, z), FRD -> NED (identity when ignored).
        body_rates_frd_rad_s : tuple of 3 float
            (p, q, r) [rad/s], FRD.
        thrust_norm : float
            Normalised thrust 0..1 (scalar; pymavlink 2.4.50 has no thrust_body argument).
        """
        t_ms = int(time_boot_ms) & 0xFFFFFFFF
        qw, qx, qy, qz = map(float, q_wxyz)
        p, qr, r = map(float, body_rates_frd_rad_s)
        fast = self._pack_fast(mavlink2.MAVLink_set_attitude_target_message,
                               (t_ms, qw, qx, qy, qz, p, qr, r, float(thrust_norm), self.target_system,
                                self.target_component, int(type_mask)))
        if fast is not None:
            return fast
        msg = self._mav.set_attitude_target_encode(t_ms, self.target_system, self.target_component,
                                                   int(type_mask), [qw, qx, qy, qz], p, qr, r, float(thrust_norm))
        return self._pack(msg)

    def set_actuator_control_target(self, time_usec: int, controls, group_mlx: int = 0) -> bytes:
        """SET_ACTUATOR_CONTROL_TARGET (139): 8 normalised controls of group ``group_mlx`` [-]."""
        if len(controls) != 8:
            raise ValueError(f"need 8 controls, got {len(controls)}")
        c = [float(v) for v in controls]
        fast = self._pack_fast(mavlink2.MAVLink_set_actuator_control_target_message,
                               (int(time_usec), *c, int(group_mlx), self.target_system, self.target_component))
        if fast is not None:
            return fast
        msg = self._mav.set_actuator_control_target_encode(int(time_usec), int(group_mlx), self.target_system,
                                                          self.target_component, c)
        return self._pack(msg)

    def encode_setpoint(self, sp: Setpoint) -> bytes:
        """Bytes of a setpoint (:mod:`flightctl.types`, one type per kind).

        RatesSetpoint -> SET_ATTITUDE_TARGET type_mask 128 (identity q); AttitudeSetpoint -> type_mask 7, or
        3 with ``yaw_rate_ff_rad_s`` in body_yaw_rate; ActuatorSetpoint -> SET_ACTUATOR_CONTROL_TARGET group 0.
        ``sp.t_us`` becomes time_boot_ms / time_usec. Raises TypeError for anything else.
        """
        kind = type(sp)
        if kind is RatesSetpoint:
            return self.set_attitude_target(sp.t_us // 1000, TYPE_MASK_RATES, (1.0, 0.0, 0.0, 0.0),
                                            sp.body_rates_frd_rad_s, sp.thrust_norm)
        if kind is AttitudeSetpoint:
            if self.rate_fields_all_or_none:
                mask, rates = attitude_type_mask(sp.yaw_rate_ff_rad_s)
                return self.set_attitude_target(sp.t_us // 1000, mask, sp.q_wxyz, rates, sp.thrust_norm)
            if sp.yaw_rate_ff_rad_s is None:
                return self.set_attitude_target(sp.t_us // 1000, TYPE_MASK_ATTITUDE, sp.q_wxyz, (0.0, 0.0, 0.0),
                                                sp.thrust_norm)
            return self.set_attitude_target(sp.t_us // 1000, TYPE_MASK_ATTITUDE_YAW_FF, sp.q_wxyz,
                                            (0.0, 0.0, sp.yaw_rate_ff_rad_s), sp.thrust_norm)
        if kind is ActuatorSetpoint:
            return self.set_actuator_control_target(sp.t_us, sp.controls)
        raise TypeError(f"not a setpoint: {sp!r}")

    def command_long(self, command: int, params=(), confirmation: int = 0) -> bytes:
        """COMMAND_LONG (76) to the target with up to 7 params (the rest 0)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
        msg = self._mav.command_long_encode(self.target_system, self.target_component, int(command),
                                            int(confirmation), *p)
        return self._pack(msg)

    def arm(self, force: bool = False) -> bytes:
        """MAV_CMD_COMPONENT_ARM_DISARM (400), param1 = 1; ``force`` sets param2 = 21196."""
        return self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, ARM_FORCE_MAGIC if force else 0.0))

    def disarm(self, force: bool = False) -> bytes:
        """MAV_CMD_COMPONENT_ARM_DISARM (400), param1 = 0; ``force`` sets param2 = 21196."""
        return self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, ARM_FORCE_MAGIC if force else 0.0))

    def set_mode_px4(self, name: str) -> bytes:
        """MAV_CMD_DO_SET_MODE (176) for PX4: param1 = 1 (custom), param2 = main, param3 = sub mode.

        ``name`` as :func:`decode_px4_mode` writes it: 'OFFBOARD', 'AUTO.LAND', 'AUTO.LOITER' (hold), ...
        """
        main, sub = px4_mode_from_name(name)
        return self.command_long(mavlink2.MAV_CMD_DO_SET_MODE,
                                 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, float(main), float(sub)))

    def set_mode_ardupilot(self, name: str) -> bytes:
        """MAV_CMD_DO_SET_MODE (176) for ArduCopter: param1 = 1, param2 = mode number ('GUIDED_NOGPS', 'LAND')."""
        return self.command_long(mavlink2.MAV_CMD_DO_SET_MODE,
                                 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, float(ardupilot_mode_number(name))))

    def set_message_interval(self, message_id: int, interval_us: int) -> bytes:
        """MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 = message id, param2 = interval [us] (0 default, -1 stop)."""
        return self.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (float(message_id), float(interval_us)))

    def request_message(self, message_id: int, param2: float = 0.0) -> bytes:
        """MAV_CMD_REQUEST_MESSAGE (512): param1 = message id (e.g. 148 AUTOPILOT_VERSION)."""
        return self.command_long(mavlink2.MAV_CMD_REQUEST_MESSAGE, (float(message_id), float(param2)))

    def param_request_read(self, name: str, index: int = -1) -> bytes:
        """PARAM_REQUEST_READ (20) by name (index -1), or by index when ``name`` is ''."""
        msg = self._mav.param_request_read_encode(self.target_system, self.target_component,
                                                  name.encode("ascii"), int(index))
        return self._pack(msg)

    def param_set(self, name: str, value, param_type: int = MAV_PARAM_TYPE_REAL32, bytewise: bool = False) -> bytes:
        """PARAM_SET (23).

        Parameters
        ----------
        name : str
            Parameter id (<= 16 characters).
        value : float or int
            New value.
        param_type : int
            MAV_PARAM_TYPE (9 REAL32, 6 INT32, ...).
        bytewise : bool
            Pack an integer's bytes into the float field (PX4). Integers whose bit pattern is a
            signalling NaN cannot survive Python's float conversion and raise ValueError.
        """
        if bytewise and param_type != MAV_PARAM_TYPE_REAL32:
            fmt = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}.get(param_type)
            if fmt is None:
                raise ValueError(f"cannot pack MAV_PARAM_TYPE {param_type} bytewise")
            try:
                raw = struct.pack(fmt, int(value)).ljust(4, b"\x00")
            except struct.error as exc:
                raise ValueError(f"{name} = {value} does not fit MAV_PARAM_TYPE {param_type}: {exc}") from None
            fvalue = struct.unpack("<f", raw)[0]
            if struct.pack("<f", fvalue) != raw:
                raise ValueError(f"integer {value} of {name} is a signalling-NaN bit pattern as a float")
        else:
            fvalue = float(value)
        msg = self._mav.param_set_encode(self.target_system, self.target_component, name.encode("ascii"),
                                         fvalue, int(param_type))
        return self._pack(msg)

    def heartbeat(self, system_status: int = mavlink2.MAV_STATE_ACTIVE) -> bytes:
        """HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER (18), MAV_AUTOPILOT_INVALID (8)."""
        msg = self._mav.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0,
                                         int(system_status))
        return self._pack(msg)

    def timeout_marker(self) -> bytes:
        """A TIMESYNC (tc1 = -2, ts1 = 0) that marks, in the companion's own .tlog, the moment a wait on
        the wall clock expired: **never transmitted** (see :meth:`tick_marker`)."""
        self._marker()
        self._marker_mav.send(self._marker_mav.timesync_encode(MARKER_TC1["timeout"], 0))
        return self._marker_sink.last

    def stop_marker(self, count: int) -> bytes:
        """A TIMESYNC (tc1 = -3, ts1 = count) that marks, in the companion's own .tlog, where it saw the
        operator's count-th stop request: **never transmitted** (see :meth:`tick_marker`)."""
        self._marker()
        self._marker_mav.send(self._marker_mav.timesync_encode(MARKER_TC1["stop"], int(count)))
        return self._marker_sink.last

    def _marker(self) -> None:
        if self._marker_mav is None:
            self._marker_sink = _Sink()
            self._marker_mav = mavlink2.MAVLink(self._marker_sink, srcSystem=self._mav.srcSystem,
                                                srcComponent=self._mav.srcComponent)

    def tick_marker(self, t_us: int) -> bytes:
        """A TIMESYNC (tc1 = -1, ts1 = t_us x 1000) that marks a control tick in the companion's own
        .tlog: **never transmitted**. It is encoded by a separate MAVLink object, so the sequence
        numbers of the packets we do send have no gaps (an autopilot counts gaps as loss), and only
        when a .tlog is being written. A negative tc1 is no TIMESYNC a vehicle or a ground station
        sends (tc1 is 0 in a request and a time in a reply), so markers cannot be mistaken for the
        TIMESYNC requests and replies the companion really sends (:data:`MARKER_TC1`).

        Parameters
        ----------
        t_us : int
            The tick's time on the autopilot's clock [us].
        """
        self._marker()
        self._marker_mav.send(self._marker_mav.timesync_encode(MARKER_TC1["tick"], int(t_us) * 1000))
        return self._marker_sink.last

    def timesync(self, tc1_ns: int, ts1_ns: int) -> bytes:
        """TIMESYNC (111): a request is (0, our time [ns]); a reply is (our time [ns], their ts1)."""
        return self._pack(self._mav.timesync_encode(int(tc1_ns), int(ts1_ns)))
