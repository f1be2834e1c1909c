"""Sans-IO MAVLink 2 vehicle side of one link: bytes in -> commands and setpoints applied to the simulated
vehicle (and events out); vehicle state -> telemetry bytes at per-message rates.

No sockets and no clock: :class:`VehicleEndpoint` takes datagrams (or stream chunks) and the simulation time
``now_us``, and queues outgoing bytes that :meth:`VehicleEndpoint.data_to_send` hands to the transport
(:mod:`sitl.server`). Encoding and decoding use pymavlink's ``MAVLink`` object (ardupilotmega dialect, which
includes common) with an in-memory file.

Input handling
--------------
* Framing: MAVLink 1 (0xFE) and 2 (0xFD) frames are located in the bytes, their CRC (with CRC_EXTRA) is
  checked, and on any failure the scan resynchronises one byte later. Garbage bytes, truncated frames,
  bad CRCs, unknown message ids, unknown incompatibility flags and undecodable payloads are dropped and
  counted (:class:`LinkCounters`); nothing raises. A datagram ends every frame in it (a frame cut by the end
  of a datagram is *truncated*); on a stream (TCP) an incomplete tail waits for the next chunk.
* Signing (MAVLink 2, pymavlink's ``setup_signing``): with a key, only signed frames are accepted, except
  RADIO_STATUS. A signature is checked *before* pymavlink sees the frame (so a forged frame cannot advance
  the replay-protection timestamps), then pymavlink checks the timestamp; failures are counted as
  ``unsigned_rejected`` or ``bad_signature``. Outgoing frames are signed.
* Dispatch: on the frame's message id, never on a payload field called ``id``; a handler that raises costs
  only its message (counted as ``handler_errors``, logged once per link).
* Addressing: messages whose ``target_system`` (``target_component``) is neither 0 nor this vehicle's id are
  ignored and counted (``other_target``).
* Every COMMAND_LONG and COMMAND_INT is answered with COMMAND_ACK; commands that are not emulated get
  MAV_RESULT_UNSUPPORTED, emulated commands with invalid parameters MAV_RESULT_DENIED.

Supported: HEARTBEAT, COMMAND_LONG / COMMAND_INT (COMPONENT_ARM_DISARM, DO_SET_MODE, NAV_TAKEOFF, NAV_LAND,
NAV_RETURN_TO_LAUNCH, SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
REQUEST_AUTOPILOT_CAPABILITIES), SET_MODE, SET_ATTITUDE_TARGET, SET_ACTUATOR_CONTROL_TARGET, PARAM_REQUEST_LIST,
PARAM_REQUEST_READ, PARAM_SET, TIMESYNC, PING, MISSION_REQUEST_LIST (answered with an empty mission, for ground
stations), REQUEST_DATA_STREAM (ArduPilot: the stream groups of GPS_RAW_INT and VFR_HUD; ignored by PX4).
RADIO_STATUS and SETUP_SIGNING (keys are provisioned on the command line, not over the network) are ignored. Anything else counts as ``unsupported_msg``.
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections import Counter
import struct
from dataclasses import dataclass, field, fields
from types import SimpleNamespace

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flightctl.mavlink.wire import BAD_FLAGS, FRAME, GARBAGE, PARTIAL, UNKNOWN, scan
from sitl import ardupilot_rules as apr
from sitl import px4_rules
from sitl.apparams import ParamError
from sitl.autopilot import MavResult, Severity, StatusText
from sitl.modes import Personality, find_mode, px4_mode_from_command
from sitl.telemetry import (ARDUPILOT_EXTRA_STREAMS, PX4_EXTRA_STREAMS, MSG_AUTOPILOT_VERSION, STREAM_IDS, STREAMS, LinkView,
                            encode_autopilot_version, encode_stream)

__all__ = ["VehicleEndpoint", "LinkCounters", "CommandEvent", "SetpointEvent", "ParamEvent", "SETPOINT_MSG_IDS",
           "UNSIGNED_ALLOWED_MSG_IDS", "MAV_CMD"]

#: Messages that carry offboard setpoints (they also drive lockstep).
SETPOINT_MSG_IDS = frozenset({82, 139})
#: Messages accepted without a signature when a signing key is set (ArduPilot's policy).
UNSIGNED_ALLOWED_MSG_IDS = frozenset({109})  # RADIO_STATUS

#: MAV_CMD numbers handled here.
MAV_CMD = {
    "NAV_RETURN_TO_LAUNCH": 20, "NAV_LAND": 21, "NAV_TAKEOFF": 22, "DO_SET_MODE": 176,
    "COMPONENT_ARM_DISARM": 400, "GET_MESSAGE_INTERVAL": 510, "SET_MESSAGE_INTERVAL": 511, "REQUEST_MESSAGE": 512,
    "REQUEST_AUTOPILOT_CAPABILITIES": 520,
}

logger = logging.getLogger("sitl")

_CRC_EXTRA = {msg_id: cls.crc_extra for msg_id, cls in mavlink.mavlink_map.items()}
_SAT_BASE_LEN = 39  # SET_ATTITUDE_TARGET payload without the thrust_body extension [bytes]
_IGNORED_MSG_IDS = frozenset({109, 256, 47, 2})  # RADIO_STATUS, SETUP_SIGNING, MISSION_ACK, SYSTEM_TIME


@dataclass
class LinkCounters:
    """Counters of one link (all monotonically increasing).

    Attributes
    ----------
    datagrams_in, bytes_in, frames_in : int
        Received datagrams (or stream chunks), bytes, and accepted frames.
    garbage_bytes : int
        Bytes outside any valid frame.
    truncated : int
        Frames cut short by the end of a datagram.
    bad_crc : int
        Frames whose checksum failed.
    unknown_msgid : int
        Frames of a message id the dialect does not know (skipped).
    bad_incompat_flags : int
        MAVLink 2 frames with unknown incompatibility flags.
    decode_errors : int
        CRC-valid frames pymavlink could not decode.
    unsigned_rejected, bad_signature : int
        Frames refused by the signing policy (unsigned; bad signature or replayed timestamp).
    other_target : int
        Messages addressed to another system or component.
    unsupported_msg : int
        Messages the vehicle does not handle.
    ignored_setpoints : int
        Setpoints decoded but not applied (wrong mode, invalid type_mask, non-unit quaternion ...).
    unknown_param, rejected_param_sets : int
        PARAM_REQUEST_READ / PARAM_SET naming no parameter; refused PARAM_SET values.
    commands : int
        COMMAND_LONG / COMMAND_INT handled (each acknowledged).
    handler_errors : int
        Messages dropped because their handler raised (a bug of the simulator, logged once per link).
    messages_out, bytes_out : int
        Sent messages and bytes.
    """

    datagrams_in: int = 0
    bytes_in: int = 0
    frames_in: int = 0
    garbage_bytes: int = 0
    truncated: int = 0
    bad_crc: int = 0
    unknown_msgid: int = 0
    bad_incompat_flags: int = 0
    decode_errors: int = 0
    unsigned_rejected: int = 0
    bad_signature: int = 0
    other_target: int = 0
    unsupported_msg: int = 0
    ignored_setpoints: int = 0
    unknown_param: int = 0
    rejected_param_sets: int = 0
    commands: int = 0
    handler_errors: int = 0
    messages_out: int = 0
    bytes_out: int = 0

    def dropped_frames(self) -> int:
        """Frames dropped on input for any reason (garbage counted once per garbage run is not included)."""
        return (self.truncated + self.bad_crc + self.unknown_msgid + self.bad_incompat_flags + self.decode_errors
                + self.unsigned_rejected + self.bad_signature + self.other_target)

    def as_dict(self) -> dict[str, int]:
        """The counters by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class CommandEvent:
    """A COMMAND_LONG / COMMAND_INT / SET_MODE was handled and acknowledged."""

    command: int
    result: int
    reason: str
    src_system: int
    src_component: int


