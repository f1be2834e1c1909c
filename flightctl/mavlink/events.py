"""Typed events the companion codec produces from MAVLink messages (frozen dataclasses, SI units).

Sensor data become the core's own samples (:mod:`flightctl.types`: ImuSample, AttitudeSample,
PositionSample, BaroSample); everything else becomes one of the events below. Timestamps ``t_us``
are always taken from the message (time_boot_ms x 1000 or time_usec) on the autopilot's clock, never
from the arrival time. Frames: NED world, FRD body.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

# MAV_PARAM_TYPE -> struct format of the 4 bytes PX4 packs an integer parameter into ("bytewise").
_PARAM_INT_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """HEARTBEAT from one component.

    Attributes
    ----------
    sysid, compid : int
        Sender system and component ids.
    autopilot : str
        'PX4', 'ArduPilot', 'none' (MAV_AUTOPILOT_INVALID: GCS, companion, peripheral) or 'other'.
    autopilot_id : int
        Raw MAV_AUTOPILOT value.
    mav_type : int
        MAV_TYPE (2 = quadrotor, 6 = GCS, 18 = onboard controller, ...).
    base_mode : int
        MAV_MODE_FLAG bits (1 = custom mode enabled, 128 = safety armed).
    custom_mode : int
        Autopilot-specific mode (PX4: main mode << 16 | sub mode << 24; ArduPilot: mode number).
    system_status : int
        MAV_STATE (3 standby, 4 active, 5 critical, ...).
    armed : bool
        base_mode has MAV_MODE_FLAG_SAFETY_ARMED.
    mode : str
        Decoded mode name, e.g. 'OFFBOARD', 'AUTO.LAND', 'POSCTL', 'GUIDED_NOGPS', 'LAND'.
    """

    sysid: int
    compid: int
    autopilot: str
    autopilot_id: int
    mav_type: int
    base_mode: int
    custom_mode: int
    system_status: int
    armed: bool
    mode: str

    @property
    def is_autopilot(self) -> bool:
        """The sender is an autopilot (PX4, ArduPilot or another stack), not a GCS or peripheral."""
        return self.autopilot != "none"

    @property
    def in_offboard(self) -> bool:
        """The autopilot is in the companion's mode: PX4 OFFBOARD, ArduPilot GUIDED or GUIDED_NOGPS."""
        if self.autopilot == "PX4":
            return self.mode == "OFFBOARD"
        if self.autopilot == "ArduPilot":
            return self.mode in ("GUIDED", "GUIDED_NOGPS")
        return False

    @property
    def in_land_mode(self) -> bool:
        """The autopilot is landing by itself: PX4 AUTO.LAND / AUTO.PRECLAND, ArduPilot LAND."""
        if self.autopilot == "PX4":
            return self.mode in ("AUTO.LAND", "AUTO.PRECLAND")
        if self.autopilot == "ArduPilot":
            return self.mode == "LAND"
        return False


@dataclass(frozen=True, slots=True)
class CommandAck:
    """COMMAND_ACK: ``command`` (MAV_CMD), ``result`` (MAV_RESULT) and its name ('ACCEPTED', 'DENIED', ...)."""

    sysid: int
    compid: int
    command: int
    result: int
    result_name: str
    progress: int
    result_param2: int
    target_system: int
    target_component: int

    @property
    def accepted(self) -> bool:
        """MAV_RESULT_ACCEPTED (0)."""
        return self.result == 0


@dataclass(frozen=True, slots=True)
class StatusText:
    """STATUSTEXT: ``severity`` (MAV_SEVERITY 0 emergency .. 7 debug), its name, and the text."""

    sysid: int
    compid: int
    severity: int
    severity_name: str
    text: str


@dataclass(frozen=True, slots=True)
class AutopilotVersion:
    """AUTOPILOT_VERSION: MAV_PROTOCOL_CAPABILITY bits and the flight software version
    (``major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE``)."""

    sysid: int
    capabilities: int
    flight_sw_version: int


@dataclass(frozen=True, slots=True)
class AutopilotEvent:
    """EVENT (id 410), PX4's events protocol: what PX4 reports instead of STATUSTEXT on a link that has not
    sent a GCS heartbeat. The text lives in the firmware's event metadata, not in the message, so only the
    id, the time, the sequence number, the log level (MAV_SEVERITY-like, low nibble of log_levels:
    0 emergency .. 7 debug) and the raw argument bytes are known here.
    """

    event_id: int
    t_ms: int
    sequence: int
    log_level: int
    arguments: bytes


@dataclass(frozen=True, slots=True)
class ParamValue:
    """PARAM_VALUE.

    Attributes
    ----------
    name : str
        Parameter id, e.g. 'MPC_THR_HOVER'.
    value : float
        ``param_value`` as a float (right for REAL32 parameters, and for ArduPilot integers).
    param_type : int
        MAV_PARAM_TYPE (9 = REAL32, 6 = INT32, ...).
    count, index : int
        Total parameter count and this one's index.
    raw_value_bytes : bytes
        The 4 bytes of ``param_value`` as received (little endian), for bytewise-packed integers.
    """

    name: str
    value: float
    param_type: int
    count: int
    index: int
    raw_value_bytes: bytes

    def as_int(self, bytewise: bool) -> int:
        """The value as an integer.

        Parameters
        ----------
        bytewise : bool
            True for PX4, which packs integer parameters bytewise into the float's 4 bytes
            (decoded from the raw bytes, so NaN bit patterns survive); False for ArduPilot, which
            sends the integer's value as a float.
        """
        if bytewise and self.param_type in _PARAM_INT_FORMATS:
            fmt = _PARAM_INT_FORMATS[self.param_type]
            return struct.unpack(fmt, self.raw_value_bytes[:struct.calcsize(fmt)])[0]
        return int(round(self.value))


