"""PX4-specific rules of the emulated autopilot: tables and pure functions, no state, no clock.

The PX4 personality of :class:`sitl.autopilot.Autopilot` and :class:`sitl.endpoint.VehicleEndpoint` calls these
where real PX4 (main, 1.17 development) behaves in a way a companion can observe and the ArduPilot personality
does not share. Each rule says which PX4 behaviour it copies; docs/sitl.md has the user-facing description.

* Offboard entry (commander's offboard check): OFFBOARD can run when the last offboard setpoint is younger than
  COM_OF_LOSS_T; no minimum stream length.
* Mode changes (commander's user mode intention): disarmed, every mode is accepted; armed, only a mode that
  can run now. Modes that need manual control (RC or joystick) never can here: the SITL has none.
* Offboard loss (commander's failsafe with COM_POSCTL_NAVL 0): COM_OBL_RC_ACT 0 Position, 1 Altitude and
  2 Stabilized need manual control, so without it they fall through to Return.
* Return altitude (navigator's RTL with the default cone, RTL_CONE_ANG 45): close to home the vehicle returns
  at its altitude instead of climbing to RTL_RETURN_ALT.
* The mode after a disarm: the last mode the user asked for that allows arming (not Takeoff), else Hold.
* COMMAND_INT: only the MAV_FRAME_GLOBAL_INT frame; any other frame is answered
  MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME and the command is not executed.
* STATUSTEXT: only to a link on which a ground station (MAV_TYPE_GCS) has sent a heartbeat.
* Streams: a message is sent at most once per pass of PX4's MAVLink loop, which caps high requested rates
  (200 Hz asked gave about 124 Hz); the HEARTBEAT rate cannot be changed (MAV_RESULT_FAILED).
* HEARTBEAT: system_status is STANDBY only when arming would be accepted, else UNINIT.
* AUTOPILOT_VERSION capabilities: the bits of what the imitation implements, with MAVLink's bit values.
* Landing (the multicopter land detector and the land speed): three detector stages of LNDMC_TRIG_TIME / 3 each
  in a mode that controls the climb rate (Land, Return, Hold ...), three times longer when it does not
  (offboard attitude or body rates); Land and Return slow to MPC_LAND_CRWL below MPC_LAND_ALT3.
"""

from __future__ import annotations

import math

__all__ = [
    "MAV_FRAME_GLOBAL_INT", "MAV_RESULT_UNSUPPORTED_MAV_FRAME", "MAV_TYPE_GCS", "CAPABILITIES",
    "MIN_STREAM_INTERVAL_US", "MANUAL_CONTROL_MODES", "MISSION_MODES", "NO_RC_FALLBACK", "offboard_available",
    "offboard_loss_mode", "mode_change_allowed", "mode_arming_failure", "mode_after_disarm_candidate",
    "command_int_frame_ok", "statustext_allowed", "stream_interval_us", "heartbeat_interval_settable",
    "system_status", "rtl_return_alt_m", "RTL_DEFAULTS", "EXTRA_PARAMS", "LAND_CRAWL_ALT_M",
    "LAND_CRAWL_SPEED_M_S", "LAND_TRIGGER_TIME_S", "land_detect_time_s", "statustext_text",
]

MAV_FRAME_GLOBAL_INT = 5
MAV_RESULT_UNSUPPORTED_MAV_FRAME = 9
MAV_TYPE_GCS = 6

# MAV_PROTOCOL_CAPABILITY bits (MAVLink common.xml)
_PARAM_FLOAT, _COMMAND_INT, _PARAM_ENCODE_BYTEWISE = 2, 8, 16
_SET_ATTITUDE_TARGET, _MAVLINK2 = 64, 8192
#: What the imitation implements of what real PX4 announces (PX4 main also sets MISSION_FLOAT, MISSION_INT,
#: FTP, SET_POSITION_TARGET_LOCAL_NED, FLIGHT_TERMINATION, MISSION_FENCE and MISSION_RALLY: 59647).
CAPABILITIES = _PARAM_FLOAT | _COMMAND_INT | _PARAM_ENCODE_BYTEWISE | _SET_ATTITUDE_TARGET | _MAVLINK2

#: Shortest interval between two sends of one stream [us]: PX4 SITL's MAVLink loop passes about every 8 ms,
#: so 200 Hz asked is delivered at about 125 Hz (measured 124 Hz); 100 Hz and below are met.
MIN_STREAM_INTERVAL_US = 8000

#: How long real PX4 takes to acknowledge a command [s]: commander handles the vehicle_command on its own cycle and
#: MAVLink sends its vehicle_command_ack on the next pass of its loop; measured about 4 ms on PX4 SITL (SIH).
#: The imitation holds a PX4 COMMAND_ACK this long when it runs paced (the command itself acts at once).
COMMAND_ACK_DELAY_S = 0.004
#: The resolution of PX4's TIMESYNC answer (tc1) [us]: whole milliseconds, as measured on PX4 SITL (SIH). The paced
#: imitation answers with the time within the current period (not the period's start, a 5 ms quantum).
TIMESYNC_QUANTUM_US = 1000

