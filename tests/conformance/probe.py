"""The conformance probe: one scripted session against an autopilot, returned as normalised facts.

The same script runs, unchanged, against the bundled imitation (``python -m sitl``) and against real
firmware (PX4 SIH, ArduCopter SITL, or a user's own build). It only observes: every fact is what the
autopilot did with a message, written as a short string, a number or a bool, under a dotted key such as
``stream.ATTITUDE.at_200hz.rate`` or ``mode.GUIDED.disarmed``. Numbers that depend on timing (rates,
delays) are reported as *bands* (``"110-160Hz"``, ``"1.5-4s"``), so that two runs on a loaded machine give
the same fact, while a factor of two still shows. :mod:`tests.conformance.diff` compares two fact sets.

The session (about 50-75 s of wall time):

1. heartbeat: type, autopilot, MAVLink version, rate, base_mode / system_status / mode at boot;
2. the streams that come before any request, and their rates;
3. AUTOPILOT_VERSION (via REQUEST_MESSAGE): version, capability bits;
4. REQUEST_MESSAGE for a few ids, other commands (GET_MESSAGE_INTERVAL, an unknown command,
   COMMAND_INT in two frames, RTL on the ground), the SET_MODE message: each one's ACK;
5. stream requests (SET_MESSAGE_INTERVAL) at high and at moderate rates: ACK and rate achieved,
   and a few sensor facts (magnetometer units, EXTENDED_SYS_STATE fields);
6. parameters: count, and each listed parameter's type and value; a PARAM_SET of a parameter's own value
   with the wrong type (answered or not); a TIMESYNC request (answered, clock units);
7. every mode while disarmed: ACK, and what the heartbeat then shows (after every mode change, the first
   heartbeat that shows the autopilot's state after it: :meth:`Probe.heartbeat_after_switch`);
8. arming, take-off: ACK, time to lift-off, landed states, altitude reached;
9. in the air: the external-control mode, body-rate and attitude setpoints by type_mask (accepted or
   ignored, from the vehicle's response; the rate step's rise time), then the setpoint stream stops (the
   mode 1.6 s later: the autopilot's loss action), and a change to the autopilot's own hold mode. The
   setpoint stream (50 Hz) is sent between any two messages received, so a backlog on the link does not
   hold it up; whether it kept up (no gap of :data:`STARVED_S`) is itself a fact, ``probe.setpoint_stream``,
   so that a probe starved of CPU shows as that, not as the autopilot leaving its external-control mode;
10. landing: ACK, landed states, time from 1 m above the pad to ON_GROUND, time to disarm, the disarm's
    text, the mode afterwards;
11. status texts: whether the onboard-controller link got any, then, once a ground station's heartbeat
    (system 255) also comes on the link, whether the link gets them, around a refused (or accepted) arming.

Run it against your own build::

    python -m tests.conformance.probe --connect udpin:127.0.0.1:14540 --autopilot px4 --json px4.json
    python -m tests.conformance.probe --connect tcp:127.0.0.1:5760 --autopilot ardupilot --json apm.json

Exit codes: 0 probe completed, 1 no heartbeat / link failure, 2 usage or output-path error,
130 interrupted. The vehicle takes off to about 2.5 m and lands: only point it at a simulator.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import struct
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import all as mavlink  # noqa: E402

#: the dialect the probe decodes with, whatever dialect another user of pymavlink in the same process chose
#: (mavutil's dialect is process-wide: a connection opened with dialect="common" switches it, and "common"
#: does not know AVAILABLE_MODES, so the probe then missed ArduCopter's answer)
DIALECT = "all"

#: the probe's own identity: an onboard controller, as a companion computer is
SOURCE_SYSTEM, SOURCE_COMPONENT = 245, 191
#: the ground station announced in step 11 (status texts), as QGroundControl identifies itself
GCS_SYSTEM, GCS_COMPONENT = 255, 190

RATE_EDGES_HZ = (0.7, 1.5, 3.0, 7.0, 15.0, 25.0, 40.0, 70.0, 110.0, 160.0, 260.0)

#: PX4 modes: name -> (main, sub); custom_mode = main << 16 | sub << 24
PX4_MODES = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.TAKEOFF": (4, 2), "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5), "AUTO.LAND": (4, 6), "ACRO": (5, 0), "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}
#: ArduCopter modes: name -> number
ARDU_MODES = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "CIRCLE": 7,
    "LAND": 9, "POSHOLD": 16, "BRAKE": 17, "GUIDED_NOGPS": 20, "SMART_RTL": 21,
}

PX4_PARAMS = (
    "COM_ARM_WO_GPS", "COM_DISARM_LAND", "COM_DISARM_PRFLT", "COM_FAIL_ACT_T", "COM_OBL_RC_ACT",
    "COM_OF_LOSS_T", "COM_RC_IN_MODE", "MAV_SYS_ID", "MC_PITCHRATE_MAX", "MC_PITCH_P", "MC_ROLLRATE_MAX",
    "MC_ROLL_P", "MC_YAWRATE_MAX", "MC_YAW_P", "MIS_TAKEOFF_ALT", "MPC_LAND_SPEED", "MPC_THR_HOVER",
    "MPC_THR_MIN", "MPC_TILTMAX_AIR", "MPC_TKO_SPEED", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_DN",
    "MPC_Z_VEL_MAX_UP", "NAV_DLL_ACT", "RTL_RETURN_ALT", "SIM_RATE_TAU", "SYS_AUTOSTART",
)
ARDU_PARAMS = (
    "ANGLE_MAX", "ATC_ANGLE_BOOST", "ATC_RATE_P_MAX", "ATC_RATE_R_MAX", "ATC_RATE_Y_MAX", "DISARM_DELAY",
    "GUID_OPTIONS", "GUID_TIMEOUT", "LAND_SPEED", "MAV_SYSID", "MOT_HOVER_LEARN", "MOT_SPIN_ARM",
    "MOT_SPOOL_TIME", "MOT_THST_EXPO", "MOT_THST_HOVER", "PILOT_TKOFF_ALT", "RTL_ALT", "SIM_RATE_TAU",
    "SYSID_THISMAV", "WPNAV_SPEED_DN", "WPNAV_SPEED_UP",
)

#: after a mode change's ACK, a heartbeat still showing the old mode this soon on the vehicle's clock [s] may
#: predate the change (see :meth:`Probe.heartbeat_after_switch`)
SWITCH_SETTLE_S = 0.5
#: how often a REQUEST_MESSAGE answered DENIED is sent (see :meth:`Probe.request_message`)
REQUEST_DENIED_TRIES = 5
#: a gap in the probe's own setpoint stream this long [s] is starvation (PX4 leaves OFFBOARD after COM_OF_LOSS_T 1 s)
STARVED_S = 0.5

#: messages an autopilot sends on events, not as a stream (left out of the default_stream facts)
EVENT_MESSAGES = frozenset({"PARAM_VALUE", "STATUSTEXT", "COMMAND_ACK", "COMMAND_LONG", "MESSAGE_INTERVAL",
                            "AUTOPILOT_VERSION", "MISSION_ACK", "MISSION_COUNT", "MISSION_REQUEST_INT"})
SYSID_PARAMS = ("MAV_SYS_ID", "MAV_SYSID", "SYSID_THISMAV")

#: stream requests of step 5: (message name, id, rate asked [Hz])
STREAMS_HIGH = (
    ("ATTITUDE", 30, 200.0), ("HIGHRES_IMU", 105, 200.0), ("ATTITUDE_QUATERNION", 31, 50.0),
    ("LOCAL_POSITION_NED", 32, 50.0), ("GLOBAL_POSITION_INT", 33, 50.0), ("ALTITUDE", 141, 50.0),
    ("SCALED_PRESSURE", 29, 10.0), ("EXTENDED_SYS_STATE", 245, 10.0), ("SYS_STATUS", 1, 5.0),
    ("VFR_HUD", 74, 10.0), ("GPS_RAW_INT", 24, 5.0), ("HEARTBEAT", 0, 2.0),
)
STREAMS_MID = (("ATTITUDE", 30, 50.0), ("HIGHRES_IMU", 105, 50.0))
#: the rates kept for the rest of the session (enough for the flight steps, light on the link)
STREAMS_WORK = (
    ("ATTITUDE", 30, 50.0), ("HIGHRES_IMU", 105, 5.0), ("ATTITUDE_QUATERNION", 31, 5.0),
    ("LOCAL_POSITION_NED", 32, 20.0), ("GLOBAL_POSITION_INT", 33, 5.0), ("ALTITUDE", 141, 2.0),
    ("SCALED_PRESSURE", 29, 2.0), ("EXTENDED_SYS_STATE", 245, 10.0), ("SYS_STATUS", 1, 2.0),
    ("VFR_HUD", 74, 2.0), ("GPS_RAW_INT", 24, 2.0),
)
#: REQUEST_MESSAGE targets of step 4
REQUESTS = (("AUTOPILOT_VERSION", 148), ("HOME_POSITION", 242), ("PROTOCOL_VERSION", 300),
            ("EXTENDED_SYS_STATE", 245), ("SYS_STATUS", 1), ("GPS_GLOBAL_ORIGIN", 49), ("ALTITUDE", 141))
#: asked for last: ArduCopter answers with one message per mode and sends no stream for about 3.5 s meanwhile
LAST_REQUESTS = (("AVAILABLE_MODES", 435),)


def rate_band(n: int, span_s: float) -> str:
    """A message rate as a band: ``absent`` (none), ``slow`` (at most 3 in the window), else the band of
    ``(n − 1) / span`` between :data:`RATE_EDGES_HZ`, e.g. ``"40-70Hz"``.

    Parameters
    ----------
    n : int
        Messages received in the window.
    span_s : float
        Time from the first to the last of them [s].
    """
    if n == 0:
        return "absent"
    if n <= 3 or span_s <= 0:
        return "slow"
    return band((n - 1) / span_s, RATE_EDGES_HZ, "Hz")


def band(x: float | None, edges, unit: str) -> str:
    """``x`` as the band between consecutive ``edges`` it falls in: ``"<a"``, ``"a-b"``, ``">z"`` plus unit;
    ``"none"`` for ``None``."""
    if x is None:
        return "none"
    if x < edges[0]:
        return f"<{_g(edges[0])}{unit}"
    for lo, hi in zip(edges, edges[1:]):
        if x < hi:
            return f"{_g(lo)}-{_g(hi)}{unit}"
    return f">{_g(edges[-1])}{unit}"


def _g(x: float) -> str:
    return f"{x:g}"


def norm_value(v: float) -> float | int:
    """A parameter value as a fact: integers as int, others to 4 significant digits."""
    if math.isfinite(v) and v == int(v) and abs(v) < 2**31:
        return int(v)
    return float(f"{v:.4g}")


def enum_name(enum: str, value: int, prefix: str = "") -> str:
    entry = mavlink.enums.get(enum, {}).get(value)
    if entry is None:
        return str(value)
    return entry.name[len(prefix):] if prefix and entry.name.startswith(prefix) else entry.name


#: MAV_RESULT values newer than pymavlink 2.4.50's dialect
_LATE_RESULTS = {9: "COMMAND_UNSUPPORTED_MAV_FRAME", 10: "COMMAND_INT_ONLY", 11: "COMMAND_LONG_ONLY"}


def result_name(result: int | None) -> str:
    """A COMMAND_ACK result as its MAV_RESULT name without the prefix; ``none`` for no ACK."""
    if result is None:
        return "none"
    if result in _LATE_RESULTS:
        return _LATE_RESULTS[result]
    return enum_name("MAV_RESULT", result, "MAV_RESULT_")


def landed_name(v: int) -> str:
    return enum_name("MAV_LANDED_STATE", v, "MAV_LANDED_STATE_")


def quat_from_euler(roll: float, pitch: float, yaw: float) -> list:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def dedupe(seq) -> list:
    out = []
    for x in seq:
        if not out or out[-1] != x:
            out.append(x)
    return out


class ProbeError(RuntimeError):
    """The probe could not run (no heartbeat, link gone)."""


class Probe:
    """One probe session over a pymavlink connection. :meth:`run` returns the facts."""

    def __init__(self, url: str, autopilot: str, verbose: bool = False, heartbeat_timeout_s: float = 30.0) -> None:
        if autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"autopilot must be px4 or ardupilot, not {autopilot!r}")
        self.url, self.ap, self.verbose = url, autopilot, verbose
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.facts: dict = {}
        self.m = None
        self.ts = self.tc = 1
        self.gcs = False                      # announce as a ground station (step 11)
        self.hb_next = 0.0
        self.arrivals: dict = {}              # type -> [monotonic times], while recording
        self.recording = False
        self.hb = None                        # newest autopilot HEARTBEAT
        self.hb_t = 0.0
        self.hb_vt = None                     # the vehicle's clock when the newest HEARTBEAT came [s]
        self.hb_count = 0
        self.landed = None                    # newest EXTENDED_SYS_STATE.landed_state
        self.landed_log: list = []            # (t, landed_state)
        self.ess = None
        self.pos = None                       # newest LOCAL_POSITION_NED
        self.att_log: list = []               # (t, roll, pitch, yaw, rollspeed)
        self.acks: list = []                  # (t, command, result)
        self.texts: list = []                 # (t, gcs_phase, severity, text)
        self.params: dict = {}                # name -> (type, raw float, count, index)
        self.mag: list = []
        self.other: dict = {}                 # last message per type for one-off answers
        self.setpoint = None                  # callable -> (mask, q, rates, thrust) or None
        self.sp_next = 0.0
        self.vt = None                        # the vehicle's clock: newest time_boot_ms [s]
        self.lift_z0 = None                   # lift-off watch: pad height (NED z [m]) ...
        self.lift_vt = None                   # ... and the vehicle time of lift-off [s]
        self.disarm_vt = None                 # vehicle time of the newest armed -> disarmed heartbeat [s]
        self.lift_run = 0
        self.z_log: list = []                 # (vehicle time [s], NED z [m])
        self.stale_heartbeats = 0             # heartbeats skipped by heartbeat_after_switch
        self.sp_gap_max = 0.0                 # the setpoint stream's longest gap [s], while it runs
        self.sp_last = None

    # ---- link ------------------------------------------------------------------------------------
    def log(self, text: str) -> None:
        if self.verbose:
            print(f"probe: {text}", file=sys.stderr)

    def connect(self, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.m = mavutil.mavlink_connection(self.url, dialect=DIALECT, source_system=SOURCE_SYSTEM,
                                                    source_component=SOURCE_COMPONENT, autoreconnect=False)
                break
            except OSError as e:
                if time.monotonic() > deadline:
                    raise ProbeError(f"cannot connect to {self.url}: {e}") from None
                time.sleep(0.5)
        self.pump(timeout_s, until=lambda: self.hb is not None)
        if self.hb is None:
            raise ProbeError(f"no autopilot heartbeat on {self.url} within {timeout_s:.0f} s")

    def close(self) -> None:
        if self.m is not None:
            self.m.close()

    def _send_heartbeat(self) -> None:
        """The probe's own heartbeat (an onboard controller); in step 11 also a ground station's, from its own
        system and component id on the same link (as a GCS and a companion behind one router)."""
        self.m.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                  mavlink.MAV_STATE_ACTIVE)
        if self.gcs:
            mav = self.m.mav
            ids = mav.srcSystem, mav.srcComponent
            mav.srcSystem, mav.srcComponent = GCS_SYSTEM, GCS_COMPONENT
            try:
                mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
            finally:
                mav.srcSystem, mav.srcComponent = ids

    def pump(self, duration_s: float, until=None) -> bool:
        """Receive (and send the heartbeat and any setpoint stream) for up to ``duration_s``; stop early
        when ``until()`` is true. Returns whether ``until`` became true."""
        deadline = time.monotonic() + duration_s
        while True:
            now = time.monotonic()
            self._send_due(now)
            if until is not None and until():
                return True
            if now >= deadline:
                return False
            wait = min(deadline - now, 0.01)
            try:
                msg = self.m.recv_match(blocking=True, timeout=wait)
            except (OSError, ConnectionError) as e:
                raise ProbeError(f"link lost: {e}") from None
            while msg is not None:
                now = time.monotonic()
                self._handle(msg, now)
                self._send_due(now)         # a backlog of messages does not hold up the setpoint stream
                msg = self.m.recv_match(blocking=False)

    def _send_due(self, now: float) -> None:
        """The heartbeat (1 Hz) and the setpoint stream (50 Hz), when due."""
        if now >= self.hb_next:
            self._send_heartbeat()
            self.hb_next = now + 1.0
        if self.setpoint is not None and now >= self.sp_next:
            if self.sp_last is not None:
                self.sp_gap_max = max(self.sp_gap_max, now - self.sp_last)
            self._send_setpoint(now)
            self.sp_last, self.sp_next = now, now + 0.02

    def _handle(self, msg, now: float) -> None:
        t = msg.get_type()
        if t == "BAD_DATA":
            return
        if self.hb is None:
            if t == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.type not in (
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER):
                self.ts, self.tc = msg.get_srcSystem(), msg.get_srcComponent()
            else:
                return
        if msg.get_srcSystem() != self.ts:
            return
        if msg.get_srcComponent() != self.tc and t != "STATUSTEXT":
            return
        if self.recording:
            self.arrivals.setdefault(t, []).append(now)
        self.other[t] = (now, msg)
        if t == "HEARTBEAT":
            was_armed = self.hb is not None and self.armed()
            self.hb, self.hb_t, self.hb_vt = msg, now, self.vt
            self.hb_count += 1
            if was_armed and not self.armed():
                self.disarm_vt = self.vt
        elif t == "EXTENDED_SYS_STATE":
            self.ess = msg
            if self.landed != msg.landed_state:
                self.landed_log.append((self.vt, msg.landed_state))
            self.landed = msg.landed_state
        elif t == "LOCAL_POSITION_NED":
            self.pos = msg
            self.vt = max(self.vt or 0.0, msg.time_boot_ms / 1000.0)
            self.z_log.append((self.vt, msg.z))
            # lift-off: three samples in a row 0.25 m above the pad (one noisy height sample is not a lift-off)
            if self.lift_z0 is not None and self.lift_vt is None:
                self.lift_run = self.lift_run + 1 if msg.z < self.lift_z0 - 0.25 else 0
                if self.lift_run == 3:
                    self.lift_vt = self.z_log[-3][0]
        elif t == "ATTITUDE":
            self.att_log.append((now, msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.time_boot_ms / 1000.0))
            self.vt = max(self.vt or 0.0, msg.time_boot_ms / 1000.0)
        elif t == "COMMAND_ACK":
            self.acks.append((now, msg.command, msg.result))
        elif t == "STATUSTEXT":
            self.texts.append((now, self.gcs, msg.severity, msg.text))
            self.log(f"STATUSTEXT {msg.text!r}")
        elif t == "PARAM_VALUE":
            self.params[msg.param_id] = (msg.param_type, msg.param_value, msg.param_count, msg.param_index)
        elif t == "HIGHRES_IMU":
            self.mag.append(math.sqrt(msg.xmag ** 2 + msg.ymag ** 2 + msg.zmag ** 2))

    # ---- helpers ---------------------------------------------------------------------------------
    def command(self, cmd: int, *params, timeout_s: float = 1.5) -> int | None:
        """COMMAND_LONG; the final ACK's result (IN_PROGRESS skipped), or None without one."""
        p = list(params) + [0.0] * (7 - len(params))
        t0 = time.monotonic()
        self.m.mav.command_long_send(self.ts, self.tc, cmd, 0, *p)
        return self._wait_ack(cmd, t0, timeout_s)

    def command_int(self, cmd: int, frame: int, *params, timeout_s: float = 1.5) -> int | None:
        p = list(params) + [0.0] * (4 - len(params))
        t0 = time.monotonic()
        self.m.mav.command_int_send(self.ts, self.tc, frame, cmd, 0, 0, *p, 0, 0, 0.0)
        return self._wait_ack(cmd, t0, timeout_s)

    def _wait_ack(self, cmd: int, t0: float, timeout_s: float) -> int | None:
        found = []

        def got():
            for t, c, r in self.acks:
                if t >= t0 and c == cmd and r != mavlink.MAV_RESULT_IN_PROGRESS:
                    found.append(r)
                    return True
            return False

        self.pump(timeout_s, until=got)
        self.acks = [a for a in self.acks if a[0] >= t0 - 5.0]
        return found[0] if found else None

    def mode_name(self, hb=None) -> str:
        hb = hb or self.hb
        if self.ap == "px4":
            main, sub = (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF
            for name, (mm, ss) in PX4_MODES.items():
                if mm == main and (ss == sub or (main != 4 and sub == 0)):
                    return name
            return f"{main}.{sub}"
        for name, num in ARDU_MODES.items():
            if num == hb.custom_mode:
                return name
        return str(hb.custom_mode)

    def set_mode(self, name: str) -> int | None:
        if self.ap == "px4":
            main, sub = PX4_MODES[name]
            return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub)
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, ARDU_MODES[name])

    def next_heartbeat(self, timeout_s: float = 2.5):
        t0 = time.monotonic()
        self.pump(timeout_s, until=lambda: self.hb_t > t0)
        return self.hb if self.hb_t > t0 else None

    def heartbeat_after_switch(self, before: str, timeout_s: float = 2.5):
        """The first heartbeat that shows the autopilot's state after a mode change it acknowledged, or None.

        A heartbeat that still shows ``before`` (the mode before the change) and left the vehicle less than
        :data:`SWITCH_SETTLE_S` of its own clock after the ACK is skipped: the autopilot may send it before it
        publishes its new state (PX4 acknowledges DO_SET_MODE from commander and publishes the new mode after;
        on a loaded machine a heartbeat went out between the two). A mode that really did not change shows in
        the next heartbeat, on the vehicle's clock past the settling time."""
        vt_ack = self.vt
        deadline = time.monotonic() + timeout_s
        while True:
            hb = self.next_heartbeat(max(0.0, deadline - time.monotonic()))
            if hb is None:
                return None
            if self.mode_name(hb) != before or vt_ack is None or self.hb_vt is None \
                    or self.hb_vt >= vt_ack + SWITCH_SETTLE_S:
                return hb
            self.stale_heartbeats += 1
            self.log(f"heartbeat {self.hb_vt - vt_ack:.3f} s after the ACK still shows {before}: the next one")

    def armed(self) -> bool:
        return bool(self.hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def set_interval(self, msg_id: int, rate_hz: float) -> int | None:
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)

    def _send_setpoint(self, now: float) -> None:
        sp = self.setpoint()
        if sp is None:
            return
        mask, q, rates, thrust = sp
        self.m.mav.set_attitude_target_send(int(now * 1000) & 0xFFFFFFFF, self.ts, self.tc, mask, q,
                                            rates[0], rates[1], rates[2], thrust)

    def z(self) -> float | None:
        return None if self.pos is None else self.pos.z

    def put(self, key: str, value) -> None:
        self.facts[key] = value
        self.log(f"{key}: {value}")

    # ---- the session -----------------------------------------------------------------------------
    def run(self) -> dict:
        """Run the whole session; returns the facts (a flat dict, key -> str / int / float / bool)."""
        t_start = time.monotonic()
        self.connect(self.heartbeat_timeout_s)
        self.step_heartbeat_and_defaults()
        self.step_autopilot_version()
        self.step_commands()
        self.step_streams()
        self.step_params()
        self.step_param_set_wrong_type()
        self.step_timesync()
        self.step_modes_disarmed()
        flying = self.step_takeoff()
        if flying:
            self.step_setpoints()
            self.step_land()
        else:
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
        self.step_statustext()
        for name, mid in LAST_REQUESTS:
            self.request_message(name, mid)
        self.log(f"probe took {time.monotonic() - t_start:.1f} s; {self.stale_heartbeats} heartbeat(s) skipped "
                 "as older than a mode change")
        return dict(sorted(self.facts.items()))

    def step_heartbeat_and_defaults(self) -> None:
        hb = self.hb
        self.put("heartbeat.type", enum_name("MAV_TYPE", hb.type, "MAV_TYPE_"))
        self.put("heartbeat.autopilot", enum_name("MAV_AUTOPILOT", hb.autopilot, "MAV_AUTOPILOT_"))
        self.put("heartbeat.mavlink_version", hb.mavlink_version)
        self.put("heartbeat.boot.mode", self.mode_name())
        self.put("heartbeat.boot.base_mode", hb.base_mode)
        self.put("heartbeat.boot.system_status", enum_name("MAV_STATE", hb.system_status, "MAV_STATE_"))
        self.put("link.mavlink2", self.m.mavlink20())
        # what comes before any request
        self.arrivals, self.recording = {}, True
        t0 = time.monotonic()
        self.pump(5.5)
        self.recording = False
        for t, times in sorted(self.arrivals.items()):
            if t in EVENT_MESSAGES:
                continue
            times = [x for x in times if x >= t0]
            self.put(f"default_stream.{t}", rate_band(len(times), times[-1] - times[0] if times else 0.0))
        hbs = self.arrivals.get("HEARTBEAT", [])
        self.put("heartbeat.rate", rate_band(len(hbs), hbs[-1] - hbs[0] if hbs else 0.0))

    def step_autopilot_version(self) -> None:
        self.other.pop("AUTOPILOT_VERSION", None)
        r = self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        self.put("command.MAV_CMD_REQUEST_MESSAGE.AUTOPILOT_VERSION.ack", result_name(r))
        self.pump(1.0, until=lambda: "AUTOPILOT_VERSION" in self.other)
        got = self.other.get("AUTOPILOT_VERSION")
        self.put("command.MAV_CMD_REQUEST_MESSAGE.AUTOPILOT_VERSION.answered", got is not None)
        if got is None:
            return
        av = got[1]
        v = av.flight_sw_version
        kinds = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}
        self.put("autopilot_version.flight_sw_version",
                 f"{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF} {kinds.get(v & 0xFF, v & 0xFF)}")
        for bit, entry in sorted(mavlink.enums["MAV_PROTOCOL_CAPABILITY"].items()):
            if entry.name.endswith("ENUM_END"):
                continue
            name = entry.name.replace("MAV_PROTOCOL_CAPABILITY_", "").lower()
            self.put(f"autopilot_version.capabilities.{name}", bool(av.capabilities & bit))
        known = 0
        for bit in mavlink.enums["MAV_PROTOCOL_CAPABILITY"]:
            known |= bit if not mavlink.enums["MAV_PROTOCOL_CAPABILITY"][bit].name.endswith("ENUM_END") else 0
        self.put("autopilot_version.capabilities.undefined_bits", av.capabilities & ~known)

    def step_commands(self) -> None:
        for name, mid in REQUESTS:
            if name == "AUTOPILOT_VERSION":
                continue
            self.other.pop(name, None)
            self.request_message(name, mid)
        self.other.pop("AUTOPILOT_VERSION", None)
        r = self.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
        self.put("command.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES.ack", result_name(r))
        self.pump(0.5, until=lambda: "AUTOPILOT_VERSION" in self.other)
        self.put("command.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES.answered", "AUTOPILOT_VERSION" in self.other)
        self.other.pop("MESSAGE_INTERVAL", None)
        r = self.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 30)
        self.put("command.MAV_CMD_GET_MESSAGE_INTERVAL.ack", result_name(r))
        self.pump(0.5, until=lambda: "MESSAGE_INTERVAL" in self.other)
        self.put("command.MAV_CMD_GET_MESSAGE_INTERVAL.answered", "MESSAGE_INTERVAL" in self.other)
        self.put("command.MAV_CMD_USER_1.ack", result_name(self.command(mavlink.MAV_CMD_USER_1)))
        for frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
            r = self.command_int(mavlink.MAV_CMD_REQUEST_MESSAGE, frame, 148)
            fname = enum_name("MAV_FRAME", frame, "MAV_FRAME_")
            self.put(f"command_int.MAV_CMD_REQUEST_MESSAGE.frame_{fname}.ack", result_name(r))
        r = self.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        self.put("command.MAV_CMD_NAV_RETURN_TO_LAUNCH.disarmed.ack", result_name(r))
        self.restore_mode()
        # the SET_MODE message, to the mode the vehicle is in: its ACK, if any
        hb = self.hb
        t0 = time.monotonic()
        self.m.mav.set_mode_send(self.ts, hb.base_mode | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, hb.custom_mode)
        self.pump(1.0)
        acks = [(c, r) for t, c, r in self.acks if t >= t0]
        self.put("message.SET_MODE.ack", "none" if not acks else f"command {acks[0][0]} {result_name(acks[0][1])}")

    def request_message(self, name: str, mid: int) -> None:
        self.other.pop(name, None)
        # PX4 answers DENIED when the message's data has not changed since its stream last sent it (its
        # default request_message() is the stream's send(), which sends only new data; SYS_STATUS was DENIED in
        # one run on a loaded machine): a DENIED request is asked again, REQUEST_DENIED_TRIES times in all
        for _ in range(REQUEST_DENIED_TRIES):
            r = self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mid)
            if r != mavlink.MAV_RESULT_DENIED:
                break
            self.pump(0.2)
        self.put(f"command.MAV_CMD_REQUEST_MESSAGE.{name}.ack", result_name(r))
        self.pump(0.5, until=lambda: name in self.other)
        self.put(f"command.MAV_CMD_REQUEST_MESSAGE.{name}.answered", name in self.other)

    def restore_mode(self) -> None:
        """Back to the boot mode (its ACK is enough: the next step's own change shows in a heartbeat)."""
        self.set_mode("AUTO.LOITER" if self.ap == "px4" else "STABILIZE")

    def step_streams(self) -> None:
        for label, streams in (("high", STREAMS_HIGH), ("mid", STREAMS_MID)):
            self.mag = []
            asked = []
            for name, mid, rate in streams:
                r = self.set_interval(mid, rate)
                self.put(f"stream.{name}.at_{rate:g}hz.ack", result_name(r))
                if r == mavlink.MAV_RESULT_ACCEPTED:
                    asked.append(name)
            # the streams' first messages (an autopilot busy with something else starts them late)
            self.arrivals, self.recording = {}, True
            self.pump(3.0, until=lambda: all(n in self.arrivals for n in asked))
            self.pump(0.3)
            self.arrivals = {}
            self.pump(2.5)
            self.recording = False
            for name, mid, rate in streams:
                times = self.arrivals.get(name, [])
                self.put(f"stream.{name}.at_{rate:g}hz.rate", rate_band(len(times), times[-1] - times[0]
                                                                          if times else 0.0))
            if label == "high":
                if self.mag:
                    mags = sorted(self.mag)
                    self.put("highres_imu.mag_magnitude", band(mags[len(mags) // 2], (0.1, 2.0, 100.0, 1e4), ""))
                if self.ess is not None:
                    self.put("extended_sys_state.vtol_state", self.ess.vtol_state)
                    self.put("extended_sys_state.disarmed.landed_state", landed_name(self.ess.landed_state))
        for name, mid, rate in STREAMS_WORK:
            self.set_interval(mid, rate)

    def step_params(self) -> None:
        names = PX4_PARAMS if self.ap == "px4" else ARDU_PARAMS
        self.params = {}
        self.m.mav.param_request_read_send(self.ts, self.tc, b"", 0)
        self.pump(1.0, until=lambda: any(v[3] == 0 for v in self.params.values()))
        counts = [v[2] for v in self.params.values()]
        self.put("param.count", band(counts[0] if counts else None, (50, 500, 5000), ""))
        for name in names:
            for _ in range(2):
                self.m.mav.param_request_read_send(self.ts, self.tc, name.encode(), -1)
                if self.pump(0.6, until=lambda: name in self.params):
                    break
            got = self.params.get(name)
            if got is None:
                self.put(f"param.{name}.type", "absent")
                self.put(f"param.{name}.value", "absent")
                continue
            ptype, raw = got[0], got[1]
            self.put(f"param.{name}.type", enum_name("MAV_PARAM_TYPE", ptype, "MAV_PARAM_TYPE_"))
            value = norm_value(self.decode_param(ptype, raw))
            if name in SYSID_PARAMS and value == self.ts:
                value = "heartbeat's system id"      # PX4 SITL's id follows its instance number
            self.put(f"param.{name}.value", value)

    def step_param_set_wrong_type(self) -> None:
        """PARAM_SET of a float parameter's own value, declared INT32: PX4 writes nothing when the declared type
        is not the parameter's ('param types mismatch'), ArduPilot converts. Writing the same value changes
        nothing either way; the fact is whether a PARAM_VALUE answers."""
        name = "COM_OF_LOSS_T" if self.ap == "px4" else "MOT_THST_HOVER"
        got = self.params.get(name)
        if got is None:
            return
        self.params.pop(name)
        self.m.mav.param_set_send(self.ts, self.tc, name.encode(), got[1], mavlink.MAV_PARAM_TYPE_INT32)
        answered = self.pump(1.0, until=lambda: name in self.params)
        self.put("param_set.wrong_type.answered", answered)
        if answered:
            self.put("param_set.wrong_type.value_kept", self.params[name][1] == got[1])

    def step_timesync(self) -> None:
        """A TIMESYNC request: answered, with the request echoed, and in which units the vehicle's clock is."""
        ts1 = time.monotonic_ns()
        self.other.pop("TIMESYNC", None)
        self.m.mav.timesync_send(0, ts1)
        ok = self.pump(1.0, until=lambda: "TIMESYNC" in self.other and self.other["TIMESYNC"][1].ts1 == ts1)
        self.put("timesync.answered", ok)
        if ok and self.vt:
            ratio = self.other["TIMESYNC"][1].tc1 / (self.vt * 1e9)
            self.put("timesync.tc1_units", "ns" if 0.5 < ratio < 2 else "us" if 0.5e-3 < ratio < 2e-3 else "other")

    def decode_param(self, ptype: int, raw: float) -> float:
        """PX4 packs integers bytewise into the float; ArduPilot casts them (the capability bits say which)."""
        if self.ap == "px4" and ptype in (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32,
                                          mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_INT8,
                                          mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_UINT16):
            b = struct.pack("<f", raw)
            return float(struct.unpack("<i" if ptype != mavlink.MAV_PARAM_TYPE_UINT32 else "<I", b)[0])
        return raw

    def step_modes_disarmed(self) -> None:
        modes = PX4_MODES if self.ap == "px4" else ARDU_MODES
        for name in modes:
            before = self.mode_name()
            r = self.set_mode(name)
            self.put(f"mode.{name}.disarmed", result_name(r))
            hb = self.heartbeat_after_switch(before) if r == mavlink.MAV_RESULT_ACCEPTED else None
            if hb is not None:
                self.put(f"mode.{name}.disarmed.heartbeat_mode", self.mode_name(hb))
                self.put(f"mode.{name}.disarmed.system_status",
                         enum_name("MAV_STATE", hb.system_status, "MAV_STATE_"))
                self.put(f"mode.{name}.disarmed.base_mode", hb.base_mode)
            self.restore_mode()
        if self.ap == "px4":
            # OFFBOARD after a single setpoint (no stream)
            self.m.mav.set_attitude_target_send(0, self.ts, self.tc, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
            self.pump(0.05)
            self.put("mode.OFFBOARD.disarmed_one_setpoint", result_name(self.set_mode("OFFBOARD")))
            self.restore_mode()

    def _hold_thrust(self, z0: float) -> float:
        """Collective thrust that holds height ``z0`` (NED z [m]): 0.5 is hover on PX4 SIH and the imitation,
        and 'hold altitude' in ArduCopter's default climb-rate reading of thrust."""
        if self.pos is None:
            return 0.5
        u = 0.08 * (self.pos.z - z0) + 0.08 * self.pos.vz
        return 0.5 + max(-0.1, min(0.1, u))

    def step_takeoff(self) -> bool:
        """Arm and take off to about 2.5 m; durations on the vehicle's clock (robust to a loaded machine)."""
        self.pump(2.0, until=lambda: self.pos is not None)
        self.z_log = []
        self.pump(1.0)
        zs = sorted(z for _, z in self.z_log) or ([self.z()] if self.pos is not None else [])
        z0 = zs[len(zs) // 2] if zs else None          # the pad: median height over 1 s
        self.set_mode("AUTO.LOITER" if self.ap == "px4" else "GUIDED")
        self.next_heartbeat(1.2)
        self.landed_log = []
        self.lift_z0, self.lift_vt, self.lift_run = z0, None, 0
        r = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        vt_arm = self.vt
        self.put("arming.ack", result_name(r))
        if r != mavlink.MAV_RESULT_ACCEPTED:
            return False
        before = self.mode_name()
        if self.ap == "px4":
            r = self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                             float("nan"))
        else:
            r = self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.5)
        self.put("takeoff.ack", result_name(r))
        hb = self.heartbeat_after_switch(before)
        if hb is not None:
            self.put("takeoff.armed.heartbeat_mode", self.mode_name(hb))
            self.put("takeoff.armed.base_mode", hb.base_mode)
        if r != mavlink.MAV_RESULT_ACCEPTED or z0 is None or vt_arm is None:
            return False
        lifted = self.pump(12.0, until=lambda: self.lift_vt is not None)
        lift = self.lift_vt - vt_arm if lifted else None
        self.log(f"lift-off {lift} s after arming (vehicle clock)")
        self.put("takeoff.liftoff_after_arm", band(lift, (1.0, 8.0), "s"))
        if not lifted:
            return False
        up = self.pump(12.0, until=lambda: self.z() < z0 - 2.0)
        climb = self.vt - self.lift_vt if up else None
        # (the climb time itself is not a fact: real PX4 SIH's varied from 1.2 to 6.9 s between runs)
        self.log(f"2 m {climb} s after lift-off (vehicle clock)")
        self.pump(8.0, until=lambda: abs(self.pos.vz) < 0.15)
        self.pump(1.0)
        self.put("takeoff.height", band(z0 - self.z(), (1.0, 2.0, 3.0, 5.0), "m"))
        self.put("takeoff.landed_states", ",".join(landed_name(s) for _, s in self.landed_log))
        self.put("takeoff.heartbeat_mode_after", self.mode_name())
        self.put("heartbeat.in_air.system_status", enum_name("MAV_STATE", self.hb.system_status, "MAV_STATE_"))
        self.z_hover = self.z()
        return self.z() < z0 - 1.0

    def step_setpoints(self) -> None:
        """The external-control mode in the air, then setpoints by type_mask, judged by the vehicle's
        response: body rates first (the stream before the switch is zero body rates), then attitude."""
        zh = self.z_hover
        yaw = self.att_log[-1][3] if self.att_log else 0.0
        level = quat_from_euler(0, 0, yaw)
        state = {"sp": (128, level, (0, 0, 0))}

        def sp():
            mask, q, rates = state["sp"]
            return mask, q, rates, self._hold_thrust(zh)

        self.setpoint = sp
        ext = "OFFBOARD" if self.ap == "px4" else "GUIDED_NOGPS"
        self.pump(1.5)                      # stream first (PX4 wants a live stream before OFFBOARD)
        before = self.mode_name()
        r = self.set_mode(ext)
        self.put(f"mode.{ext}.armed_in_air", result_name(r))
        hb = self.heartbeat_after_switch(before)
        if hb is not None:
            self.put(f"mode.{ext}.armed_in_air.heartbeat_mode", self.mode_name(hb))
            self.put(f"mode.{ext}.armed_in_air.base_mode", hb.base_mode)
        if r != mavlink.MAV_RESULT_ACCEPTED:
            self.setpoint = None
            return
        self.pump(0.5)
        # body rates: +0.4 rad/s roll for 0.5 s, then back (about 11 deg and back)
        state["sp"] = (128, level, (0.4, 0, 0))
        t0, vt0 = time.monotonic(), self.vt
        self.pump(0.5)
        state["sp"] = (128, level, (-0.4, 0, 0))
        self.pump(0.5)
        state["sp"] = (7, level, (0, 0, 0))
        before = [a[1] for a in self.att_log if t0 - 0.2 < a[0] <= t0]
        peak = [a[1] for a in self.att_log if t0 + 0.4 < a[0] < t0 + 0.6]
        p = [a[4] for a in self.att_log if t0 + 0.25 < a[0] < t0 + 0.5]
        d = (sum(peak) / len(peak) - sum(before) / len(before)) if before and peak else 0.0
        self.log(f"mask 128: roll change {math.degrees(d):.1f} deg, mean roll rate "
                 f"{sum(p) / max(1, len(p)):.3f} rad/s over {len(p)} samples")
        self.put("setpoint.SET_ATTITUDE_TARGET.type_mask_128",
                 "accepted" if d > math.radians(4) else "ignored" if d < math.radians(1.5) else "weak")
        # the roll rate's rise to 63 % of the step, on the vehicle's clock (from its newest sample when the
        # step was sent: the downlink's delay is in it)
        rise = next((a[5] - vt0 for a in self.att_log if a[0] > t0 and a[4] > 0.63 * 0.4), None)
        self.log(f"mask 128: 63 % of the rate step after {rise} s (vehicle clock)")
        self.put("setpoint.body_rate_step.rise_63pct", band(rise, (0.04, 0.2), "s"))
        self.pump(1.0)
        tilt = math.radians(8.0)
        for mask in (7, 3, 0):
            state["sp"] = (mask, quat_from_euler(tilt, 0, yaw), (0, 0, 0))
            t0 = time.monotonic()
            self.pump(0.6)
            roll = [a[1] for a in self.att_log if a[0] > t0 + 0.35]
            state["sp"] = (7, level, (0, 0, 0))
            m = sum(roll) / len(roll) if roll else 0.0
            self.log(f"mask {mask}: mean roll {math.degrees(m):.1f} deg")
            self.put(f"setpoint.SET_ATTITUDE_TARGET.type_mask_{mask}",
                     "accepted" if m > math.radians(4) else "ignored" if m < math.radians(1.5) else "weak")
            self.pump(1.0)
        # the setpoint stream stops (a companion lost): the mode 1.6 s later (PX4: COM_OF_LOSS_T 1 s, then
        # COM_OBL_RC_ACT; ArduCopter: GUID_TIMEOUT 3 s, then level in the same mode)
        self.setpoint = None
        t_loss = time.monotonic()
        # the stream kept up (a probe starved of CPU for STARVED_S would let PX4 time out of OFFBOARD, and the
        # facts after it would be the probe's, not the autopilot's): said as a fact, so that it shows in the diff
        self.log(f"setpoint stream: longest gap {self.sp_gap_max:.3f} s")
        self.put("probe.setpoint_stream", "steady" if self.sp_gap_max < STARVED_S else "starved")
        self.pump(1.6)
        hb = self.next_heartbeat(1.5)
        if hb is not None:
            self.put("setpoint_loss.heartbeat_mode", self.mode_name(hb))
        self.log(f"mode {self.mode_name()} {time.monotonic() - t_loss:.1f} s after the last setpoint")
        # back to the autopilot's own hold, armed in the air
        hold = "AUTO.LOITER" if self.ap == "px4" else "GUIDED"
        r = self.set_mode(hold)
        self.put(f"mode.{hold}.armed_in_air", result_name(r))
        self.pump(1.0)
        self.pump(4.0, until=lambda: abs(self.pos.vz) < 0.15)

    def step_land(self) -> None:
        """NAV_LAND from the hover; the landing's durations on the vehicle's clock (the disarm to within
        the heartbeat's period)."""
        t_land = time.monotonic()
        self.landed_log = [(self.vt, self.landed)] if self.landed is not None else []
        vt0 = self.vt
        height = self.lift_z0 - self.z() if self.lift_z0 is not None and self.pos is not None else None
        self.disarm_vt = None
        before = self.mode_name()
        r = self.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                         float("nan") if self.ap == "px4" else 0)
        self.put("land.ack", result_name(r))
        hb = self.heartbeat_after_switch(before)
        if hb is not None:
            self.put("land.heartbeat_mode", self.mode_name(hb))
        on_ground = self.pump(25.0, until=lambda: self.landed == mavlink.MAV_LANDED_STATE_ON_GROUND)
        vt_ground = self.landed_log[-1][0] if on_ground else None
        ground = vt_ground - vt0 if on_ground and vt_ground is not None and vt0 is not None else None
        self.log(f"ON_GROUND {ground} s after NAV_LAND from {height} m (vehicle clock)")
        # the last metre: from 1 m above the pad to ON_GROUND (the final descent and the land detector; the
        # height the landing starts from varies, and the descent above it with it). One wide band: real PX4
        # SIH took 4.4 to over 8 s from run to run (its height estimate drifts on the pad)
        below = next((t for t, z in self.z_log if vt0 is not None and t >= vt0 and self.lift_z0 is not None
                      and z > self.lift_z0 - 1.0), None)
        last_m = vt_ground - below if on_ground and below is not None and vt_ground is not None else None
        self.log(f"ON_GROUND {last_m} s after passing 1 m (vehicle clock)")
        self.put("land.last_metre_to_on_ground", band(last_m, (1.5, 20.0), "s"))
        disarmed = self.pump(8.0, until=lambda: not self.armed())
        dis = self.disarm_vt - vt_ground if disarmed and ground is not None and self.disarm_vt else None
        self.log(f"disarmed {dis} s after ON_GROUND (vehicle clock)")
        self.put("land.disarm_after_on_ground", band(dis, (1.5, 5.0), "s") if on_ground else "none")
        self.put("land.landed_states", ",".join(landed_name(s) for _, s in self.landed_log))
        self.next_heartbeat(1.5)
        texts = [tx for t, _, _, tx in self.texts if t >= t_land and "isarm" in tx]
        self.put("land.disarm_text", texts[0].rstrip() if texts else "none")
        self.put("land.heartbeat_mode_after_disarm", self.mode_name())
        self.put("land.system_status_after_disarm", enum_name("MAV_STATE", self.hb.system_status, "MAV_STATE_"))
        if not disarmed:
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)

    def step_statustext(self) -> None:
        self.put("statustext.onboard_link", "seen" if any(not g for _, g, _, _ in self.texts) else "none")
        self.gcs, self.hb_next = True, 0.0
        self.pump(1.5)
        mode = "POSCTL" if self.ap == "px4" else "LAND"
        self.set_mode(mode)
        self.next_heartbeat(1.5)
        r = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.put(f"arming.in_{mode}", result_name(r))
        if r == mavlink.MAV_RESULT_ACCEPTED:
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
        self.pump(1.5)
        gcs = [tx for _, g, _, tx in self.texts if g]
        self.put("statustext.gcs_link", "seen" if gcs else "none")
        if gcs:
            self.put("statustext.gcs_link.trailing_tab", any(tx.endswith("\t") for tx in gcs))
        self.restore_mode()


def probe(url: str, autopilot: str, verbose: bool = False, heartbeat_timeout_s: float = 30.0) -> dict:
    """Run the conformance probe against the autopilot at ``url`` and return its facts.

    Parameters
    ----------
    url : str
        A pymavlink connection string (``udpin:127.0.0.1:14540``, ``tcp:127.0.0.1:5760``, ``/dev/ttyACM0``).
    autopilot : str
        ``px4`` or ``ardupilot``: which mode table, parameter list and parameter encoding to use.
    verbose : bool
        Print each fact and status text to stderr as it comes.
    heartbeat_timeout_s : float
        How long to wait for the autopilot's first heartbeat [s].

    Returns
    -------
    dict
        Fact key -> value, sorted by key. Raises :class:`ProbeError` when there is no heartbeat.
    """
    p = Probe(url, autopilot, verbose, heartbeat_timeout_s)
    try:
        return p.run()
    finally:
        p.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.conformance.probe",
                                 description="Probe an autopilot (a simulator only: it takes off and lands) and "
                                             "print / write its conformance facts.")
    ap.add_argument("--connect", required=True, help="pymavlink URL, e.g. udpin:127.0.0.1:14540 or tcp:127.0.0.1:5760")
    ap.add_argument("--autopilot", required=True, choices=("px4", "ardupilot"))
    ap.add_argument("--json", type=Path, help="write the facts to this JSON file")
    ap.add_argument("--timeout", type=float, default=30.0, metavar="S",
                    help="seconds to wait for the autopilot's first heartbeat (default 30)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    if args.json is not None:
        parent = args.json.resolve().parent
        if not parent.is_dir() or not os.access(parent, os.W_OK):
            print(f"probe: cannot write {args.json}: {parent} is not a writable directory", file=sys.stderr)
            return 2
    try:
        facts = probe(args.connect, args.autopilot, args.verbose, args.timeout)
    except ProbeError as e:
        print(f"probe: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("probe: interrupted", file=sys.stderr)
        return 130
    text = json.dumps(facts, indent=1, sort_keys=True)
    if args.json is not None:
        args.json.write_text(text + "\n")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