@dataclass(frozen=True, slots=True)
class ExtendedSysState:
    """EXTENDED_SYS_STATE: MAV_LANDED_STATE (0 undefined, 1 on ground, 2 in air, 3 takeoff, 4 landing)."""

    landed_state: int
    landed_state_name: str
    vtol_state: int

    @property
    def on_ground(self) -> bool:
        """landed_state == MAV_LANDED_STATE_ON_GROUND."""
        return self.landed_state == 1


@dataclass(frozen=True, slots=True)
class SysStatus:
    """SYS_STATUS health summary.

    Attributes
    ----------
    sensors_present, sensors_enabled, sensors_health : int
        MAV_SYS_STATUS_SENSOR bitmasks.
    unhealthy_mask : int
        Bits present and enabled but not healthy.
    prearm_ok : bool or None
        The pre-arm check bit (MAV_SYS_STATUS_PREARM_CHECK) is healthy; None if not reported.
    load_pct : float
        Main loop load [%].
    voltage_v : float or None
        Battery voltage [V]; None if unknown.
    battery_remaining_pct : int
        Remaining battery [%], -1 if unknown.
    drop_rate_comm_pct : float
        Communication drop rate [%].
    """

    sensors_present: int
    sensors_enabled: int
    sensors_health: int
    unhealthy_mask: int
    prearm_ok: bool | None
    load_pct: float
    voltage_v: float | None
    battery_remaining_pct: int
    drop_rate_comm_pct: float

    @property
    def healthy(self) -> bool:
        """No enabled sensor is unhealthy (the pre-arm bit included)."""
        return self.unhealthy_mask == 0


@dataclass(frozen=True, slots=True)
class Timesync:
    """TIMESYNC: a request has tc1 = 0 and ts1 = the sender's time; a reply has tc1 = the replier's time.

    Attributes
    ----------
    tc1_ns, ts1_ns : int
        Time fields [ns].
    """

    tc1_ns: int
    ts1_ns: int

    @property
    def is_request(self) -> bool:
        """tc1 == 0."""
        return self.tc1_ns == 0


@dataclass(frozen=True, slots=True)
class BodyRates:
    """Body rates (p, q, r) from ATTITUDE / ATTITUDE_QUATERNION, FRD [rad/s] (the autopilot's estimate)."""

    t_us: int
    rates_frd_rad_s: tuple


@dataclass(frozen=True, slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED: position [m] and velocity [m/s], NED (altitude h = -pos_ned_m[2])."""

    t_us: int
    pos_ned_m: tuple
    vel_ned_m_s: tuple

    @property
    def alt_m(self) -> float:
        """Altitude h = -z [m]."""
        return -self.pos_ned_m[2]


@dataclass(frozen=True, slots=True)
class RangeSample:
    """DISTANCE_SENSOR pointing down (MAV_SENSOR_ROTATION_PITCH_270), converted from cm to m.

    Attributes
    ----------
    t_us : int
        Message time [us].
    distance_m, min_distance_m, max_distance_m : float
        Measured range and the valid range [m] (along the sensor axis, not yet tilt-corrected).
    sensor_id : int
        DISTANCE_SENSOR.id.
    in_range : bool
        min_distance_m <= distance_m <= max_distance_m.
    """

    t_us: int
    distance_m: float
    min_distance_m: float
    max_distance_m: float
    sensor_id: int
    in_range: bool


@dataclass(frozen=True, slots=True)
class ActuatorOutputs:
    """Actuator outputs for saturation flags.

    Attributes
    ----------
    t_us : int
        Message time [us].
    source : str
        'ACTUATOR_OUTPUT_STATUS' (values as the autopilot reports them) or 'SERVO_OUTPUT_RAW'
        (values in us of PWM).
    values : tuple of float
        Outputs: for ACTUATOR_OUTPUT_STATUS the first ``active`` of the 32 (PX4 sends the number of
        outputs in ``active``); for SERVO_OUTPUT_RAW servo1..16.
    port : int
        SERVO_OUTPUT_RAW port (0 for ACTUATOR_OUTPUT_STATUS).
    active : int
        ACTUATOR_OUTPUT_STATUS.active as received (16 for SERVO_OUTPUT_RAW).
    """

    t_us: int
    source: str
    values: tuple
    port: int
    active: int


@dataclass(frozen=True, slots=True)
class AttitudeTarget:
    """ATTITUDE_TARGET (83): the attitude the autopilot's own attitude controller is flying to.

    ArduPilot integrates body-rate setpoints into this target (flightctl.autopilots.ardupilot).

    Attributes
    ----------
    t_us : int
        Message time [us] (autopilot clock).
    q_wxyz : tuple of 4 float
        Target attitude (w, x, y, z), FRD body -> NED.
    body_rates_frd_rad_s : tuple of 3 float
        Target body rates (p, q, r), FRD [rad/s].
    thrust_norm : float
        Collective thrust the autopilot applies, 0..1 [-].
    """

    t_us: int
    q_wxyz: tuple
    body_rates_frd_rad_s: tuple
    thrust_norm: float