@dataclass(frozen=True)
class SetpointEvent:
    """A SET_ATTITUDE_TARGET (82) or SET_ACTUATOR_CONTROL_TARGET (139) arrived; ``reason`` is why it was ignored."""

    msg_id: int
    applied: bool
    reason: str = ""


@dataclass(frozen=True)
class ParamEvent:
    """A PARAM_SET was handled."""

    name: str
    value: float
    accepted: bool
    reason: str = ""


class _Outbox:
    """In-memory file for pymavlink: collects packed frames."""

    __slots__ = ("frames",)

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf) -> None:
        self.frames.append(bytes(buf))


@dataclass
class _Peer:
    system: int
    component: int
    mav_type: int = field(default=-1)


class VehicleEndpoint:
    """The vehicle side of one MAVLink link (module docstring).

    Parameters
    ----------
    vehicle : SimVehicle (sitl.vehicle)
        The simulated vehicle the link talks to (several endpoints may share one vehicle).
    streams : StreamRatesConfig (flightctl.config)
        Default telemetry rates of this link [Hz].
    name : str, optional
        Link name for logs.
    signing_key : bytes, optional
        32-byte MAVLink 2 secret key; None disables signing.
    signing_timestamp : int, optional
        Initial signing timestamp, 10 us units since 2015-01-01 (the caller reads the clock). Required with a key.
    signing_link_id : int, optional
        Link id of outgoing signatures (0..255).
    max_datagram_bytes : int, optional
        :meth:`data_to_send` packs frames into datagrams of at most this size.

    Attributes
    ----------
    counters : LinkCounters
    peers : dict of (int, int) to _Peer
        Systems and components heard on this link (HEARTBEAT).
    """

    def __init__(self, vehicle, streams, *, name: str = "link", signing_key: bytes | None = None,
                 signing_timestamp: int | None = None, signing_link_id: int = 0,
                 max_datagram_bytes: int = 1400) -> None:
        self.vehicle = vehicle
        self.name = name
        self.sysid = vehicle.sitl.system_id
        self.compid = vehicle.sitl.component_id
        self.px4 = vehicle.personality is Personality.PX4
        self.counters = LinkCounters()
        #: message id -> count of received messages the vehicle does not handle
        self.unsupported_ids: Counter = Counter()
        #: message id -> count of received messages whose handler raised (dropped)
        self.handler_error_ids: Counter = Counter()
        self.peers: dict[tuple[int, int], _Peer] = {}
        self._out = _Outbox()
        self.mav = mavlink.MAVLink(self._out, self.sysid, self.compid)
        self._key = None
        if signing_key is not None:
            key = bytes(signing_key)
            if len(key) != 32:
                raise ValueError("a MAVLink 2 signing key has 32 bytes")
            if signing_timestamp is None:
                raise ValueError("signing needs an initial timestamp (10 us units since 2015-01-01)")
            self._key = key
            # pymavlink's own setup (mavutil.mavfile.setup_signing works on any object with a .mav)
            mavutil.mavfile.setup_signing(SimpleNamespace(mav=self.mav), key, sign_outgoing=True,
                                          allow_unsigned_callback=_allow_unsigned,
                                          initial_timestamp=int(signing_timestamp), link_id=int(signing_link_id))
        self._max_dgram = int(max_datagram_bytes)
        self._rx = b""
        self._link = LinkView()
        self._default_iv = {msg_id: _interval_us(getattr(streams, key)) for key, msg_id, _ in STREAMS}
        self._stream_ids = STREAM_IDS
        if self.px4:
            # PX4's extra streams (its onboard mode's ODOMETRY, ATTITUDE_TARGET, ...), at the profile's rates
            self._stream_ids = STREAM_IDS + tuple(m for _, m, _ in PX4_EXTRA_STREAMS)
            self._default_iv.update({m: _interval_us(getattr(streams, key)) for key, m, _ in PX4_EXTRA_STREAMS})
        else:
            # ArduPilot sends only HEARTBEAT until asked; ALTITUDE is left out when it is in MISSING_MSG_IDS, and it has
            # ATTITUDE_TARGET and GPS_GLOBAL_ORIGIN (sitl.ardupilot_rules)
            ids = [m for m in STREAM_IDS if m not in apr.MISSING_MSG_IDS] + [m for m, _ in ARDUPILOT_EXTRA_STREAMS]
            self._stream_ids = tuple(ids)
            self._default_iv = {m: _interval_us(apr.DEFAULT_RATES_HZ.get(m, 0.0)) for m in ids}
        self._iv = dict(self._default_iv)
        self._due = {msg_id: 0 for msg_id in self._stream_ids}
        #: hold each COMMAND_ACK (and what follows it) until :meth:`release_held` (set by a paced PX4 server:
        #: real PX4 acknowledges after about 4 ms, sitl.px4_rules.COMMAND_ACK_DELAY_S)
        self.hold_acks = False
        self._held: list[bytes] = []
        self._home_seq = vehicle.autopilot.home_seq
        self._text_id = 0
        self._handlers = {
            0: self._on_heartbeat, 76: self._on_command_long, 75: self._on_command_int, 11: self._on_set_mode,
            82: self._on_set_attitude_target, 139: self._on_set_actuator_control_target,
            21: self._on_param_request_list, 20: self._on_param_request_read, 23: self._on_param_set,
            111: self._on_timesync, 43: self._on_mission_request_list, 4: self._on_ping,
            66: self._on_request_data_stream,
        }

    # ------------------------------------------------------------------------------------------ input
    def receive(self, data: bytes, now_us: int, *, stream: bool = False) -> list:
        """Parse and handle one datagram (or stream chunk).

        Parameters
        ----------
        data : bytes
            Received bytes.
        now_us : int
            Simulation time [us].
        stream : bool, optional
            True for a byte stream (TCP): an incomplete frame at the end waits for more bytes.

        Returns
        -------
        list
            Events (:class:`CommandEvent`, :class:`SetpointEvent`, :class:`ParamEvent`) in order.
        """
        events: list = []
        for msg in self.parse(data, stream=stream):
            events.extend(self.handle(msg, now_us))
        return events

    def parse(self, data: bytes, *, stream: bool = False) -> list:
        """Validated, decoded messages of one datagram or stream chunk, addressed to this vehicle (in order).

        Invalid input is dropped and counted, never raised.
        """
        c = self.counters
        c.datagrams_in += 1
        c.bytes_in += len(data)
        buf = self._rx + bytes(data) if stream else bytes(data)
        frames, used = self._split(buf, final=not stream)
        self._rx = buf[used:] if stream else b""
        out = []
        key = self._key
        sysid, compid = self.sysid, self.compid
        for frame, msg_id, signed in frames:
            if key is not None:
                if not signed:
                    if msg_id not in UNSIGNED_ALLOWED_MSG_IDS:
                        c.unsigned_rejected += 1
                        continue
                elif hashlib.sha256(key + frame[:-6]).digest()[:6] != frame[-6:]:
                    c.bad_signature += 1
                    continue
            try:
                msg = self.mav.decode(bytearray(frame))
            except Exception:  # noqa: BLE001 - pymavlink raises MAVError, and struct/Unicode errors on odd payloads
                if key is not None and signed:
                    c.bad_signature += 1  # replayed or stale timestamp (pymavlink's check)
                else:
                    c.decode_errors += 1
                continue
            ts = getattr(msg, "target_system", 0)
            tc = getattr(msg, "target_component", 0)
            if (ts and ts != sysid) or (tc and tc != compid):
                c.other_target += 1
                continue
            c.frames_in += 1
            out.append(msg)
        return out

    def _split(self, buf: bytes, final: bool) -> tuple[list, int]:
        """Locate CRC-valid frames in ``buf`` with flightctl's one framer (:func:`flightctl.mavlink.wire.scan`);
        returns ([(frame, msg_id, signed)], bytes consumed). What is dropped is counted here, the vehicle's way:
        an unknown id skips its whole frame, a bad CRC or bad flags move on by one byte."""
        c = self.counters
        n = len(buf)
        i = 0
        frames = []
        while i < n:
            what, size, msg_id, _, hdr = scan(buf, i, n, _CRC_EXTRA)
            if what == FRAME:
                frames.append((buf[i:i + size], msg_id, hdr == 10 and bool(buf[i + 2] & 1)))
                i += size
            elif what == GARBAGE:
                c.garbage_bytes += size
                i += size
            elif what == BAD_FLAGS:
                c.bad_incompat_flags += 1
                i += 1
            elif what == PARTIAL:
                if not final:
                    break
                c.truncated += 1
                if hdr < 0:                       # cut inside its header: the rest is garbage
                    c.garbage_bytes += n - i
                    i = n
                else:
                    c.garbage_bytes += 1
                    i += 1
            elif what == UNKNOWN:
                c.unknown_msgid += 1
                i += size
            else:
                c.bad_crc += 1
                c.garbage_bytes += 1
                i += 1
        return frames, i

    def handle(self, msg, now_us: int) -> list:
        """Handle one decoded message at simulation time ``now_us``; returns the events it caused.

        Dispatch is on the frame's message id (``get_msgId``): ``msg.id`` is a payload field in 17 messages of
        ``common`` (DISTANCE_SENSOR, BATTERY_STATUS ...). A handler that raises drops that one message: the
        error is counted (``handler_errors``, by message id in ``handler_error_ids``) and logged once per link,
        so one frame can never stop the simulator.
        """
        msg_id = msg.get_msgId()
        h = self._handlers.get(msg_id)
        if h is None:
            if msg_id not in _IGNORED_MSG_IDS:
                self.counters.unsupported_msg += 1
                self.unsupported_ids[msg_id] += 1
            return []
        try:
            return h(msg, now_us)
        except Exception:  # noqa: BLE001 - a simulator must outlive any single frame (docstring)
            self.counters.handler_errors += 1
            self.handler_error_ids[msg_id] += 1
            if self.counters.handler_errors == 1:
                logger.exception("link %s: handling %s failed; dropped (further failures are only counted)",
                                 self.name, msg.get_type())
            return []

    # ------------------------------------------------------------------------------------------ handlers
    def _on_heartbeat(self, msg, now_us: int) -> list:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        peer = self.peers.get(key)
        if peer is None:
            self.peers[key] = _Peer(key[0], key[1], msg.type)
        return []

    def _on_command_long(self, msg, now_us: int) -> list:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        return self._command(msg.command, p, msg, now_us)

    def _on_command_int(self, msg, now_us: int) -> list:
        if self.px4 and not px4_rules.command_int_frame_ok(msg.frame):
            # PX4 executes COMMAND_INT in the GLOBAL_INT frame only; any other frame is refused, not executed
            self.counters.commands += 1
            src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
            res = px4_rules.MAV_RESULT_UNSUPPORTED_MAV_FRAME
            self.mav.send(self.mav.command_ack_encode(msg.command, res, 0, 0, src_sys, src_comp))
            return [CommandEvent(msg.command, res, f"frame {msg.frame} unsupported (PX4: GLOBAL_INT only)",
                                 src_sys, src_comp)]
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        return self._command(msg.command, p, msg, now_us)

    def _command(self, command: int, p: tuple, msg, now_us: int) -> list:
        self.counters.commands += 1
        result, reason, follow = self._execute(command, p, now_us)
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        frames = self._out.frames
        n0 = len(frames)
        self.mav.send(self.mav.command_ack_encode(command, int(result), 0, 0, src_sys, src_comp))
        for msg_id in follow:
            self._send_message(msg_id, now_us)
        if self.hold_acks:
            self._held += frames[n0:]
            del frames[n0:]
        return [CommandEvent(command, int(result), reason, src_sys, src_comp)]

    @property
    def holds(self) -> bool:
        """A COMMAND_ACK is held (:attr:`hold_acks`)."""
        return bool(self._held)

    def release_held(self) -> None:
        """Queue the held COMMAND_ACKs (and their follow-ups) for sending, in order."""
        if self._held:
            self._out.frames += self._held
            self._held = []

    def _execute(self, command: int, p: tuple, now_us: int) -> tuple:
        """(MAV_RESULT, reason, message ids to send after the ACK) of one command."""
        ap = self.vehicle.autopilot
        if not self.px4 and command in (510, 511, 512) and _as_msg_id(p[0]) in apr.MISSING_MSG_IDS:
            self.statustext(StatusText(int(Severity.INFO), apr.missing_message_text(_as_msg_id(p[0])), now_us))
            return (MavResult.FAILED if command == 512 else MavResult.DENIED), f"ArduPilot has no message {int(p[0])}", ()
        if command == 400:
            force_arm = (21196, 2989) if not self.px4 else (21196,)
            if p[0] == 1.0:
                r = ap.arm(now_us, force=int(p[1]) in force_arm if math.isfinite(p[1]) else False)
            elif p[0] == 0.0:
                r = ap.disarm(now_us, force=math.isfinite(p[1]) and int(p[1]) == 21196)
            else:
                return MavResult.DENIED, f"param1 must be 0 or 1, got {p[0]}", ()
            return r.result, r.reason, ()
        if command == 176:
            return self._set_mode(p[0], p[1], p[2], now_us)
        if command == 22:
            if self.px4:
                home_amsl = self.vehicle.sitl.home.alt_amsl_m - ap.home_ned_m[2]
                alt = p[6] - home_amsl if math.isfinite(p[6]) else None
            else:
                alt = p[6] if math.isfinite(p[6]) and p[6] > 0.0 else None
            r = ap.takeoff(now_us, alt)
            return r.result, r.reason, ()
        if command == 21:
            r = ap.land(now_us)
            return r.result, r.reason, ()
        if command == 20:
            r = ap.return_to_launch(now_us)
            return r.result, r.reason, ()
        if command == 511:
            return self._set_interval(p[0], p[1], now_us)
        if command == 510:
            msg_id = _as_msg_id(p[0])
            if msg_id not in self._iv:
                return MavResult.DENIED, f"message {p[0]} is not streamed", ()
            iv = self._iv[msg_id]
            self.mav.send(self.mav.message_interval_encode(msg_id, iv if iv > 0 else -1))
            return MavResult.ACCEPTED, "", ()
        if command == 512:
            msg_id = _as_msg_id(p[0])
            if msg_id == MSG_AUTOPILOT_VERSION or msg_id in self._iv:
                return MavResult.ACCEPTED, "", (msg_id,)
            # (ArduPilot answers a message it cannot send FAILED)
            refusal = MavResult.DENIED if self.px4 or msg_id < 0 else MavResult.FAILED
            return refusal, f"message {p[0]} cannot be requested", ()
        if command == 520:
            if p[0] == 1.0:
                return MavResult.ACCEPTED, "", (MSG_AUTOPILOT_VERSION,)
            return MavResult.DENIED, "param1 must be 1", ()
        return MavResult.UNSUPPORTED, f"command {command} not supported", ()

    def _set_mode(self, base_mode: float, custom_main: float, custom_sub: float, now_us: int) -> tuple:
        if not math.isfinite(base_mode) or not int(base_mode) & 1:
            return MavResult.DENIED, "only custom modes (base_mode bit 0) are supported", ()
        if self.px4:
            spec = px4_mode_from_command(custom_main, custom_sub)
        else:
            spec = find_mode(self.vehicle.personality, custom_mode=int(custom_main)) if math.isfinite(custom_main) \
                else None
        if spec is None:
            return MavResult.DENIED, f"mode {custom_main}/{custom_sub} not emulated", ()
        r = self.vehicle.autopilot.set_mode(spec, now_us)
        return r.result, r.reason, ()

    def _set_interval(self, msg_id_f: float, interval_f: float, now_us: int) -> tuple:
        msg_id = _as_msg_id(msg_id_f)
        if msg_id not in self._iv:
            return MavResult.DENIED, f"message {msg_id_f} is not streamed", ()
        if not math.isfinite(interval_f):
            return MavResult.DENIED, "interval must be finite", ()
        iv = int(interval_f)
        if iv > 2 ** 31 - 1:
            return MavResult.DENIED, "interval too long (int32 microseconds)", ()
        if self.px4:
            if msg_id == 0 and not px4_rules.heartbeat_interval_settable():
                return MavResult.FAILED, "HEARTBEAT is a constant-rate stream", ()
            iv = px4_rules.stream_interval_us(iv, self.vehicle.sitl.px4.stream_min_interval_us)
        if iv == 0:
            self._iv[msg_id] = self._default_iv[msg_id]
        elif iv < 0:
            self._iv[msg_id] = 0
        else:
            self._iv[msg_id] = iv
        self._due[msg_id] = now_us
        return MavResult.ACCEPTED, "", ()

    def _on_request_data_stream(self, msg, now_us: int) -> list:
        """ArduPilot: a stream group at ``req_message_rate`` [Hz] (start_stop 0 or rate 0 stops it), the groups
        of :data:`sitl.ardupilot_rules.STREAM_GROUPS`; PX4 ignores the request."""
        if self.px4:
            return []
        rate_hz = msg.req_message_rate if msg.start_stop else 0
        for msg_id in apr.STREAM_GROUPS.get(msg.req_stream_id, ()):
            self._iv[msg_id] = _interval_us(float(rate_hz))
            self._due[msg_id] = now_us
        return []

    def _on_set_mode(self, msg, now_us: int) -> list:
        cm = msg.custom_mode
        if self.px4:
            result, reason, _ = self._set_mode(msg.base_mode, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF, now_us)
            command = 176
        else:
            result, reason, _ = self._set_mode(msg.base_mode, cm, 0, now_us)
            command = 11
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if self.px4:  # ArduPilot discards the result of SET_MODE: no COMMAND_ACK (GCS_Common.cpp)
            self.mav.send(self.mav.command_ack_encode(command, int(result), 0, 0, src_sys, src_comp))
        return [CommandEvent(command, int(result), reason, src_sys, src_comp)]

    def _on_set_attitude_target(self, msg, now_us: int) -> list:
        thrust_body_z = None
        if msg.type_mask & 32:
            raw = bytes(msg._msgbuf)
            hdr = 10 if raw[0] == 0xFD else 6
            payload = raw[hdr:hdr + raw[1]].ljust(_SAT_BASE_LEN + 12, b"\0")
            thrust_body_z = struct.unpack_from("<f", payload, _SAT_BASE_LEN + 8)[0]
        why = self.vehicle.autopilot.attitude_target(now_us, msg.type_mask, msg.q, (
            msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate), msg.thrust, thrust_body_z)
        if why:
            self.counters.ignored_setpoints += 1
        return [SetpointEvent(82, not why, why)]

    def _on_set_actuator_control_target(self, msg, now_us: int) -> list:
        why = self.vehicle.autopilot.actuator_controls(now_us, msg.group_mlx, msg.controls)
        if why:
            self.counters.ignored_setpoints += 1
        return [SetpointEvent(139, not why, why)]

    def _on_param_request_list(self, msg, now_us: int) -> list:
        store = self.vehicle.params
        for i, spec in enumerate(store.specs):
            self._param_value(i, spec)
        return []

    def _on_param_request_read(self, msg, now_us: int) -> list:
        store = self.vehicle.params
        if msg.param_index >= 0:
            if msg.param_index >= len(store):
                self.counters.unknown_param += 1
                return []
            self._param_value(msg.param_index, store.specs[msg.param_index])
            return []
        hit = store.lookup(msg.param_id)
        if hit is None:
            self.counters.unknown_param += 1
            return []
        self._param_value(*hit)
        return []

    def _on_param_set(self, msg, now_us: int) -> list:
        store = self.vehicle.params
        name = msg.param_id
        hit = store.lookup(name)
        if hit is None:
            self.counters.unknown_param += 1
            return [ParamEvent(name, msg.param_value, False, "unknown parameter")]
        try:
            store.set_from_wire(name, msg.param_value, msg.param_type)
        except ParamError as exc:
            self.counters.rejected_param_sets += 1
            if self.px4 and hit[1].param_type != msg.param_type:
                # PX4: "param types mismatch" is only logged on the vehicle; no PARAM_VALUE, no text
                return [ParamEvent(name, msg.param_value, False, str(exc))]
            self._param_value(*hit)  # the unchanged value tells the sender the write failed
            self.statustext(StatusText(int(Severity.WARNING), f"Param {name} rejected", now_us))
            return [ParamEvent(name, msg.param_value, False, str(exc))]
        self._param_value(*hit)
        return [ParamEvent(name, store[hit[1].key] * hit[1].scale, True)]

    def _param_value(self, index: int, spec) -> None:
        store = self.vehicle.params
        self.mav.send(self.mav.param_value_encode(spec.name.encode("ascii"), store.wire_value(spec), spec.param_type,
                                                  len(store), index))

    def _on_timesync(self, msg, now_us: int) -> list:
        if msg.tc1 == 0:
            # PX4 answers with its clock in whole milliseconds (sitl.px4_rules.TIMESYNC_QUANTUM_US)
            q = px4_rules.TIMESYNC_QUANTUM_US if self.px4 else 1
            self.mav.send(self.mav.timesync_encode((now_us // q) * q * 1000, msg.ts1))
        return []

    def _on_ping(self, msg, now_us: int) -> list:
        if msg.target_system == 0 and msg.target_component == 0:  # a request (a reply names its target)
            self.mav.send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))
        return []

    def _on_mission_request_list(self, msg, now_us: int) -> list:
        self.mav.send(self.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                    msg.mission_type))
        return []

    # ------------------------------------------------------------------------------------------ output
    def poll(self, now_us: int) -> None:
        """Queue the telemetry due at ``now_us`` (and HOME_POSITION when home changed)."""
        c = self.counters
        link = self._link
        dropped = c.dropped_frames()
        total = dropped + c.frames_in
        link.errors_comm = dropped
        link.drop_rate_cpct = int(10000 * dropped / total) if total else 0
        iv, due = self._iv, self._due
        veh = self.vehicle
        mav = self.mav
        for msg_id in self._stream_ids:
            period = iv[msg_id]
            if period <= 0 or now_us < due[msg_id]:
                continue
            mav.send(encode_stream(msg_id, veh, now_us, mav, link))
            nxt = due[msg_id] + period
            due[msg_id] = nxt if nxt > now_us else now_us + period
        seq = veh.autopilot.home_seq
        if seq != self._home_seq:
            self._home_seq = seq
            self._send_message(242, now_us)

    def _send_message(self, msg_id: int, now_us: int) -> None:
        if msg_id == MSG_AUTOPILOT_VERSION:
            self.mav.send(encode_autopilot_version(self.vehicle, self.mav))
        else:
            self.mav.send(encode_stream(msg_id, self.vehicle, now_us, self.mav, self._link))

    def lockstep_marker(self, now_us: int) -> None:
        """Queue the end-of-period marker of lockstep mode: TIMESYNC(tc1 = 0, ts1 = simulation time [ns])."""
        self.mav.send(self.mav.timesync_encode(0, now_us * 1000))

    def statustext(self, ev: StatusText) -> None:
        """Queue a STATUSTEXT (split into 50-character chunks with an id when longer). PX4 sends it only on a link
        where a ground station's heartbeat was heard (:func:`sitl.px4_rules.statustext_allowed`)."""
        if self.px4 and not px4_rules.statustext_allowed(p.mav_type for p in self.peers.values()):
            return
        text = (px4_rules.statustext_text(ev.text) if self.px4 else ev.text).encode("ascii", errors="replace")
        if len(text) <= 50:
            self.mav.send(self.mav.statustext_encode(ev.severity, text, 0, 0))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [text[i:i + 50] for i in range(0, len(text), 50)]
        for k, chunk in enumerate(chunks):
            self.mav.send(self.mav.statustext_encode(ev.severity, chunk, self._text_id, k))

    def interval_us(self, msg_id: int) -> int:
        """Current interval of a streamed message [us] (0 = not streamed)."""
        return self._iv[msg_id]

    def data_to_send(self) -> list[bytes]:
        """Queued frames, packed into datagrams of at most ``max_datagram_bytes``, oldest first; clears the queue."""
        frames = self._out.frames
        if not frames:
            return []
        self._out.frames = []
        c = self.counters
        c.messages_out += len(frames)
        out: list[bytes] = []
        cur: list[bytes] = []
        size = 0
        limit = self._max_dgram
        for f in frames:
            if size + len(f) > limit and cur:
                out.append(b"".join(cur))
                cur, size = [], 0
            cur.append(f)
            size += len(f)
        if cur:
            out.append(b"".join(cur))
        c.bytes_out += sum(len(d) for d in out)
        return out


def _interval_us(rate_hz: float) -> int:
    return int(round(1e6 / rate_hz)) if rate_hz > 0.0 else 0


def _as_msg_id(value: float) -> int:
    """A message id from a command's float parameter, or -1 when it is not a whole number in 0 .. 2**24 - 1.

    Stricter than both firmwares on purpose: PX4 rounds the parameter (0.5 names SYS_STATUS, 1e-45 HEARTBEAT)
    and ArduPilot truncates it (both name HEARTBEAT); here a fractional id is refused (MAV_RESULT_DENIED), so a
    sender that encodes the id wrongly finds out.
    """
    return int(value) if math.isfinite(value) and 0 <= value < 2 ** 24 and value == int(value) else -1


def _allow_unsigned(mav, msg_id: int) -> bool:
    return msg_id in UNSIGNED_ALLOWED_MSG_IDS
