"""ArduCopter's rules that the ArduPilot personality of the SITL follows (pure functions and tables).

Each rule is what ArduCopter 4.7 does where a companion can see it, learnt from its source (ArduCopter's
``GCS_MAVLink_Copter.cpp``, ``mode_guided.cpp``, ``land_detector.cpp``, ``AP_Arming_Copter.cpp``,
``motors.cpp``; ``AC_AttitudeControl``; ``GCS_Common.cpp``) and checked against ArduCopter 4.7.0-dev SITL.
:mod:`sitl.autopilot`, :mod:`sitl.telemetry` and :mod:`sitl.endpoint` call them from small hooks;
docs/sitl.md (ArduPilot personality) says what each one changes and why.

Rules
-----
* **Setpoints** (:func:`attitude_target_rule`): body rates all used or all ignored; a partly used set,
  an ignored thrust or a non-unit quaternion drops the message and re-initialises GUIDED (the vehicle
  levels and holds, as with no setpoint at all).
* **Body rates** (:func:`shape_rate`, :func:`integrate_target`): a rate setpoint is not flown by a rate
  loop. ArduPilot slews it by its angular acceleration limits (ATC_ACCEL_R/P/Y_MAX), integrates it into
  its attitude target, and flies that target with its attitude controller, the rate as feed-forward.
* **Start** (:data:`ARMING_DELAY_S`, :data:`SPOOL_TIME_S`): motors off for 2 s after arming, then a
  spool-up over MOT_SPOOL_TIME, and only when a positive thrust or climb is asked for; the vehicle is
  "landed" (EXTENDED_SYS_STATE ON_GROUND) until the spool-up is complete.
* **Landing** (:func:`throttle_mix_min`, :data:`LAND_DETECTOR_TRIGGER_S`): the land detector needs the
  throttle mix at its minimum, which ArduCopter selects only when its own position controller demands a
  descent (LAND, the RTL landing, GUIDED climb-rate descent). With the companion's thrust in GUIDED_NOGPS
  it never fires.
* **Hover learning** (:func:`learn_hover`): MOT_HOVER_LEARN 2 filters the throttle in level, steady flight
  into MOT_THST_HOVER (time constant 10 s).
* **Link**: no ALTITUDE (141); the default streams before any request; the stream groups of
  REQUEST_DATA_STREAM; SET_MODE without COMMAND_ACK; AUTOPILOT_VERSION; parameter types; HIGHRES_IMU's
  magnetometer scale.
"""

from __future__ import annotations

import math

__all__ = [
    "ARMING_DELAY_S", "SPOOL_TIME_S", "LAND_DETECTOR_TRIGGER_S", "MISSING_MSG_IDS", "missing_message_text",
    "DEFAULT_RATES_HZ", "STREAM_GROUPS", "ON_REQUEST_ONLY", "CAPABILITIES", "FLIGHT_SW_VERSION", "VTOL_STATE_MC",
    "HIGHRES_IMU_MAG_PER_GAUSS", "ACCEL_MAX_RAD_S2", "attitude_target_rule", "shape_rate", "integrate_target",
    "throttle_mix_min", "learn_hover", "HOVER_LEARN_TC_S", "ACCEPTED_WHILE_DISARMED_ONLY",
]

#: ARMING_DELAY_SEC (ArduCopter config.h): motors held off after arming [s]
ARMING_DELAY_S = 2.0
#: MOT_SPOOL_TIME default: ground idle to full throttle range [s]
SPOOL_TIME_S = 0.5
#: LAND_DETECTOR_TRIGGER_SEC: landing criteria held this long before land_complete [s]
LAND_DETECTOR_TRIGGER_S = 1.0
#: AP_MOTORS_THST_HOVER_TC: time constant of the hover-throttle learning [s]
HOVER_LEARN_TC_S = 10.0
#: THROTTLE_HOVER_VEL_Z_MAX (60 cm/s) and the 5 deg attitude window of update_throttle_hover
_HOVER_LEARN_VZ_M_S = 0.6
_HOVER_LEARN_TILT_RAD = math.radians(5.0)
#: LAND_CHECK_LARGE_ANGLE_CD: an angle target above 15 deg keeps the throttle mix up (not when landing)
_LAND_LARGE_ANGLE_RAD = math.radians(15.0)