#: Modes that need a manual control signal (RC or a MAVLink joystick); the SITL has none, so they cannot run.
MANUAL_CONTROL_MODES = frozenset({"MANUAL", "ACRO", "STABILIZED", "ALTCTL", "POSCTL"})
#: Modes that need an uploaded mission; the SITL keeps none.
MISSION_MODES = frozenset({"AUTO.MISSION"})
#: Where an offboard-loss action that needs manual control ends without it (failsafe mode fallback).
NO_RC_FALLBACK = "AUTO.RTL"

#: COM_OBL_RC_ACT value -> mode PX4 asks for (None: 6 Terminate and 7 Disarm stop the motors).
_OBL_ACTION_MODES = {0: "POSCTL", 1: "ALTCTL", 2: "STABILIZED", 3: "AUTO.RTL", 4: "AUTO.LAND", 5: "AUTO.LOITER",
                     6: None, 7: None}

#: Navigator defaults of the return altitude: NAV_ACC_RAD [m], RTL_MIN_DIST [m], RTL_CONE_ANG [deg].
RTL_DEFAULTS = {"acceptance_radius_m": 10.0, "min_dist_m": 10.0, "cone_half_angle_deg": 45.0}


def offboard_available(now_us: int, last_setpoint_us: int | None, loss_timeout_s: float,
                       stream_start_us: int | None = None, min_stream_s: float = 0.0) -> bool:
    """Whether OFFBOARD can run: the last offboard setpoint is recent (commander's offboard check).

    Parameters
    ----------
    now_us : int
        Simulation time [us].
    last_setpoint_us : int or None
        Arrival time of the last setpoint that counts as proof of life [us]; None: none yet.
    loss_timeout_s : float
        COM_OF_LOSS_T [s]: a setpoint older than this no longer counts.
    stream_start_us : int or None, optional
        Start of the current unbroken stream [us] (only read when ``min_stream_s`` > 0).
    min_stream_s : float, optional
        An extra, stricter requirement of the SITL (``sitl.px4.offboard_min_stream_s``): the stream must have
        run at least this long [s]. 0 (the default, as PX4) asks for one recent setpoint.

    Returns
    -------
    bool
    """
    if last_setpoint_us is None or now_us - last_setpoint_us > loss_timeout_s * 1e6:
        return False
    if min_stream_s > 0.0:
        return stream_start_us is not None and now_us - stream_start_us >= min_stream_s * 1e6
    return True


def offboard_loss_mode(action: int, manual_control: bool = False) -> str | None:
    """The mode PX4 ends in when the offboard setpoints stop in the air (COM_OBL_RC_ACT).

    Parameters
    ----------
    action : int
        COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm.
    manual_control : bool, optional
        Whether a manual control signal is present (never, in the SITL).

    Returns
    -------
    str or None
        Mode name, or None for Terminate / Disarm (the motors stop). Position, Altitude and Stabilized need
        manual control; without it PX4's mode fallback ends in Return (AUTO.RTL).
    """
    name = _OBL_ACTION_MODES.get(int(action), "AUTO.RTL")
    if name in MANUAL_CONTROL_MODES and not manual_control:
        return NO_RC_FALLBACK
    return name


def mode_arming_failure(mode_name: str, manual_control: bool = False) -> str:
    """Why a mode cannot run (so arming in it and switching to it armed are refused); "" if it can.

    Offboard's own requirement (a recent setpoint) is checked by :func:`offboard_available`.
    """
    if mode_name in MANUAL_CONTROL_MODES and not manual_control:
        return "no manual control input (RC or joystick)"
    if mode_name in MISSION_MODES:
        return "no mission"
    return ""


def mode_change_allowed(armed: bool, can_run: bool) -> bool:
    """PX4 accepts every mode change while disarmed, and an armed one only into a mode that can run now."""
    return (not armed) or can_run


def mode_after_disarm_candidate(mode_name: str, arming_allowed: bool) -> bool:
    """Whether a mode the user asked for becomes the mode PX4 returns to after a disarm (not Takeoff, and a mode
    that does not prevent arming)."""
    return arming_allowed and mode_name != "AUTO.TAKEOFF"


def command_int_frame_ok(frame: int) -> bool:
    """PX4 executes a COMMAND_INT only in MAV_FRAME_GLOBAL_INT (5); other frames get result 9."""
    return int(frame) == MAV_FRAME_GLOBAL_INT


def statustext_allowed(peer_types) -> bool:
    """PX4 sends STATUSTEXT on a link only after a ground station's (MAV_TYPE_GCS) heartbeat came on it.

    Parameters
    ----------
    peer_types : iterable of int
        MAV_TYPE of every component heard on the link.
    """
    return any(t == MAV_TYPE_GCS for t in peer_types)