#: messages ArduPilot has no ap_message for (a request is DENIED, REQUEST_MESSAGE FAILED, with a STATUSTEXT;
#: GCS_MAVLink's mavlink_id_to_ap_message_id has no entry for them): ALTITUDE (141) on ArduCopter. A companion
#: takes its altitude from LOCAL_POSITION_NED instead, as on the real firmware.
MISSING_MSG_IDS: frozenset = frozenset({141})


def missing_message_text(msg_id: int) -> str:
    """ArduPilot's STATUSTEXT when asked for a message it does not have."""
    return f"No ap_message for mavlink id ({int(msg_id)})"


#: what a link sends before any stream request [Hz]: HEARTBEAT only (SRn_ rates at 0, as on a serial port by
#: default; ArduCopter 4.7 SITL sent nothing else in the first 5.5 s on its TCP port). HOME_POSITION still goes
#: out when home changes (arming).
DEFAULT_RATES_HZ = {0: 1.0}

#: REQUEST_DATA_STREAM's req_stream_id -> the messages of that group the SITL sends (ArduCopter's
#: GCS_MAVLink_Copter.cpp stream lists, restricted to the messages emulated here). HIGHRES_IMU,
#: ATTITUDE_QUATERNION and ATTITUDE_TARGET are in no group: only SET_MESSAGE_INTERVAL starts them.
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    1: (29,),                    # RAW_SENSORS: SCALED_PRESSURE (and RAW_IMU, not emulated)
    2: (1, 24),                  # EXTENDED_STATUS: SYS_STATUS, GPS_RAW_INT
    6: (33, 32),                 # POSITION: GLOBAL_POSITION_INT, LOCAL_POSITION_NED
    10: (30,),                   # EXTRA1: ATTITUDE
    11: (74,),                   # EXTRA2: VFR_HUD
    12: (132, 147, 245),         # EXTRA3: DISTANCE_SENSOR, BATTERY_STATUS, EXTENDED_SYS_STATE
}
STREAM_GROUPS[0] = tuple(sorted({m for ids in STREAM_GROUPS.values() for m in ids}))  # MAV_DATA_STREAM_ALL
#: messages only SET_MESSAGE_INTERVAL (or REQUEST_MESSAGE) gives
ON_REQUEST_ONLY = frozenset({105, 31, 83})

# MAV_PROTOCOL_CAPABILITY bits of ArduCopter 4.7 (64495)
_MISSION_FLOAT, _PARAM_FLOAT, _MISSION_INT, _COMMAND_INT, _FTP = 1, 2, 4, 8, 32
_SET_ATTITUDE_TARGET, _SET_POSITION_TARGET_LOCAL_NED, _SET_POSITION_TARGET_GLOBAL_INT, _TERRAIN = 64, 128, 256, 512
_FLIGHT_TERMINATION, _COMPASS_CALIBRATION, _MAVLINK2, _MISSION_FENCE, _MISSION_RALLY = 2048, 4096, 8192, 16384, 32768
REAL_CAPABILITIES = (_MISSION_FLOAT | _PARAM_FLOAT | _MISSION_INT | _COMMAND_INT | _FTP | _SET_ATTITUDE_TARGET
                     | _SET_POSITION_TARGET_LOCAL_NED | _SET_POSITION_TARGET_GLOBAL_INT | _TERRAIN
                     | _FLIGHT_TERMINATION | _COMPASS_CALIBRATION | _MAVLINK2 | _MISSION_FENCE | _MISSION_RALLY)
#: what the SITL announces: the real bits of what it implements (a client that sees MISSION_INT, FTP, TERRAIN
#: or SET_POSITION_TARGET_* would use services the SITL does not have)
CAPABILITIES = REAL_CAPABILITIES & (_PARAM_FLOAT | _COMMAND_INT | _SET_ATTITUDE_TARGET | _MAVLINK2)
#: AUTOPILOT_VERSION.flight_sw_version: 4.7.0, FIRMWARE_VERSION_TYPE_DEV (0)
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0
#: EXTENDED_SYS_STATE.vtol_state of a multicopter (MAV_VTOL_STATE_MC)
VTOL_STATE_MC = 3
#: HIGHRES_IMU x/y/zmag per gauss: ArduPilot multiplies its milligauss field by 1000 (GCS_Common.cpp), so a
#: 0.5 gauss field reads 5e5
HIGHRES_IMU_MAG_PER_GAUSS = 1e6
#: ATC_ACCEL_R_MAX, ATC_ACCEL_P_MAX (110000 cdeg/s/s), ATC_ACCEL_Y_MAX (27000) defaults [rad/s^2]
ACCEL_MAX_RAD_S2 = (math.radians(1100.0), math.radians(1100.0), math.radians(270.0))
#: modes entered only while disarmed (AUTO without a mission; it also refuses arming)
ACCEPTED_WHILE_DISARMED_ONLY = frozenset({"AUTO"})


#: the SITL's lockstep "null setpoint" (attitude, rates and thrust ignored): it only lets time pass, so it is
#: ignored without re-initialising GUIDED (a real ArduCopter has no lockstep and would re-initialise)
NULL_SETPOINT_MASK = 0xC7
NULL_SETPOINT_REASON = "null setpoint (selects nothing)"


def attitude_target_rule(type_mask: int, q, thrust: float) -> str:
    """Why ArduCopter drops a SET_ATTITUDE_TARGET ("" if it takes it).

    Parameters
    ----------
    type_mask : int
        ATTITUDE_TARGET_TYPEMASK (1, 2, 4 ignore body roll/pitch/yaw rate; 64 thrust; 128 attitude).
    q : sequence of 4 float
        Attitude quaternion (w, x, y, z).
    thrust : float
        The thrust field.

    Returns
    -------
    str
        The reason, or "" when the message is used. A dropped message re-initialises GUIDED, except the
        null setpoint (:data:`NULL_SETPOINT_REASON`).
    """
    mask = int(type_mask)
    if mask & NULL_SETPOINT_MASK == NULL_SETPOINT_MASK:
        return NULL_SETPOINT_REASON
    if mask & 64:
        return "thrust ignored: throttle input not defined"
    if not mask & 128:
        try:
            n = math.sqrt(sum(float(v) * float(v) for v in q))
        except (TypeError, ValueError):
            return "attitude quaternion not unit length"
        if not (math.isfinite(n) and abs(n - 1.0) <= 1e-3):
            return "attitude quaternion not unit length"
    rate_bits = mask & 7
    if rate_bits not in (0, 7):
        return f"body rates ill-defined (type_mask {mask}: some rate fields used, not all)"
    if mask & 128 and rate_bits == 7:
        return "type_mask selects neither attitude nor body rates"
    if not math.isfinite(float(thrust)):
        return "non-finite thrust"
    return ""


def shape_rate(current: tuple, commanded: tuple, accel_max: tuple, dt_s: float) -> tuple:
    """ArduPilot's input shaping of a body-rate command: slew towards it at the acceleration limits.

    Parameters
    ----------
    current : (p, q, r) shaped rate now, FRD [rad/s].
    commanded : (p, q, r) commanded rate, FRD [rad/s].
    accel_max : per-axis acceleration limit [rad/s^2] (0: no limit).
    dt_s : step [s].

    Returns
    -------
    tuple of 3 float: the shaped rate after ``dt_s`` [rad/s].
    """
    out = []
    for w, c, a in zip(current, commanded, accel_max):
        if a > 0.0:
            d = a * dt_s
            w = w + min(max(c - w, -d), d)
        else:
            w = c
        out.append(w)
    return tuple(out)


def integrate_target(q_wxyz: tuple, rates_frd_rad_s: tuple, dt_s: float) -> tuple:
    """The attitude target turned at body rates for ``dt_s``: q (x) exp(omega dt / 2), normalised.

    Parameters
    ----------
    q_wxyz : attitude target (w, x, y, z), FRD -> NED.
    rates_frd_rad_s : body rates (p, q, r) [rad/s].
    dt_s : step [s].

    Returns
    -------
    tuple of 4 float: the new target (unit norm).
    """
    p, q, r = rates_frd_rad_s
    n = math.sqrt(p * p + q * q + r * r)
    w0, x0, y0, z0 = q_wxyz
    if n > 1e-12:
        half = 0.5 * n * dt_s
        s = math.sin(half) / n
        bw, bx, by, bz = math.cos(half), p * s, q * s, r * s
        w0, x0, y0, z0 = (w0 * bw - x0 * bx - y0 * by - z0 * bz, w0 * bx + x0 * bw + y0 * bz - z0 * by,
                          w0 * by - x0 * bz + y0 * bw + z0 * bx, w0 * bz + x0 * by - y0 * bx + z0 * bw)
    m = math.sqrt(w0 * w0 + x0 * x0 + y0 * y0 + z0 * z0)
    return (w0 / m, x0 / m, y0 / m, z0 / m)