def statustext_text(text: str) -> str:
    """The text as PX4 main sends it: its commander and navigator texts end in a tab (the mark of a text that
    also exists as an event); longer ones are then split into chunks like any STATUSTEXT."""
    return text if text.endswith("\t") else text + "\t"


def stream_interval_us(requested_us: int, min_interval_us: int = MIN_STREAM_INTERVAL_US) -> int:
    """The interval PX4 achieves for a requested stream interval [us] (0 or less: unchanged, off);
    ``min_interval_us`` is ``sitl.px4.stream_min_interval_us`` (0: no cap)."""
    if requested_us <= 0:
        return requested_us
    return max(int(requested_us), int(min_interval_us))


def heartbeat_interval_settable() -> bool:
    """HEARTBEAT is a constant-rate stream on PX4: SET_MESSAGE_INTERVAL for it is answered FAILED."""
    return False


def system_status(armed: bool, failsafe: bool, arming_refusal: str) -> int:
    """HEARTBEAT.system_status (MAV_STATE): CRITICAL 5 in failsafe, ACTIVE 4 armed, STANDBY 3 when arming would be
    accepted, UNINIT 0 otherwise (PX4 reports 'not ready' while its pre-flight checks fail)."""
    if armed:
        return 5 if failsafe else 4
    if failsafe:
        return 5
    return 3 if not arming_refusal else 0


def rtl_return_alt_m(dist_to_home_m: float, alt_above_home_m: float, return_alt_m: float,
                     acceptance_radius_m: float = RTL_DEFAULTS["acceptance_radius_m"],
                     min_dist_m: float = RTL_DEFAULTS["min_dist_m"],
                     cone_half_angle_deg: float = RTL_DEFAULTS["cone_half_angle_deg"]) -> float:
    """Return altitude above home of PX4's RTL for a multicopter (navigator's return-altitude cone).

    Parameters
    ----------
    dist_to_home_m : float
        Horizontal distance to home [m].
    alt_above_home_m : float
        Current altitude above home [m].
    return_alt_m : float
        RTL_RETURN_ALT [m].
    acceptance_radius_m, min_dist_m, cone_half_angle_deg : float, optional
        NAV_ACC_RAD [m], RTL_MIN_DIST [m], RTL_CONE_ANG [deg] (0: no cone, always RTL_RETURN_ALT).

    Returns
    -------
    float
        Altitude above home to return at [m]; never below the current altitude (the vehicle does not descend
        before returning).
    """
    if cone_half_angle_deg <= 0.0:
        return max(return_alt_m, alt_above_home_m)
    alt = return_alt_m
    if dist_to_home_m <= acceptance_radius_m:
        alt = 2.0 * dist_to_home_m
    else:
        if dist_to_home_m <= min_dist_m:
            cone = math.radians(min(max(cone_half_angle_deg, 1.0), 89.0))
            alt = min(dist_to_home_m / math.tan(cone), alt)
        alt = max(alt, 2.0 * acceptance_radius_m)
    return max(alt, alt_above_home_m)


#: PX4 parameters a companion or a ground station reads, served with PX4 main's SIH values; informational (the
#: SITL's behaviour does not depend on them): (name, key, is_int, default, lo, hi, scale, unit, doc, read_only).
EXTRA_PARAMS = (
    ("SYS_AUTOSTART", "sys_autostart", True, 10040, 0, 9999999, 1.0, "", "airframe (10040: SIH quadrotor x)", True),
    ("COM_FAIL_ACT_T", "fail_act_t_s", False, 5.0, 0.0, 25.0, 1.0, "s", "delay before a failsafe action", False),
    ("COM_RC_IN_MODE", "rc_in_mode", True, 1, 0, 4, 1.0, "", "manual control input (1: MAVLink joystick only)",
     False),
    ("NAV_DLL_ACT", "dll_action", True, 0, 0, 6, 1.0, "", "data-link loss action (0: disabled)", False),
    ("COM_ARM_WO_GPS", "arm_wo_gps", True, 1, 0, 2, 1.0, "", "arming without GPS (1: allowed)", False),
)


#: MPC_LAND_ALT3 [m] and MPC_LAND_CRWL [m/s]: below this height Land and Return descend at the crawl speed.
LAND_CRAWL_ALT_M = 1.0
LAND_CRAWL_SPEED_M_S = 0.3
#: LNDMC_TRIG_TIME [s]: the land detector's ground contact, maybe-landed and landed stages take a third each.
LAND_TRIGGER_TIME_S = 1.0


def land_detect_time_s(climb_rate_controlled: bool) -> float:
    """Time from touchdown (all landed conditions met) to 'landed' [s]: LNDMC_TRIG_TIME when PX4 controls the
    climb rate, three times that when it does not (offboard attitude or body rates: real PX4 SIH reported
    ON_GROUND 3.1 s after an offboard touchdown)."""
    return LAND_TRIGGER_TIME_S * (1.0 if climb_rate_controlled else 3.0)