def throttle_mix_min(landing: bool, descent_demanded: bool, target_tilt_rad: float) -> bool:
    """Whether ArduCopter puts its throttle mix at the minimum (update_throttle_mix), which its land
    detector needs ("motor at lower limit").

    Parameters
    ----------
    landing : bool
        The mode is landing (LAND, the RTL landing).
    descent_demanded : bool
        Its position controller demands a descent (desired vertical speed below zero). Never true for
        the companion's thrust in GUIDED_NOGPS: the position controller then does not run.
    target_tilt_rad : float
        Tilt of the attitude target [rad]; above 15 deg the mix stays up unless landing.

    Returns
    -------
    bool
    """
    if target_tilt_rad > _LAND_LARGE_ANGLE_RAD and not landing:
        return False
    return bool(descent_demanded)


def learn_hover(hover: float, throttle: float, dt_s: float, vz_m_s: float, roll_rad: float, pitch_rad: float,
                lo: float = 0.125, hi: float = 0.6875) -> float:
    """One step of MOT_HOVER_LEARN: the hover throttle filtered towards the throttle in a level, steady hover.

    Parameters
    ----------
    hover : float
        MOT_THST_HOVER now [-].
    throttle : float
        Throttle (thrust) output now [-].
    dt_s : float
        Step [s].
    vz_m_s, roll_rad, pitch_rad : float
        Vertical speed [m/s] and attitude [rad]; outside 0.6 m/s or 5 deg nothing is learnt.
    lo, hi : float
        The parameter's range (AP_MOTORS_THST_HOVER_MIN / MAX).

    Returns
    -------
    float: the new MOT_THST_HOVER.
    """
    if abs(vz_m_s) >= _HOVER_LEARN_VZ_M_S or abs(roll_rad) >= _HOVER_LEARN_TILT_RAD \
            or abs(pitch_rad) >= _HOVER_LEARN_TILT_RAD:
        return hover
    k = dt_s / (dt_s + HOVER_LEARN_TC_S)
    return min(max(hover + k * (throttle - hover), lo), hi)


#: MOT_THST_EXPO default, and the thrust curve of the SITL's motors (ArduPilot's linearisation matches it)
THST_EXPO = 0.65


def thrust_after_curve(thrust: float, expo_param: float, expo_motor: float = THST_EXPO) -> float:
    """Thrust fraction the motors give for a demanded (linear) thrust: ArduPilot inverts the MOT_THST_EXPO
    curve to an actuator value, which the motors turn back into thrust along their own curve.

    Parameters
    ----------
    thrust : demanded thrust 0..1 [-].
    expo_param : MOT_THST_EXPO set on the autopilot (-1..1).
    expo_motor : the motors' own curve (0.65, the SITL's and ArduPilot's default).

    Returns
    -------
    float: the thrust fraction produced (equal to ``thrust`` when the two curves match).
    """
    t = min(max(thrust, 0.0), 1.0)
    e = expo_param
    # actuator a with (1 - e) a + e a^2 = t (apply_thrust_curve_and_volt_scaling without battery scaling)
    if abs(e) < 1e-6:
        a = t
    else:
        a = ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * t)) / (2.0 * e)
    a = min(max(a, 0.0), 1.0)
    m = expo_motor
    return (1.0 - m) * a + m * a * a


def angle_boost(thrust: float, cos_tilt: float) -> float:
    """ArduCopter's angle boost (get_throttle_boosted): thrust / cos(tilt), the cosine held >= 0.1, faded
    out beyond about 84 deg of tilt (10 cos(tilt) < 1), the result at most 1.

    Parameters
    ----------
    thrust : throttle in 0..1 [-].
    cos_tilt : cos(roll) cos(pitch) of the vehicle now [-].

    Returns
    -------
    float: the boosted throttle [-].
    """
    inverted = min(max(10.0 * cos_tilt, 0.0), 1.0)
    return min(thrust * inverted / min(max(cos_tilt, 0.1), 1.0), 1.0)
